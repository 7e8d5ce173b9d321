"""Emulator faults during a whole session: each ends resumed or cleanly ended, never a hang
or a traceback (the runtime on the NAOqi backend against the sim-backed emulator).

Faults the robot comes back from (a kill and restart, a hang, slow calls, a
service gone) must resume the conversation: turns completed after the fault,
the whole turn budget reached. Periodic drops may end it as disconnected."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from hardware.naoqi_emulator.emulator import NaoqiEmulator
from hardware.naoqi_emulator.sim_backing import SimBacking
from pepper_app.record.store import SessionStore
from pepper_app.session.app_config import load_config
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
from pepper_app.session.runtime import Runtime

FAST = {
    "heartbeat_s": 0.1,
    "heartbeat_timeout_s": 0.5,
    "reconnect_initial_s": 0.02,
    "reconnect_max_s": 0.2,
}


def _restart_later(emulator: NaoqiEmulator) -> None:
    emulator.kill()
    threading.Timer(1.0, emulator.restart).start()


def _hang_then_resume(emulator: NaoqiEmulator) -> None:
    emulator.hang()
    threading.Timer(1.5, emulator.resume).start()


def _slow(emulator: NaoqiEmulator) -> None:
    emulator.slow(0.2)


def _unregister_leds(emulator: NaoqiEmulator) -> None:
    emulator.unregister("ALLeds")


def _periodic_drops(emulator: NaoqiEmulator) -> None:
    emulator.drop_every(2.0, down_s=0.3)


RESUMED = ("kill_restart", "hang", "slow_calls", "service_unregistered")
"""Faults after which the conversation must go on to its full turn budget."""

FAULTS: dict[str, Callable[[NaoqiEmulator], None]] = {
    "kill_restart": _restart_later,
    "hang": _hang_then_resume,
    "slow_calls": _slow,
    "service_unregistered": _unregister_leds,
    "periodic_drops": _periodic_drops,
}


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_an_emulator_fault_mid_session_resumes_or_ends_cleanly(tmp_path: Path, fault: str) -> None:
    backing = SimBacking("enthusiast", seed=3, speed=20.0)
    emulator = NaoqiEmulator(speed=20.0, backing=backing).start()
    fired = threading.Event()
    turns_at_fault: list[int] = []

    def inject(runtime: Runtime) -> None:
        if not fired.is_set() and runtime.turns:
            fired.set()
            turns_at_fault.append(len(runtime.turns))
            FAULTS[fault](emulator)

    config = load_config(None).with_runtime(turns=3, seed=1, reconnect_wait_s=10.0)
    config = replace(config, policy=replace(config.policy, kind="rules"))
    options = LaunchOptions(
        backend="naoqi",
        robot_overrides={"url": emulator.url, **FAST},
        record=NO_RECORD,
        db=tmp_path / "s.sqlite",
    )
    started = time.monotonic()
    summary: Any = None
    try:
        summary = run_session(config, options, out=None, prepare=lambda rt: rt.on_tick(inject))
    finally:
        if fault == "periodic_drops":
            emulator.stop_dropping()
        time.sleep(0.1)
        emulator.stop()
    assert fired.is_set()
    assert time.monotonic() - started < 120, "the session hung"
    assert summary.status in ("completed", "robot_disconnected"), summary
    if fault in RESUMED:
        assert summary.status == "completed" and summary.turns == 3, summary
        assert summary.turns > turns_at_fault[0], "no turn completed after the fault"
    with SessionStore(tmp_path / "s.sqlite", readonly=True) as store:
        row = store.get_session(summary.session_id)
        turns = store.turns(summary.session_id)
    assert row.ended_at is not None and row.status == summary.status
    assert [t.index for t in turns] == list(range(len(turns))) and len(turns) == summary.turns
