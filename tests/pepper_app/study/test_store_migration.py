"""The study tables arrive by migration: a version-1 database made by the code keeps its
sessions and gains the tables; a database newer than the code is refused, untouched."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from pepper_app.record import store as store_module
from pepper_app.record.store import SCHEMA_VERSION, SessionStore, StoreError, TurnRecord
from pepper_app.study.db import StudyDB

STUDY_TABLES = {"study_participants", "study_answers", "study_tokens", "study_steps"}


def _tables(path: Path) -> set[str]:
    conn = sqlite3.connect(path)
    try:
        return {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    finally:
        conn.close()


def _version(path: Path) -> int:
    conn = sqlite3.connect(path)
    try:
        return int(conn.execute("PRAGMA user_version").fetchone()[0])
    finally:
        conn.close()


def test_a_version_1_database_is_migrated_and_keeps_its_sessions(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "old.sqlite"
    monkeypatch.setattr(store_module, "SCHEMA_VERSION", 1)
    with SessionStore(path) as old:
        sid = old.start_session(
            robot_id="pepper",
            user_id="P01",
            persona=None,
            tree="session",
            condition="session",
            seed=1,
            config_json="{}",
            started_at=1.0,
        )
        old.add_turn(
            sid,
            TurnRecord(0, 1.0, 2.0, "music", "hi", None, "hello", "rules", 0.5, 0.1, 0.1),
        )
    monkeypatch.undo()
    assert _version(path) == 1 and not STUDY_TABLES & _tables(path)
    with StudyDB(path) as db:
        db.enrol("P01", "test")
        db.add_answers("P01", 1, "sam", {"sam_valence": 7, "sam_arousal": None})
        assert db.session_ids("P01") == [sid]
    assert _version(path) == SCHEMA_VERSION == 2
    assert _tables(path) >= STUDY_TABLES
    with SessionStore(path, readonly=True) as again:
        assert [t.user_text for t in again.turns(sid)] == ["hi"]


def test_a_newer_database_is_refused_untouched(tmp_path: Path) -> None:
    path = tmp_path / "new.sqlite"
    SessionStore(path).close()
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.close()
    before = path.read_bytes()
    with pytest.raises(StoreError, match="newer"):
        StudyDB(path)
    assert path.read_bytes() == before
