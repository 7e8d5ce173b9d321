"""A NAOqi restart mid-session: `pepper-app emulate` killed with SIGKILL and started again
on the same port, with another seed, `DOWN_S` later.

The restarted robot serves its services at once but its people perception reports
nobody for `STARTUP_S` (`--perception-startup`), longer than the person-lost grace:
counted from the reconnection, as it once was, the grace ran out before the robot
could see the person again and the session ended as "person left" after one turn.
The grace now counts from when the robot's perception runs again, so the
conversation resumes with the same user and holds its whole budget.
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

import pytest

from pepper_app.affect.base import AffectEstimator
from pepper_app.affect.config import AffectConfig
from pepper_app.affect.factory import build_estimator
from pepper_app.affect.text import TextAffectModel
from pepper_app.record.store import SessionStore
from pepper_app.session.app_config import load_config
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
from pepper_app.session.runtime import Runtime, SessionSummary
from pepper_app.speech.config import ListenConfig

CLI = [sys.executable, "-m", "pepper_app.cli.main", "emulate"]
SPEED = 20.0
"""The emulated person's pace (short turns); the start-up below is given in wall seconds."""
DOWN_S = 2.0
"""How long the robot stays dead between the SIGKILL and the restart."""
STARTUP_S = 3.5
"""The restarted robot's people-perception start-up, in wall seconds."""
GRACE_S = 2.0
"""`[runtime] person_lost_grace_s`, shorter than the start-up: the case that failed."""
TURNS = 4
FAST = {"reconnect_initial_s": 0.05, "reconnect_max_s": 0.3}
"""A SIGKILL closes the socket, so the loss is seen at once; only the reconnection is hurried."""


@pytest.fixture
def estimator(text_model: TextAffectModel) -> AffectEstimator:
    """A fresh fusion estimator per session, sharing the run's text model."""
    return build_estimator(AffectConfig(), text_model=text_model)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _serve(
    port: int, seed: int, startup_s: float, preexec: Callable[[], None], logs: Path
) -> subprocess.Popen[str]:
    """Start `pepper-app emulate` and wait for its serving line.

    Its output goes to files, not pipes: a pipe nobody reads fills up and blocks
    the emulator mid-call (the robot then sees calls time out).
    """
    logs.mkdir(parents=True, exist_ok=True)
    n = len(list(logs.glob("emulate-*.out")))
    out_path, err_path = logs / f"emulate-{n}.out", logs / f"emulate-{n}.err"
    command = [*CLI, "--listen", f"tcp://127.0.0.1:{port}", "--speed", f"{SPEED:g}"]
    command += ["--seed", str(seed), "--perception-startup", f"{startup_s * SPEED:g}"]
    with out_path.open("w") as out, err_path.open("w") as err:
        proc = subprocess.Popen(command, stdout=out, stderr=err, text=True, preexec_fn=preexec)
    deadline = time.monotonic() + 60
    while "tcp://" not in out_path.read_text():
        assert proc.poll() is None, err_path.read_text()
        assert time.monotonic() < deadline, err_path.read_text()
        time.sleep(0.05)
    return proc


def _session_with_a_restart(
    tmp_path: Path,
    interruptible: Callable[[], None],
    estimator: AffectEstimator,
    grace_s: float,
) -> tuple[SessionSummary, Path]:
    """One session on seed 1; after its first stored turn, SIGKILL, `DOWN_S`, seed 2."""
    port = _free_port()
    logs = tmp_path / "emulator"
    procs = [_serve(port, 1, 0.0, interruptible, logs)]
    killed = threading.Event()
    finished = threading.Event()

    def restart() -> None:
        if not finished.wait(DOWN_S):
            procs.append(_serve(port, 2, STARTUP_S, interruptible, logs))

    def kill_after_first_turn(runtime: Runtime) -> None:
        if not killed.is_set() and runtime.turns:
            killed.set()
            os.kill(procs[0].pid, signal.SIGKILL)
            procs[0].wait()
            threading.Thread(target=restart, daemon=True).start()

    config = load_config(None).with_runtime(turns=TURNS, seed=1, person_lost_grace_s=grace_s)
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
            config,
            options,
            out=None,
            estimator=estimator,
            prepare=lambda rt: rt.on_tick(kill_after_first_turn),
        )
    finally:
        finished.set()
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    assert killed.is_set()
    return summary, db


def test_a_robot_restart_resumes_once_its_perception_runs(
    tmp_path: Path, interruptible: Callable[[], None], estimator: AffectEstimator
) -> None:
    summary, db = _session_with_a_restart(tmp_path, interruptible, estimator, GRACE_S)
    assert summary.status == "completed", summary
    assert summary.turns == TURNS
    with SessionStore(db, readonly=True) as store:
        events = store.events(summary.session_id)
        turns = store.turns(summary.session_id)
    links = [(t, p["connected"]) for t, kind, p in events if kind == "ConnectionChanged"]
    lost = [t for t, up in links if not up]
    assert lost, links
    back = [t for t, up in links if up and t > lost[0]]
    assert back, links
    # The timing that ended the conversation: the restarted robot saw the person again
    # only later than a grace counted from the reconnection would have waited.
    arrived = [t for t, kind, _ in events if kind == "PersonArrived" and t > back[0]]
    assert arrived and arrived[0] - back[0] > GRACE_S, (back, arrived)
    started = [t for t, kind, p in events if kind == "PerceptionChanged" and p["running"]]
    assert started and back[0] < started[0] <= arrived[0], events
    # The turn paused until then, and the conversation went on with the same person.
    absences = [kind for _, kind, _ in events if kind.startswith("person_")]
    assert absences == ["person_lost", "person_back"], absences
    assert not any(back[0] < t.started_at < arrived[0] for t in turns)
    assert any(t.started_at >= arrived[0] for t in turns)
    assert len({s.user_id for s in _sessions(db)}) == 1


def test_without_a_grace_the_restart_ends_the_session_as_person_left(
    tmp_path: Path, interruptible: Callable[[], None], estimator: AffectEstimator
) -> None:
    """A grace of 0 does not wait for the robot's perception: the person left at once."""
    summary, _db = _session_with_a_restart(tmp_path, interruptible, estimator, 0.0)
    assert summary.status == "person_left" and summary.turns < TURNS, summary


def _sessions(db: Path) -> list[Any]:
    with SessionStore(db, readonly=True) as store:
        return list(store.list_sessions())
