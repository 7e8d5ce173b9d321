"""`pepper-app chat` driven through a pseudo-terminal: two lines typed, two answers, Ctrl-D."""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
import time

import pytest

from pepper_app.cli.main import main


def _read_until(fd: int, marker: bytes, seen: bytearray, timeout_s: float = 120.0) -> None:
    """Read the terminal into `seen` until `marker` appears after what was read before."""
    start = len(seen)
    deadline = time.monotonic() + timeout_s
    while marker not in seen[start:]:
        left = deadline - time.monotonic()
        if left <= 0:
            raise AssertionError(f"no {marker!r} in {bytes(seen[start:])!r}")
        ready, _, _ = select.select([fd], [], [], left)
        if ready:
            try:
                chunk = os.read(fd, 4096)
            except OSError:  # the child closed the terminal
                chunk = b""
            if not chunk:
                raise AssertionError(f"terminal closed before {marker!r}: {bytes(seen)!r}")
            seen += chunk


@pytest.mark.parametrize("policy", ["rules", "gpt"])
def test_two_typed_lines_get_two_answers_and_ctrl_d_ends(policy: str) -> None:
    leader, follower = pty.openpty()
    command = [sys.executable, "-m", "pepper_app.cli.main", "chat", "--policy", policy, "--json"]
    env = {**os.environ, "TERM": "dumb", "OMP_NUM_THREADS": "1"}
    child = subprocess.Popen(
        command, stdin=follower, stdout=follower, stderr=subprocess.DEVNULL, env=env
    )
    os.close(follower)
    seen = bytearray()
    try:
        _read_until(leader, b"you> ", seen)
        os.write(leader, b"I just got back from Lisbon and it was wonderful!\n")
        _read_until(leader, b"you> ", seen)
        os.write(leader, b"My cat has been ill all week.\n")
        _read_until(leader, b"you> ", seen)
        os.write(leader, b"\x04")  # Ctrl-D
        _read_until(leader, b"}", seen)
        assert child.wait(timeout=60) == 0
    finally:
        if child.poll() is None:
            child.kill()
        os.close(leader)
    text = seen.decode("utf-8", "replace").replace("\r", "")
    answers = [line for line in text.splitlines() if line.startswith("robot> ")]
    assert len(answers) == 2, text
    assert all(len(a) > len("robot> ") + 2 for a in answers)
    summary = json.loads(text.strip().splitlines()[-1])
    assert summary["turns"] == 2 and summary["policy"] == policy


def test_chat_rejects_an_unknown_topic(capsys) -> None:
    assert main(["chat", "--topic", "sailing"]) == 2
    assert "--topic 'sailing'" in capsys.readouterr().err
