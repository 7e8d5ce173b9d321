"""Whole sessions on the simulator: every persona on both trees, guards, fallbacks, storage.

Real parts at every seam: SimRobot, a zenoh loopback bus, an SQLite store, a
rerun file read back with rerun.chunk, the fusion estimator.
"""

from __future__ import annotations

import io
import math
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
import rerun.chunk as rc
from py_trees.common import Status

from pepper_app.affect.base import AffectEstimator
from pepper_app.affect.config import AffectConfig
from pepper_app.affect.factory import build_estimator
from pepper_app.affect.text import TextAffectModel
from pepper_app.core.dialogue import PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.config import PolicyConfig
from pepper_app.record.store import SessionStore, StoreError, TurnRecord
from pepper_app.session.app_config import AppConfig, RuntimeConfig
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
from pepper_app.session.runtime import Runtime, SessionSummary
from sim.personas import PERSONAS


@pytest.fixture
def estimator(text_model: TextAffectModel) -> AffectEstimator:
    """A fresh fusion estimator per session, sharing the run's text model."""
    return build_estimator(AffectConfig(), text_model=text_model)


def session(
    tmp_path: Path,
    estimator: AffectEstimator,
    *,
    tree: str = "session",
    turns: int = 3,
    seed: int = 0,
    record: Path = NO_RECORD,
    policy: Policy | None = None,
    deadline_ms: float = 300.0,
    prepare: Any = None,
    runtime: dict[str, Any] | None = None,
    **sim: Any,
) -> tuple[SessionSummary, str]:
    config = AppConfig(
        runtime=RuntimeConfig(tree=tree, turns=turns, seed=seed, **(runtime or {})),
        policy=PolicyConfig(kind="rules", deadline_ms=deadline_ms),
    )
    out = io.StringIO()
    options = LaunchOptions(
        backend="sim",
        robot_overrides={"seed": seed, **sim},
        record=record,
        db=tmp_path / "sessions.sqlite",
    )
    summary = run_session(
        config, options, out=out, estimator=estimator, policy=policy, prepare=prepare
    )
    return summary, out.getvalue()


@pytest.mark.parametrize("tree", ["session", "baseline"])
@pytest.mark.parametrize("persona", sorted(PERSONAS))
def test_whole_session(tmp_path: Path, estimator: AffectEstimator, tree: str, persona: str) -> None:
    summary, transcript = session(tmp_path, estimator, tree=tree, persona=persona)
    assert summary.status == "completed", transcript
    assert summary.exit_code == 0
    assert summary.turns == 3 and summary.persona == persona and summary.condition == tree
    assert summary.mean_valence is not None and -1 <= summary.mean_valence <= 1
    assert summary.mean_reward is not None and abs(summary.mean_reward) <= math.sqrt(2)
    with SessionStore(Path(summary.db), readonly=True) as store:
        turns = store.turns(summary.session_id)
        row = store.get_session(summary.session_id)
    assert [t.index for t in turns] == [0, 1, 2]
    assert all(t.robot_text and t.topic for t in turns)
    assert sum(bool(t.user_text) for t in turns) >= 2
    assert all(t.user_affect is not None and t.reward is not None for t in turns)
    assert row.status == "completed" and row.turns == 3 and row.persona == persona
    assert row.user_id == persona and row.condition == tree
    assert "pepper: Hello! I am Pepper" in transcript
    assert transcript.rstrip().splitlines()[-1].endswith("Goodbye!")
    assert f"{persona}:" in transcript and "affect:" in transcript
    if tree == "baseline":
        assert "learn:" not in transcript
        assert {t.response_source for t in turns} == {"rules"}
    else:
        assert "learn: score" in transcript
        assert "(SAM)" in transcript


def test_same_seed_same_conversation(tmp_path: Path, text_model: TextAffectModel) -> None:
    def conversation(seed: int, sub: str) -> list[tuple[str, str, str]]:
        (tmp_path / sub).mkdir()
        summary, _ = session(
            tmp_path / sub,
            build_estimator(AffectConfig(), text_model=text_model),
            seed=seed,
            persona="empath",
        )
        with SessionStore(Path(summary.db), readonly=True) as store:
            return [(t.topic, t.user_text, t.robot_text) for t in store.turns(summary.session_id)]

    first = conversation(7, "a")
    assert conversation(7, "b") == first
    assert conversation(8, "c") != first


def test_person_leaving_mid_turn_ends_through_farewell(
    tmp_path: Path, estimator: AffectEstimator
) -> None:
    seen: dict[str, Any] = {"running_before": None, "after": None}

    def watch(runtime: Runtime) -> None:
        def on_tick(rt: Runtime) -> None:
            guard = next(n for n in rt.tree.root.iterate() if n.name.endswith("person_present"))
            turn = [n for n in rt.tree.root.iterate() if ".turn." in n.name]
            if guard.status == Status.FAILURE and seen["after"] is None:
                seen["after"] = [n.status for n in turn]
            elif guard.status == Status.SUCCESS:
                seen["running_before"] = [n.name for n in turn if n.status == Status.RUNNING]

        runtime.on_tick(on_tick)

    summary, transcript = session(
        tmp_path, estimator, turns=50, leave_after_s=30.0, persona="enthusiast", prepare=watch
    )
    assert summary.status == "person_left" and summary.exit_code == 0
    assert summary.end_reason == "person left"
    assert 0 < summary.turns < 50
    assert seen["running_before"], "a turn was running when the person left"
    assert all(s == Status.INVALID for s in seen["after"])
    assert transcript.rstrip().splitlines()[-1].endswith("Thank you for talking with me. Goodbye!")
    assert "(SAM)" not in transcript
    with SessionStore(Path(summary.db), readonly=True) as store:
        assert len(store.turns(summary.session_id)) == summary.turns
        kinds = [kind for _, kind, _ in store.events(summary.session_id)]
    assert "PersonLeft" in kinds


def test_nobody_comes(tmp_path: Path, estimator: AffectEstimator) -> None:
    summary, transcript = session(
        tmp_path, estimator, arrive_after_s=120.0, runtime={"wait_for_person_s": 5.0}
    )
    assert summary.status == "nobody_came" and summary.exit_code == 0
    assert summary.turns == 0 and summary.mean_valence is None
    assert "pepper:" not in transcript
    with SessionStore(Path(summary.db), readonly=True) as store:
        row = store.get_session(summary.session_id)
    assert row.status == "nobody_came" and row.turns == 0


def test_a_link_lost_for_the_whole_window_ends_the_session(
    tmp_path: Path, estimator: AffectEstimator
) -> None:
    summary, transcript = session(
        tmp_path, estimator, turns=50, disconnect_after_s=40.0, runtime={"reconnect_wait_s": 5.0}
    )
    assert summary.status == "robot_disconnected" and summary.exit_code == 4
    assert 0 < summary.turns < 50
    assert "Goodbye" not in transcript.splitlines()[-1]
    with SessionStore(Path(summary.db), readonly=True) as store:
        stored = store.turns(summary.session_id)
    assert [t.index for t in stored] == list(range(summary.turns))
    assert all(t.ended_at <= 40.0 for t in stored)
    assert summary.duration_s == pytest.approx(45.0, abs=0.5)


def test_a_lost_link_that_comes_back_resumes_the_session(
    tmp_path: Path, estimator: AffectEstimator
) -> None:
    """The running turn is stopped, the tree waits, and every turn of the budget is held."""
    summary, transcript = session(
        tmp_path, estimator, turns=8, disconnect_after_s=40.0, reconnect_after_s=4.0
    )
    assert summary.status == "completed" and summary.exit_code == 0, transcript
    assert summary.turns == 8
    with SessionStore(Path(summary.db), readonly=True) as store:
        stored = store.turns(summary.session_id)
        events = store.events(summary.session_id)
    assert [t.index for t in stored] == list(range(8))
    assert any(t.ended_at <= 40.0 for t in stored) and any(t.started_at >= 44.0 for t in stored)
    links = [(t, p["connected"]) for t, kind, p in events if kind == "ConnectionChanged"]
    assert [c for _, c in links] == [True, False, True]
    assert links[1][0] == pytest.approx(40.0, abs=0.1)
    assert links[2][0] == pytest.approx(44.0, abs=0.1)
    assert "robot link lost (simulated link loss): waiting up to 30 s" in transcript
    assert "robot link back: resuming" in transcript
    assert transcript.rstrip().splitlines()[-1].endswith("Goodbye!")


class SlowPolicy(Policy):
    """A real policy that thinks for `delay_s` of real time per answer."""

    name = "slow"

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self.calls = 0

    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        self.calls += 1
        time.sleep(self.delay_s)
        return PolicyResponse(text="A slow but fine answer about it.", source=self.name)


SAFE_SECONDS = ("Tell me more about it.", "What else comes to mind?", "How did that go?")


class RudeFirstPolicy(Policy):
    """Ranks a blocklisted line first and a safe one second, as a GPT policy might."""

    name = "rude-first"

    def __init__(self) -> None:
        self.calls = 0

    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        self.calls += 1
        return PolicyResponse(
            text="Shut up, idiot.",
            source=self.name,
            predicted_reward=0.5,
            alternatives=((SAFE_SECONDS[self.calls % len(SAFE_SECONDS)], 0.1),),
        )


def test_a_safe_alternative_is_no_fallback_but_the_rejection_is_stored(
    tmp_path: Path, estimator: AffectEstimator
) -> None:
    summary, _ = session(tmp_path, estimator, turns=2, policy=RudeFirstPolicy())
    assert summary.status == "completed" and summary.fallbacks == 0
    with SessionStore(Path(summary.db), readonly=True) as store:
        sources = [t.response_source for t in store.turns(summary.session_id)]
        kinds = [kind for _, kind, _ in store.events(summary.session_id)]
    assert sources == ["rude-first", "rude-first"]
    assert kinds.count("rejected") == 2 and "fallback" not in kinds


def test_deadline_falls_back_to_rules(tmp_path: Path, estimator: AffectEstimator) -> None:
    policy = SlowPolicy(delay_s=0.4)
    summary, transcript = session(tmp_path, estimator, turns=2, policy=policy, deadline_ms=20)
    assert summary.status == "completed"
    assert summary.fallbacks == 2 and policy.calls >= 1
    with SessionStore(Path(summary.db), readonly=True) as store:
        sources = [t.response_source for t in store.turns(summary.session_id)]
        kinds = [kind for _, kind, _ in store.events(summary.session_id)]
    assert all(s.startswith("fallback(") for s in sources), sources
    assert kinds.count("fallback") == 2
    assert "A slow but fine answer" not in transcript


def test_each_turn_is_committed_before_the_next_begins(
    tmp_path: Path, estimator: AffectEstimator
) -> None:
    checks: list[tuple[int, int]] = []

    def watch(runtime: Runtime) -> None:
        reader: list[SessionStore] = []

        def on_tick(rt: Runtime) -> None:
            draft = rt.conversation.draft
            if draft is not None and (not checks or checks[-1][0] != draft.index):
                if not reader:
                    reader.append(SessionStore(rt.store.path, readonly=True))
                stored = len(reader[0].turns(rt.session_id))
                checks.append((draft.index, stored))

        runtime.on_tick(on_tick)

    summary, _ = session(tmp_path, estimator, turns=4, prepare=watch)
    assert summary.turns == 4
    assert checks == [(i, i) for i in range(4)]


def test_recording_read_back(tmp_path: Path, estimator: AffectEstimator) -> None:
    path = tmp_path / "s.rrd"
    summary, _ = session(tmp_path, estimator, turns=2, record=path)
    assert summary.record == str(path)
    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for chunk in rc.RrdReader(path).store().stream().filter(is_static=False).to_chunks():
        rows[chunk.entity_path].extend(chunk.to_record_batch().to_pylist())
    texts = [r["TextLog:text"][0] for r in rows["/transcript"] if r.get("TextLog:text")]
    assert texts[0] == "pepper: Hello! I am Pepper. It is nice to meet you."
    assert any(t.startswith("enthusiast: ") for t in texts)
    assert texts[-1] == "pepper: Thank you for talking with me. Goodbye!"
    assert "/affect/fused/valence" in rows and "/reward/turn" in rows
    turn_rewards = [
        r["Scalars:scalars"][0] for r in rows["/reward/turn"] if r.get("Scalars:scalars")
    ]
    with SessionStore(Path(summary.db), readonly=True) as store:
        stored = [t.reward for t in store.turns(summary.session_id)]
    assert turn_rewards == pytest.approx(stored)
    assert "/tree" in rows and "/world/people" in rows
    changes = [r["TextLog:text"][0] for r in rows["/tree_changes"] if r.get("TextLog:text")]
    assert any("session.farewell: RUNNING -> SUCCESS" in c for c in changes)


def test_gpt_policy_session(tmp_path: Path, estimator: AffectEstimator) -> None:
    from pepper_app.policy.factory import build_policy

    config = PolicyConfig(kind="gpt", deadline_ms=5000.0, users_dir=tmp_path / "users")
    policy = build_policy(config, seed=0, user_id="anonymous")
    summary, transcript = session(tmp_path, estimator, turns=3, policy=policy, deadline_ms=5000)
    assert summary.status == "completed" and summary.turns == 3
    with SessionStore(Path(summary.db), readonly=True) as store:
        sources = {t.response_source for t in store.turns(summary.session_id)}
    assert "gpt" in sources
    assert transcript.count("learn: score") == 3


def test_only_trees_that_ask_the_configured_policy_build_it() -> None:
    from pepper_app.bt.loader import load_tree
    from pepper_app.session.assembly import uses_configured_policy

    assert uses_configured_policy(load_tree("session").root)
    assert not uses_configured_policy(load_tree("baseline").root)


def test_a_turn_the_store_refuses_is_never_printed(
    tmp_path: Path, estimator: AffectEstimator, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Notes fan out store -> rerun -> terminal; a store error stops them before printing."""
    sinks: list[str] = []

    def refuse_the_second_turn(runtime: Runtime) -> None:
        sinks.extend(type(sink).__name__ for sink in runtime._notes.sinks)
        add_turn = runtime.store.add_turn

        def add(session_id: int, turn: TurnRecord) -> None:
            if turn.index == 1:
                raise StoreError("disk full")
            add_turn(session_id, turn)

        monkeypatch.setattr(runtime.store, "add_turn", add)

    out = io.StringIO()
    config = AppConfig(
        runtime=RuntimeConfig(tree="session", turns=3, seed=0),
        policy=PolicyConfig(kind="rules", deadline_ms=300.0),
    )
    options = LaunchOptions(
        backend="sim", robot_overrides={"seed": 0}, record=NO_RECORD, db=tmp_path / "s.sqlite"
    )
    with pytest.raises(StoreError, match="disk full"):
        run_session(config, options, out=out, estimator=estimator, prepare=refuse_the_second_turn)
    assert sinks == ["_Counts", "StoreSink", "RerunSink", "TranscriptPrinter"]
    printed = [line for line in out.getvalue().splitlines() if "stored, reward" in line]
    assert len(printed) == 1 and "-- turn 1 (" in printed[0], out.getvalue()
    with SessionStore(tmp_path / "s.sqlite", readonly=True) as store:
        (row,) = store.list_sessions()
        assert [t.index for t in store.turns(row.id)] == [0]
