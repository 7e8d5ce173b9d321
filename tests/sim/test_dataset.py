"""generate_samples: deterministic, balanced, labelled consistently, and each
modality informative in its own way so that fusing them beats any single one."""

from __future__ import annotations

import numpy as np
import pytest

from pepper_app.core.affect_types import EMOTIONS
from pepper_app.core.errors import UsageError
from sim.dataset import MultimodalSample, generate_samples
from sim.expression import nearest_emotion
from sim.personas import PERSONAS


def test_same_seed_same_samples() -> None:
    a = generate_samples(10, seed=4)
    assert a == generate_samples(10, seed=4)
    assert a != generate_samples(10, seed=5)
    # a persona's samples do not depend on which other personas are asked for
    alone = generate_samples(10, seed=4, personas=["skeptic"])
    assert alone == [s for s in a if s.persona == "skeptic"]


def test_shape_labels_and_people() -> None:
    samples = generate_samples(70, seed=0, personas=["enthusiast", "introvert"])
    assert len(samples) == 140
    assert {s.persona for s in samples} == {"enthusiast", "introvert"}
    assert len({s.person_id for s in samples}) == 12
    other = generate_samples(10, seed=1, personas=["enthusiast"])
    assert not {s.person_id for s in other} & {s.person_id for s in samples}
    counts = {e: sum(s.emotion == e for s in samples) for e in EMOTIONS}
    assert min(counts.values()) >= 8
    for s in samples:
        assert s.emotion == nearest_emotion(s.valence, s.arousal)
        assert -1.0 <= s.valence <= 1.0 and -1.0 <= s.arousal <= 1.0
        assert s.text and s.face and s.body and s.voice and s.pepper
        assert all(p.source == "pepper" for p in s.pepper)
        assert {o.person_id for o in (*s.face, *s.body, *s.voice)} == {s.person_id}
        obs = s.observations()
        assert obs.user_id == s.person_id and obs.text == s.text


def test_bad_arguments_name_the_problem() -> None:
    with pytest.raises(UsageError, match="pirate"):
        generate_samples(5, seed=0, personas=["empath", "pirate"])
    with pytest.raises(UsageError, match="n_per_persona"):
        generate_samples(-1, seed=0)
    assert generate_samples(0, seed=0) == []


def _features(samples: list[MultimodalSample], modality: str) -> np.ndarray:
    """Per-sample mean frame vector, normalised against each person's own mean/std."""
    x = np.array([np.mean([o.vector() for o in getattr(s, modality)], axis=0) for s in samples])
    ids = np.array([s.person_id for s in samples])
    for pid in set(ids):
        rows = ids == pid
        x[rows] = (x[rows] - x[rows].mean(0)) / (x[rows].std(0) + 1e-6)
    return x


def _text_features(samples: list[MultimodalSample], vocab: list[str]) -> np.ndarray:
    index = {w: i for i, w in enumerate(vocab)}
    x = np.zeros((len(samples), len(vocab)))
    for row, s in enumerate(samples):
        for word in s.text.lower().replace("!", " ").replace("?", " ").split():
            if word in index:
                x[row, index[word]] = 1.0
    return x


def _gaussian_log_likelihood(xtr: np.ndarray, ytr: np.ndarray, xte: np.ndarray) -> np.ndarray:
    """Naive-Bayes class log-likelihoods with per-class diagonal Gaussians."""
    out = np.zeros((len(xte), len(EMOTIONS)))
    for c in range(len(EMOTIONS)):
        mu = xtr[ytr == c].mean(0)
        var = xtr[ytr == c].var(0) + 0.05
        out[:, c] = -0.5 * (((xte - mu) ** 2) / var + np.log(var)).sum(1)
    return out


def test_fusion_beats_the_best_single_modality() -> None:
    train = generate_samples(150, seed=0)
    test = generate_samples(60, seed=1)
    ytr = np.array([EMOTIONS.index(s.emotion) for s in train])
    yte = np.array([EMOTIONS.index(s.emotion) for s in test])
    vocab = sorted({w for s in train for w in s.text.lower().split()})
    scores = {}
    for modality in ("face", "body", "voice"):
        scores[modality] = _gaussian_log_likelihood(
            _features(train, modality), ytr, _features(test, modality)
        )
    scores["text"] = _gaussian_log_likelihood(
        _text_features(train, vocab), ytr, _text_features(test, vocab)
    )
    accuracy = {m: float(np.mean(s.argmax(1) == yte)) for m, s in scores.items()}
    fused = float(np.mean(sum(scores.values()).argmax(1) == yte))
    chance = 1 / len(EMOTIONS)
    assert all(a > chance + 0.05 for a in accuracy.values()), accuracy
    assert accuracy["body"] < min(accuracy["face"], accuracy["voice"]), accuracy
    assert fused > max(accuracy.values()) + 0.05, (fused, accuracy)


def test_face_carries_valence_and_voice_carries_arousal() -> None:
    samples = generate_samples(100, seed=2, personas=list(PERSONAS)[:3])
    valence = np.array([s.valence for s in samples])
    arousal = np.array([s.arousal for s in samples])
    lip = _features(samples, "face")[:, 0]
    energy = _features(samples, "voice")[:, 2]
    assert np.corrcoef(lip, valence)[0, 1] > 0.7
    assert np.corrcoef(energy, arousal)[0, 1] > 0.8
