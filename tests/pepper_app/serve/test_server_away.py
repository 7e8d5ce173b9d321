"""`[remote] away_limit_s`: a served policy that returns within the bound is resumed; one
that does not ends the session cleanly as "model server lost".

Real `pepper-app serve policy` subprocesses on free loopback ports, SIGKILLed
mid-session; whole simulated sessions (SimRobot, a zenoh loopback bus, SQLite,
a rerun file read back); the second case as `pepper-app run` in a subprocess.
"""

from __future__ import annotations

import io
import json
import os
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import rerun.chunk as rc

from pepper_app.affect.config import AffectConfig
from pepper_app.affect.factory import build_estimator
from pepper_app.affect.text import TextAffectModel
from pepper_app.policy.config import PolicyConfig
from pepper_app.record.store import SessionStore
from pepper_app.remote.client import RemotePolicy
from pepper_app.remote.config import RemoteConfig
from pepper_app.session.app_config import AppConfig, RuntimeConfig
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
from pepper_app.session.runtime import Runtime
from tests.pepper_app.serve.conftest import REPO, ServerProcess, free_port, wait_until


def policy_server(port: int) -> ServerProcess:
    return ServerProcess(
        ["serve", "policy", "--policy", "rules", "--listen", f"tcp/127.0.0.1:{port}"]
    )


def _events(db: Path, session_id: int) -> list[tuple[float, str, dict[str, Any]]]:
    with SessionStore(db, readonly=True) as store:
        return list(store.events(session_id))


def test_a_policy_server_back_within_the_bound_is_resumed(
    servers: list[ServerProcess], tmp_path: Path, text_model: TextAffectModel
) -> None:
    port = free_port()
    servers.append(policy_server(port))
    server = servers[0]
    config = AppConfig(
        runtime=RuntimeConfig(turns=5, seed=3),
        policy=PolicyConfig(kind="remote", remote=f"tcp/127.0.0.1:{port}", deadline_ms=2000),
        remote=RemoteConfig(away_limit_s=60.0),
    )
    record = tmp_path / "s.rrd"
    options = LaunchOptions(
        backend="sim", robot_overrides={"seed": 3}, record=record, db=tmp_path / "s.sqlite"
    )
    steps: list[str] = []

    def prepare(runtime: Runtime) -> None:
        policy = runtime.services.policy
        assert isinstance(policy, RemotePolicy)

        def on_tick(rt: Runtime) -> None:
            if len(rt.turns) == 1 and not steps:
                server.kill9()
                assert wait_until(lambda: not policy.link.available, 5.0)
                steps.append("killed")
            elif len(rt.turns) == 3 and steps == ["killed"]:
                server.start()
                assert wait_until(lambda: policy.link.available, 15.0)
                steps.append("restarted")

        runtime.on_tick(on_tick)

    out = io.StringIO()
    summary = run_session(
        config,
        options,
        out=out,
        estimator=build_estimator(AffectConfig(), text_model=text_model),
        prepare=prepare,
    )
    transcript = out.getvalue()
    assert steps == ["killed", "restarted"]
    assert summary.status == "completed" and summary.turns == 5, transcript
    assert summary.exit_code == 0
    events = _events(tmp_path / "s.sqlite", summary.session_id)
    links = [(t, kind, p) for t, kind, p in events if kind.startswith("policy_server_")]
    assert [kind for _, kind, _ in links] == ["policy_server_lost", "policy_server_back"], links
    (t_lost, _, lost), (t_back, _, back) = links
    assert lost["limit_s"] == 60.0 and 0.0 < back["away_s"] < 60.0 and t_back >= t_lost
    with SessionStore(tmp_path / "s.sqlite", readonly=True) as store:
        sources = [t.response_source for t in store.turns(summary.session_id)]
    # Before the kill and after the restart the served policy answers; between, the fallback.
    assert sources[0] == "rules" and sources[-1] == "rules", sources
    assert any(s.startswith("fallback(") for s in sources[1:3]), sources
    assert "policy server away: speaking rule fallbacks (waiting up to 60 s)" in transcript
    assert "policy server back after " in transcript and ": resuming" in transcript
    # What was learnt while the server was away was replayed when it came back.
    assert summary.remote is not None
    assert summary.remote["learn_queued"] >= 1
    assert summary.remote["learn_replayed"] == summary.remote["learn_queued"]
    assert summary.remote["learn_pending"] == 0 and summary.remote["server_losses"] == 1
    texts = [
        row["TextLog:text"][0]
        for chunk in rc.RrdReader(record).store().stream().filter(is_static=False).to_chunks()
        if chunk.entity_path == "/events"
        for row in chunk.to_record_batch().to_pylist()
        if row.get("TextLog:text")
    ]
    assert [t.split(":")[0] for t in texts] == ["policy server lost", "policy server back"]


def test_a_policy_server_that_never_returns_ends_the_session_within_the_bound(
    servers: list[ServerProcess], tmp_path: Path
) -> None:
    port = free_port()
    servers.append(policy_server(port))
    limit_s = 2.0
    db = tmp_path / "s.sqlite"
    config = tmp_path / "app.toml"
    config.write_text(
        f'[policy]\nkind = "remote"\nremote = "tcp/127.0.0.1:{port}"\n'
        f"[remote]\naway_limit_s = {limit_s}\n",
        encoding="utf-8",
    )
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    args = ["run", "--config", str(config), "--turns", "200", "--seed", "5"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "pepper_app.cli.main", *args, "--db", str(db), "--no-record"],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    try:
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if "stored" in line:
                break
        assert any("stored" in line for line in lines), "".join(lines)
        servers[0].kill9()
        killed = time.monotonic()
        rest, err = proc.communicate(timeout=120)
        ended_s = time.monotonic() - killed
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    out = "".join(lines) + rest
    assert proc.returncode == 4, out + err
    assert "Traceback" not in err and "Traceback" not in out, err
    assert "policy server away: speaking rule fallbacks (waiting up to 2 s)" in out
    assert "policy server away for " in out and "ending the session" in out
    # The robot is still there: it says goodbye (the closing's guards fail, the farewell runs).
    assert "Goodbye!" in out[out.index("ending the session") :], out
    # Within the bound (plus the time to see the loss and to close the session).
    assert limit_s <= ended_s < limit_s + 15.0, ended_s
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        row = conn.execute("SELECT status, summary_json FROM sessions").fetchone()
        kinds = [k for (k,) in conn.execute("SELECT kind FROM events ORDER BY id")]
    status, summary = row[0], json.loads(row[1])
    assert status == "server_lost" and summary["status"] == "server_lost"
    assert summary["end_reason"].startswith("model server lost: policy server away ")
    assert 1 <= summary["turns"] < 200
    assert [k for k in kinds if k.startswith("policy_server_")] == [
        "policy_server_lost",
        "policy_server_gone",
    ]


@pytest.mark.parametrize("limit", ["-1", "nan", '"soon"', "true"])
def test_a_bad_away_limit_is_a_one_line_config_error(tmp_path: Path, limit: str) -> None:
    from pepper_app.core.errors import ConfigError
    from pepper_app.session.app_config import load_config

    config = tmp_path / "app.toml"
    config.write_text(f"[remote]\naway_limit_s = {limit}\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="away_limit_s"):
        load_config(config)


def test_an_affect_server_away_from_the_start_is_watched_until_it_comes(
    servers: list[ServerProcess],
) -> None:
    from pepper_app.remote.factory import remote_estimator
    from pepper_app.session.linkwatch import server_watches

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    estimator = remote_estimator(AffectConfig(remote=endpoint), RemoteConfig(), "pepper")
    text_model: Any = getattr(estimator, "text_model", None)
    try:
        (strict,) = server_watches(None, estimator, RemoteConfig(away_limit_s=0.0))
        (patient,) = server_watches(None, estimator, RemoteConfig(away_limit_s=30.0))
        assert strict.name == "affect server" and strict.meanwhile.endswith("without the text")
        # Away from the first look: lost at once; a limit of 0 ends the session at once too.
        assert [n.phase for n in strict.check(time.monotonic(), 0.0)] == ["lost", "gone"]
        assert [n.phase for n in patient.check(time.monotonic(), 0.0)] == ["lost"]
        assert patient.check(time.monotonic(), 0.1) == []
        servers.append(ServerProcess(["serve", "affect", "--listen", endpoint]))
        assert wait_until(lambda: text_model.link.available, 15.0)
        (back,) = patient.check(time.monotonic(), 0.2)
        assert back.phase == "back" and back.away_s > 0 and patient.losses == 1
        assert patient.check(time.monotonic(), 0.3) == []
    finally:
        text_model.close()


def test_a_server_away_before_anyone_arrives_is_stored_under_the_person(
    tmp_path: Path, text_model: TextAffectModel
) -> None:
    config = AppConfig(
        runtime=RuntimeConfig(turns=2, seed=3),
        policy=PolicyConfig(kind="remote", remote=f"tcp/127.0.0.1:{free_port()}"),
        remote=RemoteConfig(away_limit_s=3600.0),
    )
    options = LaunchOptions(
        backend="sim",
        robot_overrides={"seed": 3, "persona": "introvert"},
        record=NO_RECORD,
        db=tmp_path / "s.sqlite",
    )
    out = io.StringIO()
    estimator = build_estimator(AffectConfig(), text_model=text_model)
    summary = run_session(config, options, out=out, estimator=estimator)
    # No server ever: the whole session on rule fallbacks, within the (long) bound.
    assert summary.status == "completed" and summary.turns == 2, out.getvalue()
    assert summary.fallbacks == 2 and summary.user_id == "introvert"
    with SessionStore(tmp_path / "s.sqlite", readonly=True) as store:
        session = store.get_session(summary.session_id)
        events = list(store.events(summary.session_id))
    assert session.user_id == "introvert"
    (first, *_) = [(t, kind) for t, kind, _ in events if kind.startswith("policy_server_")]
    assert first == (0.0, "policy_server_lost")
    assert out.getvalue().index("policy server away") < out.getvalue().index("pepper: Hello")
