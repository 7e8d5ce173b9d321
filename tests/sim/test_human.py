"""Simulated people: affect dynamics, what they say, and how affect shows in their
face, body, voice and SAM reports (within the ranges observations.py documents)."""

from __future__ import annotations

import numpy as np
import pytest

from pepper_app.affect.circumplex import CIRCUMPLEX
from pepper_app.core.observations import BODY_FEATURES, FACE_FEATURES, VOICE_FEATURES
from pepper_app.policy.vocabulary import TOPICS
from sim.expression import FACE_RANGES, VOICE_RANGES, nearest_emotion
from sim.human import SimHuman
from sim.personas import PERSONAS
from sim.utterances import UtteranceBank

BANK = UtteranceBank.load()


def _human(persona: str = "enthusiast", seed: int = 0, pid: str = "p") -> SimHuman:
    return SimHuman(pid, PERSONAS[persona], BANK, np.random.default_rng(seed))


def _affects(n: int, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 2))


def test_personas_are_distinct_and_complete() -> None:
    assert {"enthusiast", "introvert", "skeptic", "empath"} <= set(PERSONAS)
    prefs = [tuple(p.topic_prefs[t] for t in TOPICS) for p in PERSONAS.values()]
    assert len(set(prefs)) == len(prefs)
    baselines = {(p.baseline_valence, p.baseline_arousal) for p in PERSONAS.values()}
    assert len(baselines) == len(PERSONAS)
    for p in PERSONAS.values():
        assert all(-1.0 <= v <= 1.0 for v in [*p.topic_prefs.values(), *p.taste.values()])
        assert 0.0 < p.volatility <= 1.0


def test_emotion_is_the_nearest_circumplex_point() -> None:
    for emotion, (v, a) in CIRCUMPLEX.items():
        assert nearest_emotion(v, a) == emotion
    human = _human()
    human.set_affect(-0.9, -0.4)
    assert human.emotion == "sadness"


def test_affect_decays_toward_the_baseline() -> None:
    human = _human("introvert")
    human.set_affect(0.9, 0.9, t=0.0)
    human.settle(30.0)
    p = human.persona
    mid = (human.valence, human.arousal)
    assert p.baseline_valence < mid[0] < 0.9 and p.baseline_arousal < mid[1] < 0.9
    human.settle(1000.0)
    assert human.valence == pytest.approx(p.baseline_valence, abs=1e-3)
    assert human.arousal == pytest.approx(p.baseline_arousal, abs=1e-3)


def test_hearing_clips_affect_and_records_the_topic() -> None:
    human = _human()
    for k in range(30):
        human.hear(f"Wow! Amazing! Fantastic music, I love it! Which song number {k}?", float(k))
    assert -1.0 <= human.valence <= 1.0 and -1.0 <= human.arousal <= 1.0
    assert human.valence > human.persona.baseline_valence + 0.3
    assert human.current_topic == "music"


def test_replies_follow_topic_interest_and_emotion() -> None:
    human = _human("enthusiast", seed=3)
    human.current_topic = "music"
    human.set_affect(0.96, 0.65)
    replies = [human.reply(0.0) for _ in range(40)]
    assert all(r.topic == "music" for r in replies)
    assert {r.emotion for r in replies} <= {"joy", "neutral"}
    assert sum(r.emotion == "joy" for r in replies) > 25
    joy = [r.text for r in replies if r.emotion == "joy"]
    cell = len(BANK.cell("music", "joy"))
    assert len(set(joy[:cell])) == cell
    assert all(r.duration_s > 0 for r in replies)
    # a disliked topic is mostly abandoned for a liked one
    human.current_topic = "work"
    changes = []
    for _ in range(40):
        human.current_topic = "work"
        changes.append(human.reply(0.0))
    moved = [r for r in changes if r.topic != "work"]
    assert 10 < len(moved) < 30
    assert all(r.changed_topic and r.topic in r.text for r in moved)
    assert not any(r.changed_topic for r in changes if r.topic == "work")


def test_observations_stay_in_the_documented_ranges() -> None:
    for persona in PERSONAS:
        human = _human(persona)
        for v, a in _affects(300):
            human.set_affect(float(v), float(a))
            face = human.face(0.0, 1.2)
            for name, (lo, hi) in zip(FACE_FEATURES, FACE_RANGES, strict=True):
                assert lo <= getattr(face, name) <= hi, name
            assert 0.0 <= face.confidence <= 1.0
            body = human.body(0.0)
            assert 0.0 <= body.motion_energy <= 1.0
            assert 0.0 <= body.openness <= 1.0
            assert -1.0 <= body.lean <= 1.0
            assert len(body.vector()) == len(BODY_FEATURES)
            voice = human.voice(0.0, 0.2)
            for name, (lo, hi) in VOICE_RANGES.items():
                assert lo <= getattr(voice, name) <= hi, name
            assert -45.0 <= voice.energy_db <= -5.0 and 2.0 <= voice.speech_rate <= 7.0
            assert voice.duration_s == pytest.approx(0.2)
            assert len(voice.vector()) == len(VOICE_FEATURES)


def test_face_follows_valence_and_voice_follows_arousal() -> None:
    human = _human("empath")
    rows = []
    for v, a in _affects(400):
        human.set_affect(float(v), float(a))
        rows.append((v, a, human.face(0.0, 1.2).lip_corner, human.voice(0.0, 0.2).energy_db))
    data = np.array(rows)
    assert np.corrcoef(data[:, 0], data[:, 2])[0, 1] > 0.6
    assert np.corrcoef(data[:, 1], data[:, 3])[0, 1] > 0.6
    assert abs(np.corrcoef(data[:, 0], data[:, 3])[0, 1]) < 0.3


def test_each_person_has_their_own_neutral_face() -> None:
    neutral = []
    for seed in range(40):
        human = _human("skeptic", seed=seed)
        human.set_affect(0.0, 0.0)
        faces = [human.face(0.0, 1.2).brow_raise for _ in range(20)]
        neutral.append(np.mean(faces))
    assert np.std(neutral) > 0.015


def test_sam_reports_in_range_and_track_inner_valence() -> None:
    human = _human("empath")
    pairs = []
    for v, a in _affects(300):
        human.set_affect(float(v), float(a))
        report = human.self_report(0.0)
        assert 1 <= report.valence <= 9 and 1 <= report.arousal <= 9
        assert isinstance(report.valence, int) and isinstance(report.arousal, int)
        pairs.append((v, a, report.valence, report.arousal))
    data = np.array(pairs, dtype=float)
    assert np.corrcoef(data[:, 0], data[:, 2])[0, 1] > 0.9
    assert np.corrcoef(data[:, 1], data[:, 3])[0, 1] > 0.9


def test_same_seed_same_person() -> None:
    def trace(seed: int) -> list[object]:
        human = _human("skeptic", seed=seed)
        out: list[object] = []
        for k in range(10):
            out.append(human.hear("Did you know offices use 30 percent less paper now?", k))
            out.append(human.reply(k + 0.5))
            out.append(human.face(k + 0.6, 1.2))
        return out

    assert trace(5) == trace(5)
    assert trace(5) != trace(6)


def test_the_robots_own_estimate_is_noisy_but_informative() -> None:
    human = _human("enthusiast")
    rows = []
    for v, a in _affects(300):
        human.set_affect(float(v), float(a))
        est = human.robot_estimate(0.0).affect
        assert est.source == "pepper" and sum(est.probs) == pytest.approx(1.0)
        assert -1.0 <= est.valence <= 1.0 and 0.0 < est.confidence < 1.0
        rows.append((v, est.valence))
    data = np.array(rows)
    r = np.corrcoef(data[:, 0], data[:, 1])[0, 1]
    assert 0.6 < r < 0.97
