"""A session killed mid-way: SIGKILL keeps every completed turn; Ctrl-C also closes the record."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from pepper_app.record.store import SessionStore


def _stored_turns(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        with SessionStore(db, readonly=True) as store:
            sessions = store.list_sessions()
            return len(store.turns(sessions[0].id)) if sessions else 0
    except Exception:
        return 0


def _run_until_three_turns_then(
    sig: int, db: Path, cwd: Path, preexec: Callable[[], None]
) -> subprocess.Popen[bytes]:
    """Start a 40-turn session and send `sig` as soon as 3 turns are stored (far from its end)."""
    script = shutil.which("pepper-app") or str(Path(sys.executable).parent / "pepper-app")
    cmd = [script, "run", "--turns", "40", "--no-record", "--quiet", "--db", str(db)]
    proc = subprocess.Popen(
        cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=preexec
    )
    try:
        deadline = time.monotonic() + 180
        while _stored_turns(db) < 3:
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
            assert time.monotonic() < deadline, "no 3 turns within 180 s"
            time.sleep(0.02)
        os.kill(proc.pid, sig)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc


def test_sigkill_keeps_completed_turns(tmp_path: Path, interruptible) -> None:
    db = tmp_path / "s.sqlite"
    proc = _run_until_three_turns_then(signal.SIGKILL, db, tmp_path, interruptible)
    assert proc.returncode == -signal.SIGKILL
    with SessionStore(db, readonly=True) as store:
        (session,) = store.list_sessions()
        turns = store.turns(session.id)
    assert session.status == "running" and session.ended_at is None
    assert len(turns) >= 3
    assert [t.index for t in turns] == list(range(len(turns)))
    assert all(t.robot_text and t.ended_at >= t.started_at for t in turns)


def test_ctrl_c_closes_the_session_record(tmp_path: Path, interruptible) -> None:
    db = tmp_path / "s.sqlite"
    proc = _run_until_three_turns_then(signal.SIGINT, db, tmp_path, interruptible)
    assert proc.stderr is not None
    err = proc.stderr.read().decode()
    assert proc.returncode == 130, err
    assert "pepper-app run: interrupted" in err and "Traceback" not in err
    with SessionStore(db, readonly=True) as store:
        (session,) = store.list_sessions()
        turns = store.turns(session.id)
    assert session.status == "interrupted" and session.ended_at is not None
    assert session.summary["turns"] == len(turns) >= 3
