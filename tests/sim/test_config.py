"""The [robot.sim] table is validated: unknown personas, keys and ranges are named."""

from __future__ import annotations

import pytest

from hardware.factory import make_config
from pepper_app.core.clock import VirtualClock
from pepper_app.core.errors import ConfigError
from sim.config import SimRobotConfig
from sim.personas import PERSONAS
from sim.robot import SimRobot


def test_factory_builds_a_sim_config() -> None:
    config = make_config("sim", {"persona": "skeptic", "seed": 3, "stay_turns": 4}, "[robot.sim]")
    assert isinstance(config, SimRobotConfig)
    assert (config.persona, config.seed, config.stay_turns) == ("skeptic", 3, 4)
    assert config.effective_person_id == "skeptic"


def test_unknown_persona_names_it_and_the_known_ones() -> None:
    with pytest.raises(ConfigError) as err:
        make_config("sim", {"persona": "pirate"}, "[robot.sim]")
    message = str(err.value)
    assert "pirate" in message and "persona" in message
    for name in PERSONAS:
        assert name in message


def test_robot_rejects_a_directly_built_bad_config(clock: VirtualClock) -> None:
    with pytest.raises(ConfigError, match="pirate"):
        SimRobot(SimRobotConfig(persona="pirate"), clock)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("physics_hz", 0.0),
        ("observation_hz", -1.0),
        ("speech_words_per_s", 0.0),
        ("arrive_after_s", -2.0),
        ("stay_turns", 0),
        ("leave_after_s", -1.0),
    ],
)
def test_out_of_range_values_name_the_field(field: str, value: float) -> None:
    with pytest.raises(ConfigError) as err:
        make_config("sim", {field: value}, "[robot.sim]")
    assert err.value.field == field
    assert err.value.where == "[robot.sim]"


def test_unknown_key_and_wrong_type_are_rejected() -> None:
    with pytest.raises(ConfigError, match="gravity"):
        make_config("sim", {"gravity": 9.8}, "[robot.sim]")
    with pytest.raises(ConfigError, match="seed"):
        make_config("sim", {"seed": "zero"}, "[robot.sim]")
