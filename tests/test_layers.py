"""The import-linter contracts in pyproject.toml hold, and they catch a back edge.

The layers (docs/architecture.md) are enforced by `lint-imports`; this test runs
it on the project as it is (kept) and on copies with one deliberate bad edge each
(broken), so a contract that silently stopped checking anything fails here.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pepper_app", "behaviours", "hardware", "sim", "trees")
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(root: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run(
        [str(LINT)], cwd=root, env=env, capture_output=True, text=True, timeout=300
    )


def _copy(tmp_path: Path) -> Path:
    keep = shutil.ignore_patterns("*.safetensors", "*.bin", "*.jsonl", "__pycache__", "*.png")
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=keep)
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def _add(root: Path, module: Path, line: str) -> subprocess.CompletedProcess[str]:
    with (root / module).open("a", encoding="utf-8") as f:
        f.write(f"\n{line}  # noqa: E402,F401\n")
    return _lint(root)


def test_the_layers_hold() -> None:
    result = _lint(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "BROKEN" not in result.stdout


def test_a_policy_module_importing_a_leaf_breaks_the_layers(tmp_path: Path) -> None:
    result = _add(
        _copy(tmp_path), Path("pepper_app/policy/rules.py"), "from behaviours.learn import Learn"
    )
    assert result.returncode != 0
    assert "pepper_app.policy.rules -> behaviours.learn" in result.stdout


def test_the_simulator_importing_the_naoqi_backend_is_refused(tmp_path: Path) -> None:
    result = _add(_copy(tmp_path), Path("sim/world.py"), "import hardware.naoqi.robot")
    assert result.returncode != 0
    assert "sim.world -> hardware.naoqi.robot" in result.stdout


def test_the_session_reaching_up_into_the_command_line_is_refused(tmp_path: Path) -> None:
    result = _add(
        _copy(tmp_path),
        Path("pepper_app/session/assembly.py"),
        "from pepper_app.cli.listen import run",
    )
    assert result.returncode != 0
    assert "Only the command line imports the command line BROKEN" in result.stdout
    assert "pepper_app.session.assembly -> pepper_app.cli.listen" in result.stdout


def test_a_cycle_between_two_study_modules_is_refused(tmp_path: Path) -> None:
    result = _add(
        _copy(tmp_path),
        Path("pepper_app/study/design.py"),
        "from pepper_app.study.codebook import write_codebook",
    )
    assert result.returncode != 0
    assert "No cycles between the modules of a package BROKEN" in result.stdout
    assert ".design -> .codebook" in result.stdout


def test_the_backend_importing_its_emulator_is_refused(tmp_path: Path) -> None:
    result = _add(
        _copy(tmp_path),
        Path("hardware/naoqi/robot.py"),
        "import hardware.naoqi_emulator.emulator",
    )
    assert result.returncode != 0
    assert "The NAOqi backend never imports the simulator or the emulator BROKEN" in result.stdout
