"""The lock check (`make lock-check`) passes on the repository and names each kind of drift."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _check_lock() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "check_lock", ROOT / "requirements" / "check_lock.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["check_lock"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def copy(tmp_path: Path) -> Path:
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    shutil.copytree(ROOT / "requirements", tmp_path / "requirements")
    return tmp_path


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text(encoding="utf-8")
    assert old in text, f"{old!r} is not in {path}"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")


def test_the_repository_lock_matches() -> None:
    assert _check_lock().problems(ROOT) == []


def test_a_range_the_pin_left_is_named(copy: Path) -> None:
    _edit(copy / "pyproject.toml", '"numpy>=1.26"', '"numpy<1.0"')
    found = _check_lock().problems(copy)
    assert len(found) == 1 and "numpy<1.0" in found[0] and "make lock" in found[0]


def test_a_new_dependency_without_a_pin_is_named(copy: Path) -> None:
    _edit(copy / "pyproject.toml", '"tqdm>=4.66",', '"tqdm>=4.66", "no-such-package-xyz>=1",')
    found = _check_lock().problems(copy)
    assert found == [found[0]] and "no-such-package-xyz>=1 has no pin" in found[0]


def test_a_pin_without_hash_and_a_cuda_torch_are_named(copy: Path) -> None:
    lock = copy / "requirements" / "lock.txt"
    text = lock.read_text(encoding="utf-8")
    start = text.index("torch==2.13.0+cpu")
    end = text.index("\n", text.index("--hash=", start))
    lock.write_text(text[:start] + "torch==2.13.0" + text[end:], encoding="utf-8")
    found = _check_lock().problems(copy)
    assert any("torch==2.13.0 has no --hash" in p for p in found)
    assert any("not the +cpu build" in p for p in found)


def test_the_command_exits_1_with_one_line_per_problem(
    copy: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _edit(copy / "pyproject.toml", '"numpy>=1.26"', '"numpy<1.0"')
    assert _check_lock().main(["check_lock.py", str(copy)]) == 1
    assert capsys.readouterr().err.count("\n") == 1
