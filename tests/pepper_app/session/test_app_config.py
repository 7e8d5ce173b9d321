"""The TOML configuration: a bad value names the file, field, value and what was expected."""

from __future__ import annotations

from pathlib import Path

import pytest

from pepper_app.core.errors import ConfigError
from pepper_app.session.app_config import AppConfig, load_config
from sim.config import SimRobotConfig

GOOD = """
[runtime]
tree = "baseline"
turns = 4
tick_hz = 20
listen_timeout_s = 5.5
reprompts = 2
seed = 9

[reward]
affect_weight = 0.5
self_report_weight = 1

[output]
db = "runs/study.sqlite"

[bus]
listen = ["tcp/127.0.0.1:0"]

[affect]
min_confidence = 0.1

[policy]
kind = "rules"
deadline_ms = 150

[robot]
backend = "sim"

[robot.sim]
persona = "introvert"
seed = 4
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "pepper.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_defaults_without_a_file() -> None:
    config = load_config(None)
    assert config == AppConfig()
    assert config.runtime.tree == "session" and config.runtime.tick_hz == 10.0
    assert config.policy.deadline_ms == 4000.0 and config.policy.filler_ms == 500.0
    assert isinstance(config.robot_config(), SimRobotConfig)


def test_a_full_file(tmp_path: Path) -> None:
    config = load_config(write(tmp_path, GOOD))
    assert config.runtime.tree == "baseline" and config.runtime.turns == 4
    assert config.runtime.tick_hz == 20.0 and config.runtime.reprompts == 2
    assert config.reward.self_report_weight == 1.0
    assert config.output.db == Path("runs/study.sqlite")
    assert config.policy.deadline_ms == 150.0 and config.affect.min_confidence == 0.1
    robot = config.robot_config(persona="skeptic")
    assert isinstance(robot, SimRobotConfig)
    assert robot.persona == "skeptic" and robot.seed == 4


@pytest.mark.parametrize(
    ("text", "fragments"),
    [
        ("[runtime]\nturns = 0\n", ("[runtime]", "'turns' = 0", "[1, 1000]")),
        ("[runtime]\nturns = 'many'\n", ("'turns' = 'many'", "int")),
        ("[runtime]\ntick = 5\n", ("'tick'", "known field", "tick_hz")),
        ("[runtime]\ntorch_threads = -1\n", ("'torch_threads' = -1",)),
        ("[runtim]\n", ("'runtim'", "known section", "runtime")),
        ("runtime = 3\n", ("'runtime' = 3", "a table [runtime]")),
        ("[reward]\naffect_weight = 0\nself_report_weight = 0\n", ("at least one weight",)),
        ("[reward]\nreaction = 'mood'\n", ("[reward]", "'reaction' = 'mood'", "'valence-change'")),
        ("[policy]\nkind = 'magic'\n", ("[policy]", "'kind' = 'magic'", "'gpt'", "'rules'")),
        ("[policy]\ndeadline_ms = 0\n", ("deadline_ms",)),
        ("[policy]\nfiller_ms = -1\n", ("'filler_ms' = -1",)),
        ("[policy]\nfiller_ms = 'soon'\n", ("filler_ms",)),
        ("[bus]\nlisten = ['nowhere']\n", ("listen[0]", "zenoh endpoint")),
        ("[robot]\nbackend = 'webots'\n", ("[robot]", "'backend' = 'webots'", "naoqi, sim")),
        ("[robot.sim]\npersona = 'ghost'\n", ("[robot.sim]", "'ghost'", "known persona")),
        ("[robot.sim]\nwings = 2\n", ("[robot.sim]", "'wings'", "known field")),
        ("[robot]\nsim = 1\n", ("'sim' = 1", "a table [robot.sim]")),
        ("[runtime\n", ("<syntax>", "valid TOML")),
    ],
)
def test_bad_values_are_named(tmp_path: Path, text: str, fragments: tuple[str, ...]) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, message


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="readable TOML file"):
        load_config(tmp_path / "nope.toml")


def test_runtime_overrides_are_validated() -> None:
    config = load_config(None).with_runtime(turns=3, seed=2)
    assert config.runtime.turns == 3 and config.runtime.seed == 2
    with pytest.raises(ConfigError, match="tick_hz"):
        config.with_runtime(tick_hz=0.0)
