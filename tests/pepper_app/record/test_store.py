"""The session store on real SQLite files: round trips, durability, foreign files."""

from __future__ import annotations

import csv
import hashlib
import math
import os
import signal
import sqlite3
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from pepper_app.core.affect_types import Affect
from pepper_app.record.store import (
    APPLICATION_ID,
    EVENT_BATCH,
    SCHEMA_VERSION,
    SessionStore,
    StoreError,
    TurnRecord,
)


def _turn(i: int, **changes: object) -> TurnRecord:
    values: dict[str, object] = {
        "index": i,
        "started_at": 10.0 * i,
        "ended_at": 10.0 * i + 7.5,
        "topic": "music",
        "user_text": f"I like song {i}",
        "user_affect": Affect((0.1, 0.6, 0.1, 0.05, 0.05, 0.05, 0.05), 0.5, 0.4, 0.8).to_dict(),
        "robot_text": f"Tell me more about song {i}?",
        "response_source": "rules",
        "reward": 0.25 * i,
        "listen_latency_s": 1.5,
        "respond_latency_s": 0.02,
        "extras": {"sam_valence": 7.0, "kl": 0.01 * i},
    }
    values.update(changes)
    return TurnRecord(**values)  # type: ignore[arg-type]


def _start(store: SessionStore, **changes: object) -> int:
    values: dict[str, object] = {
        "robot_id": "pepper1",
        "user_id": "p1",
        "persona": "enthusiast",
        "tree": "session",
        "condition": "affect",
        "seed": 3,
        "config_json": '{"turns": 3}',
        "started_at": 0.0,
    }
    values.update(changes)
    return store.start_session(**values)  # type: ignore[arg-type]


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_sessions_turns_events_round_trip(tmp_path: Path) -> None:
    db = tmp_path / "nested" / "dir" / "s.sqlite"
    with SessionStore(db) as store:
        sid = _start(store)
        other = _start(store, user_id="p2", persona=None, seed=None)
        turns = [_turn(0), _turn(1, user_affect=None, reward=None, extras={}), _turn(2)]
        for turn in turns:
            store.add_turn(sid, turn)
        store.add_event(sid, 1.0, "person_arrived", {"person_id": "p1"})
        store.add_event(sid, 0.5, "connected", {"ok": True})
        store.end_session(sid, ended_at=30.0, status="completed", summary={"mean_reward": 0.5})
    with SessionStore(db, readonly=True) as store:
        assert store.turns(sid) == turns
        assert store.turns(other) == []
        assert store.events(sid) == [
            (0.5, "connected", {"ok": True}),
            (1.0, "person_arrived", {"person_id": "p1"}),
        ]
        row = store.get_session(sid)
        assert (row.user_id, row.persona, row.tree, row.condition, row.seed) == (
            "p1",
            "enthusiast",
            "session",
            "affect",
            3,
        )
        assert (row.ended_at, row.status, row.summary, row.turns) == (
            30.0,
            "completed",
            {"mean_reward": 0.5},
            3,
        )
        rows = store.list_sessions()
        assert [r.id for r in rows] == [sid, other]
        assert rows[1].status == "running"
        assert rows[1].persona is None and rows[1].seed is None and rows[1].turns == 0


def test_wal_mode_schema_version_and_application_id(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    with SessionStore(db) as store:
        assert store.journal_mode == "wal"
    conn = sqlite3.connect(db)
    try:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert conn.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    finally:
        conn.close()
    assert {"sessions", "turns", "events"} <= tables


def test_empty_file_is_initialised(tmp_path: Path) -> None:
    db = tmp_path / "empty.sqlite"
    db.touch()
    with SessionStore(db) as store:
        assert store.list_sessions() == []


def test_turn_is_visible_to_another_reader_as_soon_as_add_turn_returns(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    with SessionStore(db) as store:
        sid = _start(store)
        store.add_event(sid, 0.1, "pending", {})
        store.add_turn(sid, _turn(0))
        with SessionStore(db, readonly=True) as reader:
            assert [t.index for t in reader.turns(sid)] == [0]
            assert [e[1] for e in reader.events(sid)] == ["pending"]


def test_events_commit_in_batches(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    with SessionStore(db) as store:
        sid = _start(store)
        for i in range(EVENT_BATCH + 1):
            store.add_event(sid, float(i), "tick", {"i": i})
        with SessionStore(db, readonly=True) as reader:
            assert len(reader.events(sid)) == EVENT_BATCH
        store.flush()
        with SessionStore(db, readonly=True) as reader:
            assert len(reader.events(sid)) == EVENT_BATCH + 1


_WRITER = """
import sys
from pathlib import Path
from pepper_app.record.store import SessionStore, TurnRecord
store = SessionStore(Path(sys.argv[1]))
sid = store.start_session(robot_id="r", user_id="u", persona=None, tree="session",
                          condition="affect", seed=0, config_json="{}", started_at=0.0)
i = 0
while True:
    store.add_event(sid, float(i), "tick", {"i": i})
    store.add_turn(sid, TurnRecord(i, float(i), float(i) + 0.5, "music", "x" * 500, None,
                                   "y" * 500, "rules", 0.1, 0.1, 0.1, {"k": float(i)}))
    print(i, flush=True)
    i += 1
"""


def test_sigkill_mid_run_keeps_every_completed_turn(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(db)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    completed = []
    try:
        for line in proc.stdout:
            completed.append(int(line))
            if len(completed) == 40:
                break
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert db.with_name(db.name + "-wal").exists()
    with SessionStore(db, readonly=True) as reader:
        assert len(reader.turns(1)) >= len(completed)
    with SessionStore(db) as store:
        (session,) = store.list_sessions()
        assert session.status == "running"
        indices = [t.index for t in store.turns(session.id)]
    assert indices[: len(completed)] == completed
    assert indices == list(range(len(indices)))


@pytest.mark.parametrize("readonly", [False, True])
def test_foreign_sqlite_file_is_refused_and_left_untouched(tmp_path: Path, readonly: bool) -> None:
    db = tmp_path / "other.sqlite"
    conn = sqlite3.connect(db)
    conn.execute("CREATE TABLE sessions (name TEXT)")
    conn.execute("INSERT INTO sessions VALUES ('precious')")
    conn.commit()
    conn.close()
    before = _digest(db)
    with pytest.raises(StoreError, match=r"another application.*left untouched"):
        SessionStore(db, readonly=readonly)
    assert _digest(db) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.sqlite"]


def test_corrupt_file_is_refused_and_left_untouched(tmp_path: Path) -> None:
    db = tmp_path / "notes.sqlite"
    db.write_bytes(b"these are my notes, not a database\n" * 200)
    before = _digest(db)
    with pytest.raises(StoreError, match="not a readable SQLite database"):
        SessionStore(db)
    assert _digest(db) == before


def test_newer_schema_is_refused(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    SessionStore(db).close()
    conn = sqlite3.connect(db)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.close()
    before = _digest(db)
    with pytest.raises(StoreError, match="newer than this pepper-app"):
        SessionStore(db)
    assert _digest(db) == before


def test_directory_and_missing_file_errors(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="not a file"):
        SessionStore(tmp_path)
    missing = tmp_path / "missing.sqlite"
    with pytest.raises(StoreError, match="no such session database"):
        SessionStore(missing, readonly=True)
    assert not missing.exists()


def test_unknown_ids_duplicates_and_bad_values(tmp_path: Path) -> None:
    with SessionStore(tmp_path / "s.sqlite") as store:
        sid = _start(store)
        with pytest.raises(StoreError, match="no session with id 99"):
            store.get_session(99)
        with pytest.raises(StoreError, match="no session with id 99"):
            store.turns(99)
        with pytest.raises(StoreError, match="no session with id 99"):
            store.add_turn(99, _turn(0))
        with pytest.raises(StoreError, match="no session with id 99"):
            store.add_event(99, 0.0, "x", {})
        with pytest.raises(StoreError, match="no session with id 99"):
            store.end_session(99, ended_at=1.0, status="completed", summary={})
        store.add_turn(sid, _turn(0))
        with pytest.raises(StoreError, match="already has a turn 0"):
            store.add_turn(sid, _turn(0, user_text="again"))
        with pytest.raises(StoreError, match=r"listen_latency_s = nan: expected a finite number"):
            store.add_turn(sid, _turn(1, listen_latency_s=math.nan))
        with pytest.raises(StoreError, match="not JSON-serialisable"):
            store.add_event(sid, 0.0, "x", {"obj": object()})
        assert [t.user_text for t in store.turns(sid)] == ["I like song 0"]
    with (
        SessionStore(tmp_path / "s.sqlite", readonly=True) as reader,
        pytest.raises(StoreError, match="read-only"),
    ):
        _start(reader)


def test_closed_store_raises(tmp_path: Path) -> None:
    store = SessionStore(tmp_path / "s.sqlite")
    store.close()
    store.close()
    with pytest.raises(StoreError, match="closed"):
        store.list_sessions()


def test_threads_share_one_store(tmp_path: Path) -> None:
    with SessionStore(tmp_path / "s.sqlite") as store:
        sid = _start(store)

        def write(offset: int) -> None:
            for i in range(25):
                store.add_turn(sid, _turn(offset * 100 + i))
                store.add_event(sid, float(i), "t", {"w": offset})

        threads = [threading.Thread(target=write, args=(k,)) for k in range(4)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        assert len(store.turns(sid)) == 100
        assert len(store.events(sid)) == 100


def test_export_csv_flattens_affect_and_extras(tmp_path: Path) -> None:
    with SessionStore(tmp_path / "s.sqlite") as store:
        sid = _start(store)
        store.add_turn(sid, _turn(0))
        store.add_turn(sid, _turn(1, user_affect=None, reward=None, extras={"other": 2.0}))
        out = tmp_path / "turns.csv"
        assert store.export_csv(sid, out) == 2
    with out.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["index"] for r in rows] == ["0", "1"]
    assert rows[0]["emotion"] == "joy"
    assert float(rows[0]["valence"]) == pytest.approx(0.5)
    assert rows[0]["extra_sam_valence"] == "7.0" and rows[0]["extra_other"] == ""
    assert rows[1]["emotion"] == "" and rows[1]["reward"] == "" and rows[1]["extra_other"] == "2.0"


def test_export_to_unwritable_place_is_a_store_error(tmp_path: Path) -> None:
    with SessionStore(tmp_path / "s.sqlite") as store:
        sid = _start(store)
        with pytest.raises(StoreError, match="cannot write CSV"):
            store.export_csv(sid, tmp_path / "no" / "such" / "dir.csv")
