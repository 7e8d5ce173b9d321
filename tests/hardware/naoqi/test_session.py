"""A whole session of the runtime on the NAOqi backend, against the sim-backed emulator."""

from __future__ import annotations

import threading
from dataclasses import replace
from pathlib import Path
from typing import Any

from hardware.naoqi_emulator.emulator import NaoqiEmulator
from hardware.naoqi_emulator.sim_backing import SimBacking
from pepper_app.record.store import SessionStore
from pepper_app.session.app_config import load_config
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
from pepper_app.speech.config import ListenConfig

FAST = {
    "heartbeat_s": 0.1,
    "heartbeat_timeout_s": 0.5,
    "reconnect_initial_s": 0.02,
    "reconnect_max_s": 0.2,
}


def _run(emulator: NaoqiEmulator, db: Path, turns: int, prepare: Any = None) -> Any:
    config = load_config(None).with_runtime(turns=turns, seed=1)
    config = replace(
        config,
        policy=replace(config.policy, kind="rules"),
        listen=ListenConfig(engine="wordspot"),
    )
    options = LaunchOptions(
        backend="naoqi",
        robot_overrides={"url": emulator.url, **FAST},
        record=NO_RECORD,
        db=db,
    )
    return run_session(config, options, out=None, prepare=prepare)


def test_a_whole_session_runs_through_the_naoqi_backend(tmp_path: Path) -> None:
    backing = SimBacking("enthusiast", seed=1, speed=20.0)
    with NaoqiEmulator(speed=20.0, backing=backing) as emulator:
        summary = _run(emulator, tmp_path / "s.sqlite", turns=3)
        assert summary.status == "completed" and summary.turns == 3
        assert summary.backend == "naoqi"
        assert len(emulator.said) >= 4  # greeting, prompts/responses, farewell
        assert emulator.calls("ALSpeechRecognition", "setVocabulary")
    with SessionStore(tmp_path / "s.sqlite") as store:
        assert len(store.turns(summary.session_id)) == 3


def test_a_kill_mid_session_waits_for_the_robot_and_completes(tmp_path: Path) -> None:
    """Kill the emulator after the first turn, bring it back on its port 1.5 s later:
    the backend reconnects, the tree resumes, and the whole budget is held and stored."""
    backing = SimBacking("enthusiast", seed=2, speed=20.0)
    emulator = NaoqiEmulator(speed=20.0, backing=backing).start()
    port = emulator.port
    killed = threading.Event()
    restarted = threading.Event()

    def restart() -> None:
        emulator.restart()
        restarted.set()

    def kill_after_first_turn(runtime: Any) -> None:
        if not killed.is_set() and len(runtime.turns) >= 1:
            killed.set()
            emulator.kill()
            threading.Timer(1.5, restart).start()

    try:
        summary = _run(
            emulator,
            tmp_path / "s.sqlite",
            turns=4,
            prepare=lambda rt: rt.on_tick(kill_after_first_turn),
        )
    finally:
        restarted.wait(10.0)
        emulator.stop()
    assert killed.is_set() and restarted.is_set() and emulator.port == port
    assert summary.status == "completed" and summary.exit_code == 0, summary
    assert summary.turns == 4
    with SessionStore(tmp_path / "s.sqlite") as store:
        stored = store.turns(summary.session_id)
        events = store.events(summary.session_id)
    assert [t.index for t in stored] == [0, 1, 2, 3]
    assert all(t.robot_text for t in stored)
    links = [(t, p["connected"]) for t, kind, p in events if kind == "ConnectionChanged"]
    lost = [t for t, up in links if not up]
    back = [t for t, up in links if up and lost and t > lost[0]]
    assert len(lost) == 1 and back, links
    assert back[0] - lost[0] >= 1.0  # the link really was down while the emulator was
    assert any(t.started_at >= back[0] for t in stored)  # turns went on after it came back
