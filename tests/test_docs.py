"""The manual: a short README, a docs/ that builds strictly, an example for every CLI verb.

The docs build is `mkdocs build --strict` with the `validation` of `mkdocs.yml`, so a broken
link or anchor between pages fails it; the second test shows that on a copy with one link broken.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

from pepper_app.cli.main import build_parser

ROOT = Path(__file__).resolve().parent.parent


def _build(root: Path, site: Path) -> subprocess.CompletedProcess[str]:
    # Not --quiet: it raises mkdocs' log level to ERROR, so strict mode never sees a warning.
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_the_docs_build_in_strict_mode(tmp_path: Path) -> None:
    result = _build(ROOT, tmp_path / "site")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "site" / "cli" / "index.html").is_file()


def test_a_broken_anchor_fails_the_docs_build(tmp_path: Path) -> None:
    shutil.copy(ROOT / "mkdocs.yml", tmp_path / "mkdocs.yml")
    shutil.copytree(ROOT / "docs", tmp_path / "docs")
    page = tmp_path / "docs" / "fleet.md"
    text = page.read_text(encoding="utf-8")
    link = "(cli.md#lost-links-and-absent-people)"
    assert link in text
    page.write_text(text.replace(link, "(cli.md#no-such-section)"), encoding="utf-8")
    result = _build(tmp_path, tmp_path / "site")
    assert result.returncode != 0
    assert "no-such-section" in result.stderr


def _verbs(parser: argparse.ArgumentParser, prefix: list[str]) -> Iterator[str]:
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield " ".join(prefix)
        return
    for name, sub in subs[0].choices.items():
        yield from _verbs(sub, [*prefix, name])


def test_every_cli_verb_has_an_example_in_the_reference() -> None:
    reference = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    examples = "\n".join(re.findall(r"```sh\n(.*?)```", reference, re.S))
    verbs = list(_verbs(build_parser(), ["pepper-app"]))
    assert len(verbs) > 20
    assert [v for v in verbs if v not in examples] == []


def test_the_readme_is_a_front_door() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) < 250
    assert "make demo" in readme and "make test" in readme
    for target in re.findall(r"\]\((docs/[^)#]+)", readme):
        assert (ROOT / target).is_file(), target
