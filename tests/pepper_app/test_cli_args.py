"""Argument quirks the fuzzers found: a `--option=--` value and a non-string backend."""

from __future__ import annotations

from pathlib import Path

import pytest

from pepper_app.cli.main import main
from pepper_app.core.errors import ConfigError
from pepper_app.session.app_config import load_config


@pytest.mark.parametrize(
    "argv", [["emulate", "--seed=--"], ["run", "--turns=--"], ["tree", "show", "--dot=--", "x"]]
)
def test_a_double_dash_value_is_refused_not_dropped(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    name = argv[1].split("=")[0] if argv[0] != "tree" else "--dot"
    assert f"argument {name}: expected a value, got '--'" in capsys.readouterr().err


def test_a_backend_that_is_not_a_string_is_a_config_error(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text("[robot]\nbackend = []\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="backend"):
        load_config(path)
