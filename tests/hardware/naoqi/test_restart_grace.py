"""A NAOqi restart mid-session: `pepper-app emulate` killed with SIGKILL and started again
on the same port. The restarted robot perceives nobody for a moment; within
`[runtime] person_lost_grace_s` (counted from the reconnection) that is not a person
who left, so the conversation resumes with the same user and holds its whole budget.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from pepper_app.config import load_config
from pepper_app.launch import NO_RECORD, LaunchOptions, run_session
from pepper_app.runner import Runtime, SessionSummary
from pepper_app.speech.config import ListenConfig
from pepper_app.store import SessionStore

CLI = [sys.executable, "-m", "pepper_app.cli.main", "emulate"]
FAST = {
    "heartbeat_s": 0.1,
    "heartbeat_timeout_s": 0.5,
    "reconnect_initial_s": 0.05,
    "reconnect_max_s": 0.3,
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _serve(port: int, preexec: Callable[[], None], logs: Path) -> subprocess.Popen[str]:
    """Start `pepper-app emulate` and wait for its serving line.

    Its output goes to files, not pipes: a pipe nobody reads fills up and blocks
    the emulator mid-call (the robot then sees calls time out).
    """
    logs.mkdir(parents=True, exist_ok=True)
    n = len(list(logs.glob("emulate-*.out")))
    out_path, err_path = logs / f"emulate-{n}.out", logs / f"emulate-{n}.err"
    with out_path.open("w") as out, err_path.open("w") as err:
        proc = subprocess.Popen(
            [*CLI, "--listen", f"tcp://127.0.0.1:{port}", "--speed", "20", "--seed", "2"],
            stdout=out,
            stderr=err,
            text=True,
            preexec_fn=preexec,
        )
    deadline = time.monotonic() + 60
    while "tcp://" not in out_path.read_text():
        assert proc.poll() is None, err_path.read_text()
        assert time.monotonic() < deadline, err_path.read_text()
        time.sleep(0.05)
    return proc


def _session_with_a_restart(
    tmp_path: Path, interruptible: Callable[[], None], grace_s: float
) -> tuple[SessionSummary, Path]:
    port = _free_port()
    logs = tmp_path / "emulator"
    procs = [_serve(port, interruptible, logs)]
    killed = threading.Event()

    def restart() -> None:
        procs.append(_serve(port, interruptible, logs))

    def kill_after_first_turn(runtime: Runtime) -> None:
        if not killed.is_set() and runtime.turns:
            killed.set()
            os.kill(procs[0].pid, signal.SIGKILL)
            procs[0].wait()
            threading.Thread(target=restart, daemon=True).start()

    config = load_config(None).with_runtime(turns=4, seed=1, person_lost_grace_s=grace_s)
    config = replace(
        config,
        policy=replace(config.policy, kind="rules"),
        listen=ListenConfig(engine="wordspot"),
    )
    db = tmp_path / "s.sqlite"
    options = LaunchOptions(
        backend="naoqi",
        robot_overrides={"url": f"tcp://127.0.0.1:{port}", **FAST},
        record=NO_RECORD,
        db=db,
    )
    try:
        summary = run_session(
            config, options, out=None, prepare=lambda rt: rt.on_tick(kill_after_first_turn)
        )
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    assert killed.is_set() and len(procs) == 2
    return summary, db


def test_a_robot_restart_within_the_grace_resumes_with_the_same_user(
    tmp_path: Path, interruptible: Callable[[], None]
) -> None:
    summary, db = _session_with_a_restart(tmp_path, interruptible, grace_s=5.0)
    assert summary.status == "completed", summary
    assert summary.turns == 4
    with SessionStore(db, readonly=True) as store:
        events = store.events(summary.session_id)
        turns = store.turns(summary.session_id)
    links = [(t, p["connected"]) for t, kind, p in events if kind == "ConnectionChanged"]
    lost = [t for t, up in links if not up]
    back = [t for t, up in links if up and lost and t > lost[0]]
    assert lost and back, links
    absences = [(kind, p) for _, kind, p in events if kind.startswith("person_")]
    assert "person_gone" not in [k for k, _ in absences], absences
    assert any(t.started_at >= back[0] for t in turns)
    assert len({s.user_id for s in _sessions(db)}) == 1


def test_without_a_grace_the_restart_ends_the_session_as_person_left(
    tmp_path: Path, interruptible: Callable[[], None]
) -> None:
    """The bug this grace fixes, reproduced with the grace switched off."""
    summary, _db = _session_with_a_restart(tmp_path, interruptible, grace_s=0.0)
    assert summary.status == "person_left" and summary.turns < 4, summary


def _sessions(db: Path) -> list[Any]:
    with SessionStore(db, readonly=True) as store:
        return list(store.list_sessions())
