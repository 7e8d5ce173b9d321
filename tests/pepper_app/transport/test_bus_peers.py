"""`[bus] require_peers`: a session pauses while a peer bus is away, resumes when it is back,
and ends as "bus peer lost" after `[bus] peer_wait_s`.

Real zenoh sessions on loopback: the peer is another process holding a `Bus` of
the same robot, listening on a fixed port that the session's bus connects to;
it is SIGKILLed (its OS closes the socket) or closed, and started again on the
same port. Whole simulated sessions (SimRobot, SQLite) on top.
"""

from __future__ import annotations

import io
import os
import signal
import sqlite3
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

from pepper_app.affect.base import AffectEstimator
from pepper_app.affect.config import AffectConfig
from pepper_app.affect.factory import build_estimator
from pepper_app.affect.text import TextAffectModel
from pepper_app.core.errors import ConfigError
from pepper_app.policy.config import PolicyConfig
from pepper_app.record.store import SessionStore
from pepper_app.session.app_config import AppConfig, RuntimeConfig, load_config
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
from pepper_app.session.runtime import LINK_CLOSING_S, Runtime, SessionSummary
from pepper_app.transport.bus import Bus, BusConfig
from tests.pepper_app.serve.conftest import free_port, wait_until
from trees import TREES_DIR

REPO = Path(__file__).resolve().parents[3]

PEER = """
import sys
from pepper_app.transport.bus import Bus, BusConfig
bus = Bus(BusConfig(listen=(sys.argv[1],)), sys.argv[2])
print("ready", flush=True)
sys.stdin.read()
bus.close()
print("closed", flush=True)
"""


class PeerProcess:
    """A `Bus` of robot `robot_id` in another process, listening on `endpoint`."""

    def __init__(self, endpoint: str, robot_id: str = "pepper") -> None:
        self.endpoint = endpoint
        self.robot_id = robot_id
        self.proc: subprocess.Popen[str] | None = None
        self.start()

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", PEER, self.endpoint, self.robot_id],
            cwd=REPO,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        assert line.strip() == "ready", line + self.proc.stdout.read()

    def kill9(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)

    def close(self) -> str:
        """Let the peer close its bus and exit; its last output."""
        assert self.proc is not None
        out, _ = self.proc.communicate("", timeout=30)
        return out

    def reap(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


@pytest.fixture
def peers() -> Any:
    started: list[PeerProcess] = []
    yield started
    for peer in started:
        peer.reap()


def test_peer_count_follows_a_peer_killed_closed_and_reopened_on_the_same_port(
    peers: list[PeerProcess],
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    peers.append(PeerProcess(endpoint))
    peer = peers[0]
    # Another robot's bus on the same session is not this robot's peer.
    peers.append(PeerProcess(f"tcp/127.0.0.1:{free_port()}", robot_id="other"))
    with Bus(BusConfig(connect=(endpoint, peers[1].endpoint)), "pepper") as bus:
        assert wait_until(lambda: bus.peer_count() == 1, 15.0)
        assert wait_until(lambda: len(bus.peers()) == 2, 15.0)
        assert bus.peer_count() == 1
        peer.kill9()
        assert wait_until(lambda: bus.peer_count() == 0, 5.0)
        peer.start()
        assert wait_until(lambda: bus.peer_count() == 1, 15.0)
        assert "closed" in peer.close()
        assert wait_until(lambda: bus.peer_count() == 0, 5.0)
        peer.start()
        assert wait_until(lambda: bus.peer_count() == 1, 15.0)


def _session(
    tmp_path: Path,
    estimator: AffectEstimator,
    endpoint: str,
    on_tick: Any,
    *,
    wait_s: float,
    turns: int,
    tree: str = "session",
) -> tuple[SessionSummary, str]:
    config = AppConfig(
        runtime=RuntimeConfig(turns=turns, seed=6, tree=tree),
        policy=PolicyConfig(kind="rules"),
        bus=BusConfig(connect=(endpoint,), require_peers=1, peer_wait_s=wait_s),
    )
    options = LaunchOptions(
        backend="sim", robot_overrides={"seed": 6}, record=NO_RECORD, db=tmp_path / "s.sqlite"
    )
    out = io.StringIO()

    def prepare(runtime: Runtime) -> None:
        assert runtime.bus.wait_for_peers(1, 15.0), "the peer never joined"
        runtime.on_tick(on_tick)

    summary = run_session(config, options, out=out, estimator=estimator, prepare=prepare)
    return summary, out.getvalue()


def _links(db: Path, session_id: int) -> list[tuple[float, str, dict[str, Any]]]:
    with SessionStore(db, readonly=True) as store:
        return [e for e in store.events(session_id) if e[1].startswith("bus_peer_")]


def test_a_session_pauses_while_its_peer_is_away_and_resumes_when_it_is_back(
    peers: list[PeerProcess], tmp_path: Path, text_model: TextAffectModel
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    peers.append(PeerProcess(endpoint))
    peer = peers[0]
    steps: list[str] = []
    paused_ticks: list[int] = []

    def restart_later() -> None:
        # While the session ticks on without its peer for a while.
        threading.Event().wait(1.0)
        peer.start()
        steps.append("restarted")

    def on_tick(rt: Runtime) -> None:
        if rt.perception.paused_by:
            paused_ticks.append(rt.ticks)
        if len(rt.turns) == 1 and not steps:
            steps.append("killed")
            peer.kill9()
            threading.Thread(target=restart_later, daemon=True).start()

    estimator = build_estimator(AffectConfig(), text_model=text_model)
    summary, transcript = _session(tmp_path, estimator, endpoint, on_tick, wait_s=30.0, turns=3)
    assert steps == ["killed", "restarted"]
    assert summary.status == "completed" and summary.turns == 3, transcript
    links = _links(tmp_path / "s.sqlite", summary.session_id)
    kinds = [kind for _, kind, _ in links]
    # A peer whose token has not reached the session by its first check counts as away
    # from the start and back a moment later (on a loaded machine); that pair is not
    # this test's subject, the absence after the kill is.
    if len(links) == 4:
        assert kinds[:2] == ["bus_peer_lost", "bus_peer_back"], links
        assert links[0][0] == 0.0 and links[1][2]["away_s"] < 1.0, links
        links = links[2:]
    assert [kind for _, kind, _ in links] == ["bus_peer_lost", "bus_peer_back"], links
    (t_lost, _, _), (t_back, _, back) = links
    assert 0.5 < back["away_s"] < 30.0 and back["limit_s"] == 30.0
    assert len(paused_ticks) > 1
    with SessionStore(tmp_path / "s.sqlite", readonly=True) as store:
        turns = store.turns(summary.session_id)
    # Paused: no turn began while the peer was away; the conversation went on after.
    assert not any(t_lost < t.started_at < t_back for t in turns)
    assert any(t.started_at >= t_back for t in turns)
    assert "bus peer away: pausing (waiting up to 30 s)" in transcript
    assert "bus peer back after " in transcript


def test_a_peer_that_never_returns_ends_the_session_as_bus_peer_lost(
    peers: list[PeerProcess], tmp_path: Path, text_model: TextAffectModel
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    peers.append(PeerProcess(endpoint))

    def on_tick(rt: Runtime) -> None:
        if len(rt.turns) == 1 and peers[0].proc is not None and peers[0].proc.poll() is None:
            peers[0].kill9()

    estimator = build_estimator(AffectConfig(), text_model=text_model)
    summary, transcript = _session(tmp_path, estimator, endpoint, on_tick, wait_s=1.5, turns=50)
    assert summary.status == "peer_lost" and summary.exit_code == 4, transcript
    assert summary.end_reason.startswith("bus peer lost: bus peer away 1.")
    assert 1 <= summary.turns < 50
    kinds = [kind for _, kind, _ in _links(tmp_path / "s.sqlite", summary.session_id)]
    assert kinds == ["bus_peer_lost", "bus_peer_gone"]
    assert "Goodbye!" in transcript[transcript.index("ending the session") :], transcript
    with sqlite3.connect(tmp_path / "s.sqlite") as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        (status,) = conn.execute("SELECT status FROM sessions").fetchone()
    assert status == "peer_lost"


def test_a_tree_without_the_guard_is_stopped_after_the_closing_time(
    peers: list[PeerProcess], tmp_path: Path, text_model: TextAffectModel
) -> None:
    for name in ("session.xml", "turn.xml"):
        text = (TREES_DIR / name).read_text(encoding="utf-8")
        lines = [line for line in text.splitlines() if "<LinksUp " not in line]
        (tmp_path / name).write_text("\n".join(lines), encoding="utf-8")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    peers.append(PeerProcess(endpoint))

    def on_tick(rt: Runtime) -> None:
        if len(rt.turns) == 1 and peers[0].proc is not None and peers[0].proc.poll() is None:
            peers[0].kill9()

    estimator = build_estimator(AffectConfig(), text_model=text_model)
    tree = str(tmp_path / "session.xml")
    summary, transcript = _session(
        tmp_path, estimator, endpoint, on_tick, wait_s=1.0, turns=50, tree=tree
    )
    assert summary.status == "peer_lost" and summary.exit_code == 4, transcript
    links = _links(tmp_path / "s.sqlite", summary.session_id)
    assert [kind for _, kind, _ in links] == ["bus_peer_lost", "bus_peer_gone"]
    t_gone = links[-1][0]
    # Unguarded, the conversation went on: the runtime stopped it, within a tick of the limit.
    assert LINK_CLOSING_S <= summary.duration_s - t_gone <= LINK_CLOSING_S + 0.2


@pytest.mark.parametrize(
    "table", ["require_peers = -1", "require_peers = 1.5", "peer_wait_s = nan", 'peer_wait_s = "x"']
)
def test_bad_peer_settings_are_config_errors(tmp_path: Path, table: str) -> None:
    config = tmp_path / "app.toml"
    config.write_text(f"[bus]\n{table}\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=table.split(" ")[0]):
        load_config(config)
