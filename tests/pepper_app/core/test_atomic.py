"""`pepper_app.core.atomic`: a writer killed with SIGKILL mid-save leaves the old or new version.

Each test runs a real writer in a child process that saves version after version
as fast as it can, kills it at seeded random moments and checks what is on disk:
always one whole version, never a torn one; the next write removes the leftovers.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pepper_app.core.atomic import atomic_dir, atomic_path, recover_dir, write_bytes, write_text
from pepper_app.core.errors import DataError
from pepper_app.policy.preference import PREFERENCE_FILE, PreferenceModel

SIZE = 2_000_000

FILE_WRITER = f"""
import sys
from pepper_app.core.atomic import write_bytes
path = sys.argv[1]
v = 0
print("ready", flush=True)
while True:
    v += 1
    write_bytes(path, v.to_bytes(4, "little") * ({SIZE} // 4))
"""

DIR_WRITER = """
import sys
from pathlib import Path
from pepper_app.core.atomic import atomic_dir
path = Path(sys.argv[1])
v = 0
print("ready", flush=True)
while True:
    v += 1
    with atomic_dir(path, keep=False) as tmp:
        for name in ("weights", "state", "meta"):
            (tmp / name).write_bytes(str(v).encode() * 200_000)
"""

PREFERENCE_WRITER = """
import sys
import numpy as np
from pepper_app.policy.preference import PreferenceModel
embed = lambda texts: np.ones((len(texts), 64))
model = PreferenceModel(embed)
print("ready", flush=True)
while True:
    model.observe("hello there", 0.5)
    model.save(sys.argv[1])
"""


def _kill_at_random(script: str, target: Path, rng: random.Random) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", script, str(target)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.05 + rng.random() * 0.25)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)


def _check_file(path: Path) -> int:
    data = path.read_bytes()
    assert len(data) == SIZE, f"torn file: {len(data)} bytes"
    head = data[:4]
    assert data == head * (SIZE // 4), "a mix of two versions"
    return int.from_bytes(head, "little")


@pytest.mark.parametrize("seed", range(4))
def test_a_killed_file_writer_leaves_one_whole_version(tmp_path: Path, seed: int) -> None:
    rng = random.Random(seed)
    target = tmp_path / "adapter.bin"
    versions = []
    for _ in range(2):
        _kill_at_random(FILE_WRITER, target, rng)
        versions.append(_check_file(target))
    write_bytes(target, (0).to_bytes(4, "little") * (SIZE // 4))
    assert _check_file(target) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["adapter.bin"]  # leftovers removed


@pytest.mark.parametrize("seed", range(3))
def test_a_killed_directory_writer_leaves_one_whole_version(tmp_path: Path, seed: int) -> None:
    rng = random.Random(100 + seed)
    target = tmp_path / "user"
    for _ in range(2):
        _kill_at_random(DIR_WRITER, target, rng)
        recover_dir(target)
        contents = {p.name: p.read_bytes() for p in target.iterdir()}
        assert sorted(contents) == ["meta", "state", "weights"]
        versions = set(contents.values())
        assert len(versions) == 1, "files of two versions side by side"
    with atomic_dir(target, keep=False) as tmp:
        (tmp / "weights").write_text("fresh")
    assert [p.name for p in tmp_path.iterdir()] == ["user"]
    assert [p.name for p in target.iterdir()] == ["weights"]


def test_a_killed_preference_save_leaves_a_loadable_model(tmp_path: Path) -> None:
    rng = random.Random(7)
    embed = lambda texts: np.ones((len(texts), 64))  # noqa: E731
    for _ in range(3):
        _kill_at_random(PREFERENCE_WRITER, tmp_path, rng)
        model = PreferenceModel(embed)
        assert model.load(tmp_path) and model.n >= 1
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == [
        PREFERENCE_FILE
    ]


def test_an_error_inside_leaves_the_old_version(tmp_path: Path) -> None:
    target = tmp_path / "meta.json"
    write_text(target, json.dumps({"v": 1}))
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text('{"v": 2')
        raise RuntimeError("writer failed half-way")
    assert json.loads(target.read_text()) == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["meta.json"]
    d = tmp_path / "d"
    with atomic_dir(d) as tmp:
        (tmp / "a").write_text("1")
    with pytest.raises(RuntimeError), atomic_dir(d) as tmp:
        (tmp / "a").write_text("2")
        raise RuntimeError("boom")
    assert (d / "a").read_text() == "1"


def test_keep_carries_the_files_a_writer_did_not_rewrite(tmp_path: Path) -> None:
    d = tmp_path / "user"
    with atomic_dir(d) as tmp:
        (tmp / "adapter").write_text("a1")
        (tmp / "preference").write_text("p1")
    with atomic_dir(d) as tmp:
        (tmp / "adapter").write_text("a2")
    assert (d / "adapter").read_text() == "a2" and (d / "preference").read_text() == "p1"


def test_a_moved_aside_directory_is_put_back(tmp_path: Path) -> None:
    """Where the atomic swap is unavailable, a kill between the two renames is recovered."""
    d = tmp_path / "user"
    d.mkdir()
    (d / "a").write_text("old")
    os.rename(d, tmp_path / ".user.999999.abcd.old")
    recover_dir(d)
    assert (d / "a").read_text() == "old"


def test_a_bit_flipped_preference_file_is_a_data_error(tmp_path: Path) -> None:
    embed = lambda texts: np.ones((len(texts), 8))  # noqa: E731
    model = PreferenceModel(embed)
    model.observe("hi", 1.0)
    model.save(tmp_path)
    raw = bytearray((tmp_path / PREFERENCE_FILE).read_bytes())
    raw[3] ^= 0xFF
    (tmp_path / PREFERENCE_FILE).write_bytes(bytes(raw))
    with pytest.raises(DataError):
        PreferenceModel(embed).load(tmp_path)
