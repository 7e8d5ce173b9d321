"""Check that the lock still matches pyproject.toml (run by `make lint`, so by CI).

The lock (`requirements/lock.txt`, written by `make lock`) is what `make demo` and `make test`
install. It goes stale when someone edits a range in pyproject.toml without re-locking, and then
a fresh machine installs versions the project never declared. This check fails when:

- a requirement of pyproject.toml (`dependencies`, the `dev` and `vision` extras) or of
  `requirements/extra.in` has no exact pin in the lock, or its pin falls outside the range;
- a pin in the lock or in `requirements/nodeps.txt` carries no hash (pip's `--require-hashes`
  would refuse the whole file, so this names the line instead);
- torch is pinned to anything but a `+cpu` build (any other build is a multi-GB CUDA download).

It reads files only; it never asks a package index, so it gives the same answer offline.

Usage: `python requirements/check_lock.py [ROOT]`; exit 0 when the lock matches, 1 with one line
per problem otherwise.
"""

from __future__ import annotations

import re
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

from packaging.requirements import InvalidRequirement, Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s\\;]+)")
_EXTRAS = ("dev", "vision")


@dataclass(frozen=True)
class Pin:
    """One exact pin of a lock file: its version, its hashes and the line it starts on."""

    version: Version
    hashes: int
    line: int


def read_pins(path: Path) -> dict[str, Pin]:
    """Pins of a pip requirements file in hash mode, keyed by canonical name.

    A pin runs from its `name==version` line over its `--hash=` continuation lines.
    """
    pins: dict[str, Pin] = {}
    name = ""
    for number, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        line = raw.strip()
        match = _PIN.match(line)
        if match:
            name = canonicalize_name(match.group(1))
            pins[name] = Pin(Version(match.group(2)), line.count("--hash="), number)
        elif line.startswith("--hash=") and name:
            pin = pins[name]
            pins[name] = Pin(pin.version, pin.hashes + 1, pin.line)
        elif not line.startswith("#"):
            name = ""
    return pins


def declared(root: Path) -> list[tuple[str, str]]:
    """Requirement strings the lock must satisfy, each with where it was declared."""
    project = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    found = [("pyproject.toml [project.dependencies]", text) for text in project["dependencies"]]
    for extra in _EXTRAS:
        where = f"pyproject.toml [project.optional-dependencies.{extra}]"
        found += [(where, text) for text in project["optional-dependencies"][extra]]
    extra_in = root / "requirements" / "extra.in"
    for line in extra_in.read_text(encoding="utf-8").splitlines():
        text = line.split("#", 1)[0].strip()
        if text:
            found.append(("requirements/extra.in", text))
    return found


def problems(root: Path) -> list[str]:
    """Every way the lock under `root` fails to match its inputs; empty when it matches."""
    lock_path = root / "requirements" / "lock.txt"
    pins = read_pins(lock_path)
    found: list[str] = []
    for where, text in declared(root):
        try:
            requirement = Requirement(text)
        except InvalidRequirement as exc:
            found.append(f"{where}: cannot read {text!r}: {exc}")
            continue
        if requirement.marker is not None and not requirement.marker.evaluate({"extra": ""}):
            continue
        pin = pins.get(canonicalize_name(requirement.name))
        if pin is None:
            found.append(f"{where}: {requirement} has no pin in {lock_path.name}; run `make lock`")
        elif not requirement.specifier.contains(pin.version, prereleases=True):
            found.append(
                f"{where}: {requirement} does not admit the locked {requirement.name}=="
                f"{pin.version} ({lock_path.name} line {pin.line}); run `make lock`"
            )
    for path in (lock_path, root / "requirements" / "nodeps.txt"):
        for name, pin in read_pins(path).items():
            if pin.hashes == 0:
                found.append(f"{path.name} line {pin.line}: {name}=={pin.version} has no --hash")
    torch = pins.get("torch")
    if torch is not None and torch.version.local != "cpu":
        found.append(
            f"{lock_path.name} line {torch.line}: torch=={torch.version} is not the +cpu build "
            "(pin torch==2.13.0 in requirements/extra.in and re-lock)"
        )
    return found


def main(argv: list[str]) -> int:
    """Print each problem on one line; 0 when the lock matches, 1 otherwise."""
    root = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parent.parent
    found = problems(root)
    for problem in found:
        print(f"lock: {problem}", file=sys.stderr)
    if not found:
        print("lock: requirements/lock.txt matches pyproject.toml")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
