"""Behaviour trees shipped as package data (BT.CPP v4 XML), found by name.

`session` is the emotion-aware condition, `baseline` the control condition;
`turn` and `baseline_turn` are the subtrees they include.
"""

from __future__ import annotations

from pathlib import Path

from pepper_app.core.errors import UsageError

TREES_DIR = Path(__file__).resolve().parent


def tree_names() -> list[str]:
    """The names of the shipped trees (file stems)."""
    return sorted(p.stem for p in TREES_DIR.glob("*.xml"))


def find_tree(name_or_path: str | Path) -> Path:
    """The XML file of a shipped tree name, or of an existing path to an .xml file."""
    candidate = Path(name_or_path).expanduser()
    if candidate.suffix == ".xml" or candidate.parent != Path("."):
        if candidate.is_file():
            return candidate.resolve()
        raise UsageError(f"tree file '{name_or_path}' does not exist (expected an XML file)")
    shipped = TREES_DIR / f"{name_or_path}.xml"
    if shipped.is_file():
        return shipped
    if candidate.is_file():
        return candidate.resolve()
    known = ", ".join(tree_names())
    raise UsageError(
        f"unknown tree '{name_or_path}': expected one of {known}, or a path to an .xml file"
    )
