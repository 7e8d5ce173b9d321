"""`run --sessions N`: conversations one after another in one process, models loaded once."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

import pepper_app.affect.factory as affect_factory
from pepper_app.policy.config import PolicyConfig
from pepper_app.record.store import SessionStore
from pepper_app.session.app_config import AppConfig, RuntimeConfig
from pepper_app.session.assembly import LaunchOptions
from pepper_app.session.lobby import run_sessions
from pepper_app.session.runtime import SessionSummary


def test_three_sessions_load_the_models_once_and_store_each_apart(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    loads: list[object] = []
    real = affect_factory.load_text_model

    def counting(config: object) -> object:
        loads.append(config)
        return real(config)  # type: ignore[arg-type]

    monkeypatch.setattr(affect_factory, "load_text_model", counting)
    config = AppConfig(runtime=RuntimeConfig(turns=2, seed=5), policy=PolicyConfig(kind="rules"))
    record = tmp_path / "lobby.rrd"
    options = LaunchOptions(backend="sim", record=record, db=tmp_path / "s.sqlite")
    seen: list[int] = []
    fds: list[int] = []

    def ended(summary: SessionSummary) -> None:
        seen.append(summary.seed)
        fds.append(len(os.listdir("/proc/self/fd")))

    lobby = run_sessions(config, options, 3, out=None, on_session=ended)
    # A session may end with a descriptor still closing on a native thread (a
    # recording's file sink); a leak is one that stays.
    settle = time.monotonic() + 5.0
    while len(os.listdir("/proc/self/fd")) > fds[1] and time.monotonic() < settle:
        time.sleep(0.05)
    assert len(os.listdir("/proc/self/fd")) <= fds[1], f"file descriptors leak per session: {fds}"
    assert len(loads) == 1, "the text model loaded once for all sessions"
    assert not lobby.interrupted and lobby.exit_code == 0
    assert [s.status for s in lobby.sessions] == ["completed"] * 3
    assert seen == [5, 6, 7]  # each visitor is a new simulation
    assert [Path(s.record or "").name for s in lobby.sessions] == [
        "lobby-001.rrd",
        "lobby-002.rrd",
        "lobby-003.rrd",
    ]
    assert all(Path(s.record or "").stat().st_size > 0 for s in lobby.sessions)
    with SessionStore(tmp_path / "s.sqlite", readonly=True) as store:
        rows = store.list_sessions()
        assert [r.id for r in rows] == [s.session_id for s in lobby.sessions]
        for row in rows:
            assert row.status == "completed" and row.turns == 2
            assert [t.index for t in store.turns(row.id)] == [0, 1]
    assert lobby.to_dict()["turns"] == 6


def _sessions_in(db: Path) -> int:
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            return int(
                conn.execute("SELECT count(*) FROM sessions WHERE ended_at IS NOT NULL").fetchone()[
                    0
                ]
            )
        finally:
            conn.close()
    except sqlite3.Error:
        return 0


def test_ctrl_c_during_the_lobby_loop_leaves_every_session_closed(
    tmp_path: Path, interruptible: Callable[[], None]
) -> None:
    db = tmp_path / "s.sqlite"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pepper_app.cli.main",
            "run",
            "--sessions",
            "0",
            "--turns",
            "1",
            "--policy",
            "rules",
            "--no-record",
            "--quiet",
            "--db",
            str(db),
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=interruptible,
    )
    try:
        deadline = time.monotonic() + 240
        while _sessions_in(db) < 1:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no session ended within 240 s"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "pepper-app run: interrupted" in err
    with SessionStore(db, readonly=True) as store:
        rows = store.list_sessions()
        assert len(rows) >= 1
        assert all(r.ended_at is not None and r.status != "running" for r in rows), rows
        for row in rows:
            assert [t.index for t in store.turns(row.id)] == list(range(row.turns))
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    conn.close()
    assert out.count(" completed (") >= 1
