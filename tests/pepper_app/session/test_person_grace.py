"""`[runtime] person_lost_grace_s`: a person briefly unseen is still there; past the grace, gone.

Whole sessions on the simulator (SimRobot, a zenoh loopback bus, SQLite, a
rerun file read back): the simulated person is hidden from the robot's
perception mid-conversation (`World.hide`, as when they look away or someone
walks between them) for less, then more, than the grace.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import pytest
import rerun.chunk as rc

from pepper_app.affect.base import AffectEstimator
from pepper_app.affect.config import AffectConfig
from pepper_app.affect.factory import build_estimator
from pepper_app.affect.text import TextAffectModel
from pepper_app.policy.config import PolicyConfig
from pepper_app.record.store import SessionStore
from pepper_app.session.app_config import AppConfig, RuntimeConfig
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
from pepper_app.session.runtime import Runtime, SessionSummary


@pytest.fixture
def estimator(text_model: TextAffectModel) -> AffectEstimator:
    """A fresh fusion estimator per session, sharing the run's text model."""
    return build_estimator(AffectConfig(), text_model=text_model)


def _session(
    tmp_path: Path,
    estimator: AffectEstimator,
    *,
    hide_s: float,
    grace_s: float = 5.0,
    turns: int = 4,
    record: Path = NO_RECORD,
) -> tuple[SessionSummary, str, list[float]]:
    """A session whose person is hidden for `hide_s` once the first turn is stored."""
    hidden_at: list[float] = []

    def hide_after_first_turn(runtime: Runtime) -> None:
        if not hidden_at and runtime.turns:
            robot: Any = runtime.robot
            robot.world.hide(runtime.perception.engaged, hide_s)
            hidden_at.append(runtime.clock.now())

    config = AppConfig(
        runtime=RuntimeConfig(turns=turns, seed=4, person_lost_grace_s=grace_s),
        policy=PolicyConfig(kind="rules"),
    )
    out = io.StringIO()
    options = LaunchOptions(
        backend="sim",
        robot_overrides={"seed": 4, "persona": "enthusiast"},
        record=record,
        db=tmp_path / "s.sqlite",
    )
    summary = run_session(
        config,
        options,
        out=out,
        estimator=estimator,
        prepare=lambda rt: rt.on_tick(hide_after_first_turn),
    )
    return summary, out.getvalue(), hidden_at


def _events(db: str, session_id: int) -> list[tuple[float, str, dict[str, Any]]]:
    with SessionStore(Path(db), readonly=True) as store:
        return list(store.events(session_id))


def test_a_person_unseen_within_the_grace_is_still_there(
    tmp_path: Path, estimator: AffectEstimator
) -> None:
    record = tmp_path / "s.rrd"
    summary, transcript, hidden_at = _session(tmp_path, estimator, hide_s=3.0, record=record)
    assert hidden_at, "the person was never hidden"
    assert summary.status == "completed", transcript
    assert summary.turns == 4 and summary.user_id == "enthusiast"
    events = _events(summary.db, summary.session_id)
    absences = [(t, kind, p) for t, kind, p in events if kind.startswith("person_")]
    assert [kind for _, kind, _ in absences] == ["person_lost", "person_back"], absences
    (t_lost, _, lost), (t_back, _, back) = absences
    assert lost["person"] == back["person"] == "enthusiast"
    assert 2.0 <= back["unseen_s"] < 5.0 and t_back - t_lost == pytest.approx(back["unseen_s"])
    with SessionStore(Path(summary.db), readonly=True) as store:
        turns = store.turns(summary.session_id)
    # Nothing was prompted into the empty room: no turn started while the person was unseen.
    assert not any(t_lost < t.started_at < t_back for t in turns)
    assert any(t.started_at >= t_back for t in turns)
    assert "unseen: pausing" in transcript and "resuming" in transcript
    # The recording shows the absence on its event log.
    texts = [
        row["TextLog:text"][0]
        for chunk in rc.RrdReader(record).store().stream().filter(is_static=False).to_chunks()
        if chunk.entity_path == "/events"
        for row in chunk.to_record_batch().to_pylist()
        if row.get("TextLog:text")
    ]
    assert [t.split(":")[0] for t in texts] == ["person lost", "person back"], texts


def test_a_person_unseen_past_the_grace_has_left(
    tmp_path: Path, estimator: AffectEstimator
) -> None:
    summary, transcript, hidden_at = _session(tmp_path, estimator, hide_s=30.0, grace_s=2.0)
    assert hidden_at
    assert summary.status == "person_left" and summary.end_reason == "person left", transcript
    assert 1 <= summary.turns < 4
    kinds = [kind for _, kind, _ in _events(summary.db, summary.session_id)]
    assert kinds.count("person_lost") == 1 and kinds.count("person_gone") == 1
    assert "person_back" not in kinds
    assert summary.duration_s >= hidden_at[0] + 2.0 - 0.5


def test_no_grace_ends_the_first_tick_nobody_is_seen(
    tmp_path: Path, estimator: AffectEstimator
) -> None:
    summary, transcript, hidden_at = _session(tmp_path, estimator, hide_s=1.0, grace_s=0.0)
    assert hidden_at and summary.status == "person_left", transcript
    assert summary.turns == 1  # hidden once the first turn was stored: no second one began
    kinds = [kind for _, kind, _ in _events(summary.db, summary.session_id)]
    assert not [k for k in kinds if k.startswith("person_")]
