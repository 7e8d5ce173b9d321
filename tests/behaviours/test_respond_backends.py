"""The filler in whole sessions: the simulator and the NAOqi backend (against the emulator).

A policy that takes longer than `[policy] filler_ms` gets a filler with a
gesture on either backend, then its own reply; the store keeps the turn's
timing extras.
"""

from __future__ import annotations

import io
from dataclasses import replace
from pathlib import Path

from hardware.naoqi.robot import ANIMATIONS
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from hardware.naoqi_emulator.sim_backing import SimBacking
from pepper_app.policy.rules import FILLERS
from pepper_app.record.store import SessionStore, TurnRecord
from pepper_app.session.app_config import AppConfig, load_config
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
from pepper_app.speech.config import ListenConfig

from .conftest import DelayedRules

ALL_FILLERS = {f for options in FILLERS.values() for f in options}
FAST_LINK = {
    "heartbeat_s": 0.1,
    "heartbeat_timeout_s": 0.5,
    "reconnect_initial_s": 0.02,
    "reconnect_max_s": 0.2,
}


def _config(turns: int) -> AppConfig:
    config = load_config(None).with_runtime(turns=turns, seed=3)
    return replace(
        config,
        policy=replace(config.policy, filler_ms=100.0, deadline_ms=3000.0),
        listen=ListenConfig(engine="wordspot"),
    )


def _answered(db: Path, session_id: int) -> list[TurnRecord]:
    with SessionStore(db) as store:
        return [t for t in store.turns(session_id) if "first_word_s" in t.extras]


def _check_turns(turns: list[TurnRecord]) -> None:
    assert turns
    for turn in turns:
        assert turn.response_source == "delayed"
        assert 0.1 <= turn.extras["filler_s"] <= turn.extras["first_word_s"] + 1e-9
        assert turn.extras["policy_s"] >= 0.3


def test_the_simulator_says_a_filler_then_the_slow_reply(tmp_path: Path) -> None:
    out = io.StringIO()
    options = LaunchOptions(
        backend="sim", robot_overrides={"seed": 3}, record=NO_RECORD, db=tmp_path / "s.sqlite"
    )
    summary = run_session(_config(2), options, out=out, policy=DelayedRules(delay_s=0.3))
    _check_turns(_answered(tmp_path / "s.sqlite", summary.session_id))
    lines = [line.split(": ", 1)[-1] for line in out.getvalue().splitlines() if "pepper:" in line]
    fillers = [i for i, line in enumerate(lines) if line in ALL_FILLERS]
    assert fillers and all(lines[i + 1] not in ALL_FILLERS for i in fillers)


def test_the_naoqi_backend_says_a_filler_with_an_animation(tmp_path: Path) -> None:
    backing = SimBacking("enthusiast", seed=3, speed=20.0)
    with NaoqiEmulator(speed=20.0, backing=backing) as emulator:
        options = LaunchOptions(
            backend="naoqi",
            robot_overrides={"url": emulator.url, **FAST_LINK},
            record=NO_RECORD,
            db=tmp_path / "s.sqlite",
        )
        summary = run_session(_config(2), options, out=None, policy=DelayedRules(delay_s=0.3))
        said = list(emulator.said)
        animations = list(emulator.animations)
    assert summary.status == "completed"
    _check_turns(_answered(tmp_path / "s.sqlite", summary.session_id))
    assert set(said) & ALL_FILLERS
    filler_moves = {ANIMATIONS[g] for g in ("calm", "yes", "think")}
    assert set(animations) & filler_moves
