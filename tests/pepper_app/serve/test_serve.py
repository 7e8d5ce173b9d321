"""Served policy and affect models: real zenoh sessions on loopback, servers in subprocesses."""

from __future__ import annotations

import io
import logging
import threading
import time
from pathlib import Path
from typing import Any, ClassVar

import pytest
import zenoh

from pepper_app.affect.config import AffectConfig
from pepper_app.core.dialogue import LearnStats, PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.config import PolicyConfig
from pepper_app.record.store import SessionStore
from pepper_app.remote import wire
from pepper_app.remote.client import RemoteLink, RemotePolicy, ServerAway
from pepper_app.remote.config import RemoteConfig
from pepper_app.remote.link import session_config
from pepper_app.serve import start_policy_server
from pepper_app.serve.config import ServeConfig, ServeSettings
from pepper_app.serve.policy import PolicyService, UserTable
from pepper_app.serve.server import ModelServer
from pepper_app.session.app_config import AppConfig, RuntimeConfig
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
from pepper_app.session.runtime import Runtime
from tests.pepper_app.serve.conftest import ServerProcess, free_port, wait_until


def policy_server(port: int, *extra: str) -> ServerProcess:
    return ServerProcess(
        ["serve", "policy", "--policy", "rules", "--listen", f"tcp/127.0.0.1:{port}", *extra]
    )


def ctx(user: str, turn: int = 0, text: str = "I went to Lisbon last week") -> PolicyContext:
    return PolicyContext(user_id=user, topic="travel", user_text=text, turn_index=turn)


def _raw_get(endpoint: str, key: str, payload: bytes) -> tuple[str, dict[str, Any]]:
    config = session_config(mode="client", connect=(endpoint,))
    with zenoh.open(config) as session:
        for reply in session.get(key, payload=payload, timeout=5.0):
            if reply.ok is not None:
                return "ok", wire.decode(reply.ok.payload.to_bytes())
            assert reply.err is not None
            return "err", wire.decode(reply.err.payload.to_bytes())
    raise AssertionError("no reply")


def test_malformed_and_oversized_requests_get_error_replies_and_are_counted(
    servers: list[ServerProcess], tmp_path: Path
) -> None:
    port = free_port()
    serve_toml = tmp_path / "serve.toml"
    serve_toml.write_text("[serve]\nmax_request_bytes = 2000\n", encoding="utf-8")
    servers.append(policy_server(port, "--config", str(serve_toml)))
    endpoint = f"tcp/127.0.0.1:{port}"
    kind, body = _raw_get(endpoint, "pepper/policy/respond", b"garbage")
    assert kind == "err" and "expected b'PQ'" in body["error"]
    kind, body = _raw_get(endpoint, "pepper/policy/respond", wire.encode({"context": {}}))
    assert kind == "err" and "missing field 'history'" in body["error"]
    big = wire.encode({"context": wire.context_to_wire(ctx("u1", text="x" * 5000))})
    kind, body = _raw_get(endpoint, "pepper/policy/respond", big)
    assert kind == "err" and "over the bound of 2000" in body["error"]
    good = wire.encode({"context": wire.context_to_wire(ctx("u1"))})
    kind, body = _raw_get(endpoint, "pepper/policy/respond", good)
    assert kind == "ok" and body["response"]["source"] == "rules"
    kind, status = _raw_get(endpoint, "pepper/policy/status", b"")
    assert kind == "ok"
    assert status["too_large"] == 1 and status["malformed"] == 2 and status["errors"] == 0
    assert status["users"] == {"u1": 1}
    assert servers[0].proc is not None and servers[0].proc.poll() is None


def test_exposed_plain_endpoint_is_refused_unless_insecure(tmp_path: Path) -> None:
    from pepper_app.cli.main import main

    code = main(["serve", "policy", "--policy", "rules", "--listen", "tcp/0.0.0.0:7447"])
    assert code == 2
    with pytest.raises(Exception, match="leaves the machine unencrypted"):
        RemoteLink("policy", "tcp/10.1.2.3:7447", RemoteConfig())
    with pytest.raises(Exception, match="a \\[tls\\] ca"):
        RemoteLink("policy", "tls/10.1.2.3:7447", RemoteConfig())
    link = RemoteLink("policy", "tcp/10.1.2.3:7447", RemoteConfig(insecure=True))
    link.close()
    code = main(
        [
            "serve",
            "policy",
            "--policy",
            "rules",
            "--listen",
            "tcp/0.0.0.0:0",
            "--insecure",
            "--duration",
            "0.2",
        ]
    )
    assert code == 0


def _session_config(tmp_path: Path, port: int, turns: int, affect_port: int | None) -> AppConfig:
    return AppConfig(
        runtime=RuntimeConfig(tree="session", turns=turns, seed=2),
        policy=PolicyConfig(kind="remote", remote=f"tcp/127.0.0.1:{port}", deadline_ms=2000),
        affect=AffectConfig(remote=None if affect_port is None else f"tcp/127.0.0.1:{affect_port}"),
    )


def _options(tmp_path: Path) -> LaunchOptions:
    return LaunchOptions(
        backend="sim", robot_overrides={"seed": 2}, record=NO_RECORD, db=tmp_path / "s.sqlite"
    )


def test_a_simulated_session_against_served_policy_and_affect(
    servers: list[ServerProcess], tmp_path: Path
) -> None:
    port, affect_port = free_port(), free_port()
    servers.append(policy_server(port))
    servers.append(ServerProcess(["serve", "affect", "--listen", f"tcp/127.0.0.1:{affect_port}"]))
    config = _session_config(tmp_path, port, 3, affect_port)
    summary = run_session(config, _options(tmp_path), out=io.StringIO())
    assert summary.status == "completed" and summary.turns == 3
    assert summary.fallbacks == 0
    assert summary.remote is not None and summary.remote["failures"] == 0
    with SessionStore(tmp_path / "s.sqlite") as store:
        turns = store.turns(summary.session_id)
    assert {t.response_source for t in turns} == {"rules"}
    texts = [t for t in turns if t.user_text]
    per_turn = [dict((t.user_affect or {}).get("per_modality") or {}) for t in texts]  # type: ignore[call-overload]
    assert texts and all("text" in modalities for modalities in per_turn)
    kind, status = _raw_get(f"tcp/127.0.0.1:{affect_port}", "pepper/affect/status", b"")
    assert kind == "ok" and status["predictions"] >= len(texts)
    assert status["fusions"] >= len(texts)  # the fusion was served too
    assert status["malformed"] == 0 and status["errors"] == 0
    out = servers[1].stop()
    assert "affect server stopped" in out


def test_kill_9_mid_session_falls_back_and_resumes_without_restart(
    servers: list[ServerProcess], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    port = free_port()
    servers.append(policy_server(port))
    server = servers[0]
    config = _session_config(tmp_path, port, 6, None)
    events: list[str] = []

    def prepare(runtime: Runtime) -> None:
        policy = runtime.services.policy
        assert isinstance(policy, RemotePolicy)

        def on_tick(rt: Runtime) -> None:
            done = len(rt.turns)
            if done == 2 and "killed" not in events:
                server.kill9()
                assert wait_until(lambda: not policy.link.available, 5.0)
                events.append("killed")
            if done == 4 and "restarted" not in events:
                server.start()
                assert wait_until(lambda: policy.link.available, 15.0)
                events.append("restarted")

        runtime.on_tick(on_tick)

    with caplog.at_level(logging.WARNING, logger="pepper_app.remote.client"):
        summary = run_session(config, _options(tmp_path), out=io.StringIO(), prepare=prepare)
    assert events == ["killed", "restarted"]
    assert summary.status == "completed" and summary.turns == 6
    with SessionStore(tmp_path / "s.sqlite") as store:
        sources = [t.response_source for t in store.turns(summary.session_id)]
    assert sources[:2] == ["rules", "rules"]
    assert all(s.startswith("fallback(") for s in sources[2:4]), sources
    assert sources[4:] == ["rules", "rules"], sources
    assert summary.fallbacks == 2
    assert summary.remote is not None and summary.remote["server_losses"] == 1
    assert summary.remote["learn_dropped"] == 0 and summary.remote["learn_pending"] == 0
    assert summary.remote["learn_replayed"] == summary.remote["learn_queued"]
    assert any("gone" in r.getMessage() for r in caplog.records)
    assert any("alive" in r.getMessage() for r in caplog.records)


class _Recording(Policy):
    """A policy that sleeps in learn and records whether two learns overlapped."""

    name = "recording"
    active: ClassVar[dict[str, int]] = {}
    overlaps: ClassVar[list[str]] = []
    lock = threading.Lock()

    def __init__(self, user_id: str) -> None:
        self.user_id = user_id

    def respond(self, c: PolicyContext) -> PolicyResponse:
        return PolicyResponse(text=f"for {c.user_id}", source="recording")

    def learn(self, c: PolicyContext, response: PolicyResponse, score: float) -> LearnStats:
        with self.lock:
            self.active[c.user_id] = self.active.get(c.user_id, 0) + 1
            if self.active[c.user_id] > 1:
                self.overlaps.append(c.user_id)
            concurrent_users = sum(1 for n in self.active.values() if n > 0)
        time.sleep(0.05)
        with self.lock:
            self.active[c.user_id] -= 1
        return LearnStats(updated=True, score=score, buffer_size=concurrent_users)


def test_two_robots_same_user_serialised_different_users_parallel() -> None:
    port = free_port()
    users = UserTable(_Recording, max_users=8)
    service = PolicyService(users, seed=0)
    config = ServeConfig(serve=ServeSettings(listen=(f"tcp/127.0.0.1:{port}",), workers=8))
    server = ModelServer("policy", config, service.handlers(), status_extra=service.status)
    links = [RemoteLink("policy", f"tcp/127.0.0.1:{port}", RemoteConfig()) for _ in range(4)]
    try:
        assert all(link.wait_available(10.0) for link in links)
        robots = [RemotePolicy(link, deadline_s=2.0) for link in links]
        plan = [
            ("alice", robots[0]),
            ("alice", robots[1]),
            ("bob", robots[2]),
            ("carol", robots[3]),
        ]
        seen: list[int] = []

        def robot(user: str, policy: RemotePolicy) -> None:
            for turn in range(4):
                c = ctx(user, turn)
                response = policy.respond(c)
                assert response.text == f"for {user}"
                seen.append(policy.learn(c, response, 0.5).buffer_size)

        threads = [threading.Thread(target=robot, args=p) for p in plan]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=30)
        assert _Recording.overlaps == []
        assert max(seen) >= 2, "different users' learns never ran in parallel"
        assert sorted(users.users()) == ["alice", "bob", "carol"]
    finally:
        for link in links:
            link.close()
        server.close()


def test_learn_calls_while_away_are_queued_bounded_and_replayed() -> None:
    port = free_port()
    config = ServeConfig(
        serve=ServeSettings(listen=(f"tcp/127.0.0.1:{port}",)), policy=PolicyConfig(kind="rules")
    )
    link = RemoteLink("policy", f"tcp/127.0.0.1:{port}", RemoteConfig(learn_queue=3))
    policy = RemotePolicy(link, deadline_s=1.0)
    try:
        with pytest.raises(ServerAway):
            policy.respond(ctx("u"))
        response = PolicyResponse("hi", "rules")
        for turn in range(5):
            assert policy.learn(ctx("u", turn), response, 0.1).updated is False
        stats = policy.remote_stats()
        assert stats["learn_queued"] == 5 and stats["learn_dropped"] == 2
        assert stats["learn_pending"] == 3
        server, _ = start_policy_server(config)
        try:
            assert link.wait_available(10.0)
            assert wait_until(lambda: policy.remote_stats()["learn_pending"] == 0, 10.0)
            assert policy.remote_stats()["learn_replayed"] == 3
            assert server.status()["requests"] >= 3
        finally:
            server.close()
    finally:
        link.close()


def test_serve_status_lists_servers_robots_users_and_rates(
    servers: list[ServerProcess], capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from pepper_app.cli.main import main

    port = free_port()
    servers.append(policy_server(port))
    endpoint = f"tcp/127.0.0.1:{port}"
    link = RemoteLink("policy", endpoint, RemoteConfig(), robot_id="pepper7")
    try:
        assert link.wait_available(10.0)
        policy = RemotePolicy(link, deadline_s=2.0)
        for turn in range(3):
            policy.respond(ctx("dana", turn))
        assert main(["serve", "status", "--connect", endpoint, "--json"]) == 0
    finally:
        link.close()
    out = capsys.readouterr().out.strip().splitlines()
    report = json.loads(out[-1])
    (server,) = report["servers"]
    assert server["service"] == "policy" and server["users"] == {"dana": 3}
    assert server["requests"] >= 3 and server["requests_per_s"] > 0
    assert report["robots"] == ["pepper7"]
    assert any("1 users (dana)" in line for line in out)


def test_run_policy_remote_on_the_command_line(
    servers: list[ServerProcess], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from pepper_app.cli.main import main

    port = free_port()
    servers.append(policy_server(port))
    endpoint = f"tcp/127.0.0.1:{port}"
    assert main(["run", "--remote", endpoint, "--policy", "rules"]) == 2
    assert main(["run", "--remote", "tcp/192.0.2.1:7447", "--turns", "1"]) == 2
    argv = ["run", "--policy", "remote", "--remote", endpoint, "--turns", "2", "--no-record"]
    code = main([*argv, "--quiet", "--db", str(tmp_path / "s.sqlite"), "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0
    summary = json.loads(out[-1])
    assert summary["turns"] == 2 and summary["remote"]["failures"] == 0
    assert any(line.startswith("  served policy: ") for line in out)


def test_a_frozen_server_is_seen_gone_within_the_lease_and_back_after(
    servers: list[ServerProcess],
) -> None:
    """SIGSTOP keeps the socket open, as a pulled cable does: only the lease can tell."""
    import signal

    from pepper_app.remote.link import LEASE_MS

    port = free_port()
    servers.append(policy_server(port))
    proc = servers[0].proc
    assert proc is not None
    link = RemoteLink("policy", f"tcp/127.0.0.1:{port}", RemoteConfig())
    try:
        assert link.wait_available(10.0)
        start = time.monotonic()
        proc.send_signal(signal.SIGSTOP)
        assert wait_until(lambda: not link.available, LEASE_MS / 1000 + 3.0)
        assert time.monotonic() - start >= LEASE_MS / 1000 * 0.5  # the lease, not a crash
        with pytest.raises(ServerAway):
            RemotePolicy(link, deadline_s=1.0).respond(ctx("u"))
        proc.send_signal(signal.SIGCONT)
        assert link.wait_available(15.0)
        assert RemotePolicy(link, deadline_s=2.0).respond(ctx("u")).source == "rules"
    finally:
        proc.send_signal(signal.SIGCONT)
        link.close()


def test_policy_remote_in_a_config_file_names_the_served_policy(tmp_path: Path) -> None:
    from pepper_app.core.errors import ConfigError
    from pepper_app.session.app_config import load_config

    path = tmp_path / "robot.toml"
    path.write_text('[policy]\nremote = "tcp/127.0.0.1:7447"\n[remote]\nlearn_queue = 8\n')
    config = load_config(path)
    assert config.policy.kind == "remote" and config.remote.learn_queue == 8
    path.write_text('[remote]\nca = "/nonexistent/ca.pem"\n')
    with pytest.raises(ConfigError, match="an existing PEM file"):
        load_config(path)
