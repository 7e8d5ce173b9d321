"""bench_personalisation scores responses by the simulated person's own appraisal.

The benchmark's figures (dV of the spoken responses, ranking gain, the ranking's
share) must use the appraisal the person applies when they hear a line, with the
relevance and congruence terms, in the person's state at that moment.
"""

from __future__ import annotations

import copy
import functools
import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from pepper_app.affect.circumplex import CIRCUMPLEX
from sim import appraisal
from sim.human import NOISE_SD, SimHuman
from sim.personas import PERSONAS
from sim.utterances import UtteranceBank

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_personalisation.py"
PERSONA = PERSONAS["introvert"]
SAID = "Fresh snow makes me so happy."
SYMPATHY = "I can see why that annoys you."
ON_TOPIC = "Fresh snow is lovely."
OFF_TOPIC = "Cheap tax is lovely."
BANK = UtteranceBank.load()


@functools.cache
def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_personalisation", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass resolves annotations through it
    spec.loader.exec_module(module)
    return module


def _person(emotion: str, t: float) -> SimHuman:
    """An introvert who just said SAID, feeling `emotion`, after the robot's greeting."""
    human = SimHuman(
        "p",
        PERSONA,
        BANK,
        np.random.default_rng(5),
        relate=appraisal.lexical_relate,
    )
    human.hear("Hello, I am Pepper.", 0.5)
    human.current_topic = "weather"
    human.last_said = SAID
    human.set_affect(*CIRCUMPLEX[emotion], t=t)
    assert human.emotion == emotion
    return human


def _choice(texts: list[str]) -> dict[str, Any]:
    return {"turn": 1, "texts": texts, "ranked": True, "by_preference": True, "dvs": None}


def test_the_benchmark_scores_a_heard_response_as_the_person_feels_it() -> None:
    bench = _bench()
    t = 3.0
    human = _person("joy", t)
    tap = bench.AppraisalTap(human)
    choice = _choice([SYMPATHY, ON_TOPIC, OFF_TOPIC, ON_TOPIC])
    tap.offer(choice)
    expected = appraisal.appraise(
        SYMPATHY,
        PERSONA,
        "weather",
        "Hello, I am Pepper.",
        said=SAID,
        emotion="joy",
        relate=appraisal.lexical_relate,
    )[0]
    noise = copy.deepcopy(human.rng).normal(0.0, NOISE_SD * PERSONA.volatility)
    before = human.valence

    dv, _ = human.hear(SYMPATHY, t)

    heard = tap.heard[-1]
    assert (heard.utterance, heard.said, heard.emotion) == (SYMPATHY, SAID, "joy")
    assert heard.dv == pytest.approx(expected)
    assert dv == pytest.approx(heard.dv + noise)  # what the person felt, noise aside
    assert human.valence == pytest.approx(before + dv)
    old = appraisal.appraise(SYMPATHY, PERSONA, "weather", "Hello, I am Pepper.")[0]
    assert heard.dv != pytest.approx(old)  # the new terms are in
    dvs: list[float] = choice["dvs"]
    sympathy, on, off = dvs  # the distinct texts, first seen first
    assert sympathy == pytest.approx(heard.dv)
    relevance_gap = appraisal.lexical_relate(SAID, ON_TOPIC) - appraisal.lexical_relate(
        SAID, OFF_TOPIC
    )
    assert relevance_gap > 0.1
    assert on - off == pytest.approx(appraisal.RELEVANCE_GAIN * relevance_gap)
    same = (
        appraisal.appraise(ON_TOPIC, PERSONA, "weather"),
        appraisal.appraise(OFF_TOPIC, PERSONA, "weather"),
    )
    assert same[0] == pytest.approx(same[1])  # without the relevance term: the same
    assert bench.ranking_gain([choice], personalised=True) == [
        pytest.approx(sympathy - (sympathy + on + off) / 3)
    ]


def test_sympathy_for_joy_scores_lower_than_the_same_line_for_sadness() -> None:
    bench = _bench()
    scores = {}
    for emotion in ("joy", "sadness"):
        human = _person(emotion, 3.0)
        tap = bench.AppraisalTap(human)
        human.hear(SYMPATHY, 3.0)
        scores[emotion] = tap.heard[-1].dv
    assert scores["sadness"] - scores["joy"] == pytest.approx(appraisal.CONGRUENCE_GAIN)


def test_a_line_the_person_did_not_hear_gets_no_score() -> None:
    bench = _bench()
    human = _person("joy", 3.0)
    tap = bench.AppraisalTap(human)
    choice = _choice([ON_TOPIC, OFF_TOPIC])
    tap.offer(choice)
    human.hear("Something else entirely.", 3.0)  # e.g. the safe line after a rejection
    assert choice["dvs"] is None and bench.ranking_gain([choice], personalised=True) == []
    human.hear(ON_TOPIC, 4.0)
    turns = bench.heard_turns([ON_TOPIC, "Goodbye!", ON_TOPIC], tap.heard)
    assert turns[0] is not None and turns[0].utterance == ON_TOPIC
    assert turns[1] is None and turns[2] is None  # each heard line matches one turn


def test_the_window_splits_spoken_dv_into_generator_and_ranking() -> None:
    bench = _bench()
    choices = [
        {"turn": 0, "dvs": [0.3, 0.1, -0.1]},  # turn 1: outside the window
        {"turn": 1, "dvs": [0.2, 0.0]},
        {"turn": 2, "dvs": None},  # not heard
        {"turn": 3, "dvs": [0.1, 0.1, 0.4]},
    ]
    spoken, candidates = bench.window_parts(choices, 2, 4)
    assert spoken == pytest.approx(0.15)
    assert candidates == pytest.approx((0.1 + 0.2) / 2)
    assert bench.window_parts(choices, 3, 3) == (None, None)


def test_personas_take_turns_and_the_summary_has_every_control(capsys) -> None:
    bench = _bench()
    assert [bench.persona_of(i) for i in range(6)] == [*sorted(PERSONAS), sorted(PERSONAS)[0]]
    rng = np.random.default_rng(0)
    rows = []
    for i in range(6):
        row: dict[str, Any] = {"seed": 1000 + i, "persona": bench.persona_of(i)}
        for condition in bench.CONDITIONS:
            row[condition] = float(rng.normal(0.2, 0.05))
            row[f"{condition}_est"] = row[condition] / 2
        row["on"] += 0.2
        row["swapped"] -= 0.2
        rows.append(row)
    bench.summarise(rows, {"window": [31, 40]}, None)
    out = capsys.readouterr().out.strip().splitlines()
    summary = json.loads(out[-1])
    assert summary["diffs"]["personalised - unpersonalised"]["mean"] > 0.1
    assert summary["target_met"] and summary["swapped_control_met"]
    assert set(summary["per_persona"]) == set(PERSONAS)


def test_combine_refuses_runs_with_other_settings(tmp_path: Path) -> None:
    bench = _bench()
    base = {"bench": "personalisation", "per_seed": [{"seed": 0}], "candidates": 4}
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("seed 0: ...\n" + json.dumps(base) + "\n")
    b.write_text(json.dumps({**base, "per_seed": [{"seed": 1}]}) + "\n")
    rows, settings = bench.combine([str(a), str(b)])
    assert [r["seed"] for r in rows] == [0, 1] and settings["candidates"] == 4
    b.write_text(json.dumps({**base, "candidates": 2, "per_seed": [{"seed": 1}]}))
    with pytest.raises(ValueError, match="differ"):
        bench.combine([str(a), str(b)])
    with pytest.raises(ValueError, match="twice"):
        bench.combine([str(a), str(a)])
    b.write_text("no summary here\n")
    with pytest.raises(ValueError, match="no JSON summary"):
        bench.combine([str(b)])
    b.write_text('seed 5 ...\nrow {"seed": 5, "on": 0.1}\n  seed 6 (grump) personalised ...\n')
    rows, _ = bench.combine([str(b)])  # a run cut off: its finished rows
    assert rows == [{"seed": 5, "on": 0.1}]
