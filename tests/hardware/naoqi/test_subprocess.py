"""The backend against `pepper-app emulate` in another process: real kills and real hangs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from hardware.naoqi.robot import NaoqiRobot
from pepper_app.core.clock import WallClock
from pepper_app.core.events import ConnectionChanged, PersonArrived, SpeechDone

CLI = [sys.executable, "-m", "pepper_app.cli.main", "emulate"]


@pytest.fixture
def served(
    interruptible: Callable[[], None], tmp_path: Path
) -> Iterator[tuple[subprocess.Popen[str], str]]:
    """`pepper-app emulate` in a process; its output goes to `tmp_path/emulate.out|err`.

    Files, not pipes: a pipe nobody reads fills up and blocks the emulator mid-call.
    """
    out_path, err_path = tmp_path / "emulate.out", tmp_path / "emulate.err"
    with out_path.open("w") as out, err_path.open("w") as err:
        proc = subprocess.Popen(
            [*CLI, "--listen", "tcp://127.0.0.1:0", "--speed", "20", "--seed", "2"],
            stdout=out,
            stderr=err,
            text=True,
            preexec_fn=interruptible,
        )
    deadline = time.monotonic() + 60
    while "tcp://" not in out_path.read_text():
        assert proc.poll() is None, err_path.read_text()
        assert time.monotonic() < deadline, err_path.read_text()
        time.sleep(0.05)
    line = out_path.read_text().splitlines()[0]
    url = next(w for w in line.split() if w.startswith("tcp://"))
    yield proc, url
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGCONT)
        proc.terminate()
        proc.wait(timeout=10)


def test_a_session_survives_a_real_hang_and_the_emulator_exits_cleanly(
    served: tuple[subprocess.Popen[str], str], make_config: Any, event_log: Any, tmp_path: Path
) -> None:
    proc, url = served
    robot = NaoqiRobot(make_config(url), WallClock())
    robot.connect()
    log = event_log(robot)
    log.wait_event(PersonArrived)  # the simulated person walks in
    robot.say("Hello there, nice to meet you.")
    log.wait_event(SpeechDone)

    os.kill(proc.pid, signal.SIGSTOP)  # hung: the socket stays open, nothing answers
    log.wait_for(
        lambda: any(not e.connected for e in log.of(ConnectionChanged)), "the hang to be caught"
    )
    lost = next(e for e in log.of(ConnectionChanged) if not e.connected)
    assert "stopped answering" in lost.reason
    os.kill(proc.pid, signal.SIGCONT)
    log.wait_for(lambda: robot.is_connected, "the reconnection after SIGCONT")
    robot.say("I am back.")
    log.wait_event(SpeechDone, 2)
    robot.disconnect()

    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=10)
    assert proc.returncode == 0 and "stopped after" in (tmp_path / "emulate.out").read_text()


def test_bad_listen_url_is_a_clear_error_and_non_zero_exit() -> None:
    done = subprocess.run(
        [*CLI, "--listen", "udp://127.0.0.1:1"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 2
    assert "--listen" in done.stderr and "tcp://HOST:PORT" in done.stderr
    assert "Traceback" not in done.stderr


def test_a_taken_port_is_a_clear_error(served: tuple[subprocess.Popen[str], str]) -> None:
    _proc, url = served
    done = subprocess.run(
        [*CLI, "--listen", url, "--no-sim"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode != 0 and "port" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize(
    ("url", "code", "expected"),
    [
        ("tcp://127.0.0.1:9", 4, "cannot connect to NAOqi at tcp://127.0.0.1:9"),
        ("http://127.0.0.1:9559", 2, "field 'url'"),
    ],
)
def test_run_against_an_unreachable_or_malformed_url_fails_clearly(
    url: str, code: int, expected: str, tmp_path: Any
) -> None:
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pepper_app.cli.main",
            "run",
            "--backend",
            "naoqi",
            "--url",
            url,
            "--policy",
            "rules",
            "--no-record",
            "--db",
            str(tmp_path / "s.sqlite"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == code, done.stderr
    assert expected in done.stderr and "Traceback" not in done.stderr
