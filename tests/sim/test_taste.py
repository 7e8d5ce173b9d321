"""Hidden tastes: drawn per person from the seed, read by the simulator's own rules,
and sharing no cue or code with the robot's preference model."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from hardware.robot import RobotConfig
from pepper_app.core.clock import VirtualClock
from pepper_app.core.errors import ConfigError
from pepper_app.policy.vocabulary import TOPICS
from sim import taste
from sim.config import SimRobotConfig
from sim.personas import PERSONAS
from sim.robot import SimRobot
from sim.taste import DIMENSIONS, Taste

SIM = Path(__file__).resolve().parents[2] / "sim"
LINES = (
    "Wow, that's amazing! What do you love most about it?",
    "Fair point.",
    "I'm sorry, that sounds hard. Take your time.",
    "Did you know that the oldest library is 1,200 years old?",
    "Haha, that's a funny one, you are kidding me.",
    "Certainly. However, I would rather hear about your work, if you please.",
    "Yeah, cool stuff, gonna be fun.",
    "I love music, my favourite band is a robot band, me too!",
)


def test_each_dimension_is_read() -> None:
    r = [taste.read(line) for line in LINES]
    assert r[0]["asking"] == 1.0 and r[0]["cheer"] > 0.5
    assert r[1]["length"] == -1.0 and r[1]["asking"] == 0.0
    assert r[2]["sympathy"] == 1.0
    assert r[3]["facts"] >= 0.8 and r[3]["asking"] == 1.0
    assert r[4]["humour"] == 1.0
    assert r[5]["formality"] > 0.5 > r[6]["formality"] and r[6]["formality"] < 0
    assert r[7]["disclosure"] == 1.0
    assert taste.read("word " * 40)["length"] == 1.0
    for reading in r:
        assert set(reading) == set(DIMENSIONS)
        assert all(-1.0 <= v <= 1.0 for v in reading.values())


@pytest.mark.parametrize("line", LINES)
def test_the_reading_ignores_question_and_exclamation_marks(line: str) -> None:
    """The preference model once counted "?" and "!": the simulator must not need them."""
    plain = line.replace("?", ".").replace("!", ".")
    assert taste.read(plain) == taste.read(line)


def test_questions_are_read_from_their_words() -> None:
    assert taste.asks_back("Oh, do you cook")
    assert taste.asks_back("So what do you think of it")
    assert not taste.asks_back("I understand why you are upset?")
    assert not taste.asks_back("How exciting?")


def test_a_draw_is_the_seeds_and_individuals_differ() -> None:
    persona = PERSONAS["introvert"]
    a = persona.draw_taste(np.random.default_rng(7))
    assert a == persona.draw_taste(np.random.default_rng(7))
    b = persona.draw_taste(np.random.default_rng(8))
    assert a != b and a != persona.typical_taste()
    for t in (a, b):
        assert all(-1.0 <= v <= 1.0 for v in [*t.prefs.values(), *t.topics.values()])
    # around the persona's means (clipping to [-1, 1] pulls extremes in)
    people = [persona.draw_taste(np.random.default_rng(s)) for s in range(400)]
    for d in DIMENSIONS:
        mean = np.mean([p.prefs[d] for p in people])
        assert mean == pytest.approx(persona.taste[d], abs=0.2)


def test_the_opposite_negates_every_preference() -> None:
    t = PERSONAS["skeptic"].draw_taste(np.random.default_rng(1))
    o = t.opposite()
    assert all(o.prefs[d] == -t.prefs[d] for d in DIMENSIONS)
    assert all(o.topic_pref(x) == -t.topic_pref(x) for x in TOPICS)
    reading = taste.read(LINES[0])
    assert o.score(reading) == pytest.approx(-t.score(reading))


def test_bad_tastes_are_refused() -> None:
    with pytest.raises(ValueError, match="cover exactly"):
        Taste({"length": 0.5})
    with pytest.raises(ValueError, match="lie in"):
        Taste({**dict.fromkeys(DIMENSIONS, 0.0), "humour": 2.0})


def _robot(**overrides: object) -> SimRobot:
    config = SimRobotConfig(persona="empath", seed=3, **overrides)  # type: ignore[arg-type]
    return SimRobot(config, VirtualClock())


def test_the_sim_robot_draws_the_visitor_s_taste_from_its_seed() -> None:
    drawn = _robot().humans[0].taste
    assert drawn == _robot().humans[0].taste
    assert (
        drawn != SimRobot(SimRobotConfig(persona="empath", seed=4), VirtualClock()).humans[0].taste
    )
    assert _robot(taste="typical").humans[0].taste == PERSONAS["empath"].typical_taste()
    assert _robot(taste="opposite").humans[0].taste == drawn.opposite()
    with pytest.raises(ConfigError, match="taste"):
        _robot(taste="random")
    assert isinstance(SimRobotConfig(), RobotConfig)


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


@pytest.mark.parametrize("module", ["appraisal", "taste", "human", "personas"])
def test_the_appraisal_shares_no_reader_with_the_robot(module: str) -> None:
    """The person's appraisal is the simulator's own: no policy-side reply reader
    (quality's stance rules, coherence's MiniLM, the preference model) and no
    sentence encoder; only the topic vocabulary is shared."""
    imported = _imports(SIM / f"{module}.py")
    policy = {n for n in imported if n.startswith("pepper_app.policy")}
    assert policy <= {"pepper_app.policy.vocabulary", "pepper_app.policy.vocabulary.TOPICS"}
    assert not any(n.startswith(("torch", "transformers", "sim.sense")) for n in imported)
