"""The scripts in examples/ run and do what their docstrings say (so they cannot rot)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(script: str, *args: str) -> str:
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


def test_a_custom_leaf_runs_in_a_custom_tree() -> None:
    out = _run("custom_leaf.py", "--turns", "2")
    assert out.strip().splitlines()[-1].startswith("completed: 2 turns")


def test_a_session_driven_from_python_stores_its_turns() -> None:
    out = _run("session_from_python.py", "--turns", "2")
    assert "completed after" in out
    assert out.count("    person: ") == 2 and out.count("    robot:  ") == 2


def test_a_recording_reads_back_with_its_transcript(tmp_path: Path) -> None:
    out = _run("read_recording.py")
    transcript = out.split("transcript:\n", 1)[1].splitlines()
    assert transcript[0].strip().startswith("pepper: Hello")
    assert "/affect/fused/valence" in out


def test_a_missing_recording_is_a_clear_error(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / "read_recording.py"), str(tmp_path / "none.rrd")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2 and "no such file" in result.stderr


@pytest.mark.parametrize("script", sorted(p.name for p in EXAMPLES.glob("*.py")))
def test_every_example_documents_how_to_run_it(script: str) -> None:
    text = (EXAMPLES / script).read_text(encoding="utf-8")
    assert f"python examples/{script}" in text
