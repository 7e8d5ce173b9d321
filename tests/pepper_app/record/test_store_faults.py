"""The session database under faults: refused up front with one clear line, never torn.

Real SQLite files, real processes: an unwritable store directory, a disk that
fills (before the session and mid-write), a database another process holds
locked, and two processes writing one database at once.

A full disk is simulated the way any user can, with no mount: a child process
runs under a file-size limit (`RLIMIT_FSIZE`, with SIGXFSZ ignored), so the
kernel refuses the write that would grow a file past the limit, at the moment
and in the place a full disk refuses it (mid-page of the WAL, in the middle of
a commit). The kernel's errno is EFBIG instead of ENOSPC; the store gives it
the same handling (the transaction rolled back, one `StoreError` line naming
the cause, exit 3).
"""

from __future__ import annotations

import os
import resource
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from pepper_app.record.store import PROBE_BYTES, SessionStore, StoreError, TurnRecord

CLI = [sys.executable, "-m", "pepper_app.cli.main"]
RUN = [*CLI, "run", "--turns", "2", "--no-record", "--quiet", "--policy", "rules"]


def _turn(i: int) -> TurnRecord:
    return TurnRecord(
        index=i,
        started_at=float(i),
        ended_at=i + 0.5,
        topic="t",
        user_text="hello " * 20,
        user_affect=None,
        robot_text="hi " * 20,
        response_source="rules",
        reward=0.1,
        listen_latency_s=0.1,
        respond_latency_s=0.1,
        extras={},
    )


def _start(store: SessionStore) -> int:
    return store.start_session(
        robot_id="pepper",
        user_id="u",
        persona=None,
        tree="session",
        condition="session",
        seed=0,
        config_json="{}",
        started_at=time.time(),
    )


def _one_error_line(proc: subprocess.CompletedProcess[str]) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def test_a_store_directory_that_is_a_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "blocker").write_text("x")
    db = tmp_path / "blocker" / "s.sqlite"
    with pytest.raises(StoreError, match="cannot create the store directory"):
        SessionStore(db)
    proc = subprocess.run([*RUN, "--db", str(db)], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 3
    assert "cannot create the store directory" in _one_error_line(proc)


@pytest.fixture
def unwritable_dir(tmp_path: Path) -> Iterator[Path]:
    """A directory this process cannot write: mode 0555, or for root (who writes
    anywhere) a read-only tmpfs."""
    store_dir = tmp_path / "ro"
    store_dir.mkdir()
    if os.getuid() != 0:
        store_dir.chmod(0o555)
        yield store_dir
        store_dir.chmod(0o755)
        return
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(store_dir)],
        capture_output=True,
        timeout=20,
    )
    if done.returncode != 0:
        pytest.skip("running as root without the right to mount a read-only tmpfs")
    try:
        yield store_dir
    finally:
        subprocess.run(["umount", "-l", str(store_dir)], capture_output=True, timeout=20)


def test_an_unwritable_store_directory_is_refused_before_the_session(
    tmp_path: Path, unwritable_dir: Path
) -> None:
    proc = subprocess.run(
        [*RUN, "--db", str(unwritable_dir / "s.sqlite")],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=tmp_path,
    )
    assert proc.returncode == 3, proc.stderr
    line = _one_error_line(proc)
    assert "s.sqlite" in line and "cannot write" in line, line
    assert "pepper:" not in proc.stdout  # refused before anyone was greeted


def _limit_file_size(limit: int) -> Callable[[], None]:
    """A `preexec_fn`: no file of the child may grow past `limit` bytes.

    SIGXFSZ (the kernel's signal for such a write, fatal by default) is ignored,
    so the write fails with EFBIG and the code under test sees the error, as it
    sees ENOSPC on a full disk; CPython ignores it too, this makes it explicit.
    """

    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


PROBE_LIMIT = 512 * 1024
"""Room for the database's schema, not for the 1 MiB preflight probe."""


def test_a_full_disk_is_refused_before_the_session(tmp_path: Path) -> None:
    """The disk takes the schema but not the preflight probe: refused before models load."""
    assert PROBE_LIMIT < PROBE_BYTES
    proc = subprocess.run(
        [*RUN, "--db", str(tmp_path / "s.sqlite")],
        capture_output=True,
        text=True,
        timeout=180,
        preexec_fn=_limit_file_size(PROBE_LIMIT),
        cwd=tmp_path,
    )
    assert proc.returncode == 3, proc.stderr
    line = _one_error_line(proc)
    assert "s.sqlite" in line and "cannot write beside the database" in line, line
    assert "file size limit is reached" in line, line
    assert "pepper:" not in proc.stdout  # refused before anyone was greeted


def test_a_disk_filling_under_a_recorded_session_ends_it_with_the_cause_in_one_line(
    tmp_path: Path,
) -> None:
    """Recording and store share the limit: the recording fills first, then the store.

    No traceback (rerun's flush and the session close both fail on the same disk), the
    store's error is the last line, exit 3, and the turns stored before it are whole.
    """
    db = tmp_path / "s.sqlite"
    proc = subprocess.run(
        [*CLI, "run", "--turns", "400", "--quiet", "--policy", "rules", "--db", str(db)],
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=_limit_file_size(PROBE_BYTES + 64 * 1024),
        cwd=tmp_path,
    )
    assert proc.returncode == 3, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines[-1].startswith("pepper-app run: error: ") and "file size limit" in lines[-1]
    assert any("could not be finished" in line for line in lines), proc.stderr
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        assert conn.execute("SELECT count(*) FROM turns").fetchone()[0] > 0


FILL_LIMIT = 256 * 1024
"""Room for the schema and some turns; the WAL reaches it mid-session."""

FILLER = """
import os, sys, time
from pepper_app.record.store import SessionStore, StoreError, TurnRecord
db, after = sys.argv[1], sys.argv[2]
store = SessionStore(db)
sid = store.start_session(robot_id="pepper", user_id="u", persona=None, tree="session",
    condition="session", seed=0, config_json="{}", started_at=time.time())
print("session", sid, flush=True)
try:
    for i in range(100_000):
        store.add_turn(sid, TurnRecord(index=i, started_at=float(i), ended_at=i + 0.5,
            topic="t", user_text="hello " * 20, user_affect=None, robot_text="hi " * 20,
            response_source="rules", reward=0.1, listen_latency_s=0.1,
            respond_latency_s=0.1, extras={}))
        print("stored", i, flush=True)
except StoreError as exc:
    print("wal", os.path.getsize(db + "-wal"), flush=True)
    print(exc, file=sys.stderr, flush=True)
    if after == "die":
        os._exit(exc.exit_code)
    store.close()
    sys.exit(exc.exit_code)
print("never full", flush=True)
"""


@pytest.mark.parametrize("after", ["close", "die"])
def test_a_disk_filling_mid_session_loses_no_stored_turn_and_tears_nothing(
    tmp_path: Path, after: str
) -> None:
    """Turns until the disk is full: the failing turn is refused whole, one clear line.

    `close`: the store is closed after the failure, as the runtime does. `die`:
    the process exits at once, so the next process finds the WAL as the full
    disk left it, its last frame cut off mid-write.
    """
    db = tmp_path / "s.sqlite"
    proc = subprocess.run(
        [sys.executable, "-c", FILLER, str(db), after],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_limit_file_size(FILL_LIMIT),
        cwd=tmp_path,
    )
    assert proc.returncode == StoreError.exit_code, proc.stderr
    line = _one_error_line(proc)
    assert str(db) in line and "file size limit is reached" in line, line
    out = proc.stdout.split()
    sid = int(out[out.index("session") + 1])
    stored = [int(out[i + 1]) for i, word in enumerate(out) if word == "stored"]
    assert len(stored) > 3 and stored == list(range(len(stored)))  # the disk filled mid-session
    assert int(out[out.index("wal") + 1]) == FILL_LIMIT  # the WAL grew until the disk took no more

    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    rows = conn.execute("SELECT idx, user_text FROM turns ORDER BY idx").fetchall()
    conn.close()
    # Every turn that returned is there, whole; the one that failed is not.
    assert rows == [(i, "hello " * 20) for i in stored]
    # With space back, the same session takes the next turn.
    with SessionStore(db) as store:
        store.add_turn(sid, _turn(len(stored)))
        assert [t.index for t in store.turns(sid)] == [*stored, len(stored)]


def test_the_disk_probe_never_writes_through_a_planted_link(tmp_path: Path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me", encoding="utf-8")
    db = tmp_path / "s.sqlite"
    # the name a predictable probe would take, planted before the store opens
    (tmp_path / f".{db.name}.{os.getpid()}.probe").symlink_to(victim)
    with SessionStore(db, preflight=True):
        pass
    assert victim.read_text(encoding="utf-8") == "keep me"
    left = sorted(p.name for p in tmp_path.iterdir() if p.name.endswith(".probe"))
    assert left == [f".{db.name}.{os.getpid()}.probe"]


def test_a_database_locked_past_the_timeout_is_a_clear_error(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    SessionStore(db).close()
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sqlite3, sys, time\n"
            "c = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
            "c.execute('BEGIN IMMEDIATE')\n"
            "print('locked', flush=True)\n"
            "time.sleep(60)\n",
            str(db),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        started = time.monotonic()
        with (
            SessionStore(db, lock_timeout_s=0.5) as store,
            pytest.raises(StoreError, match=r"locked by another writer for more than 0.5 s"),
        ):
            store.preflight()
        assert 0.4 <= time.monotonic() - started < 10
    finally:
        holder.kill()
        holder.wait()


WRITER = """
import sys, time
from pepper_app.record.store import SessionStore, TurnRecord
with SessionStore(sys.argv[1]) as store:
    sid = store.start_session(robot_id=sys.argv[2], user_id="u", persona=None, tree="session",
        condition="session", seed=0, config_json="{}", started_at=time.time())
    for i in range(60):
        store.add_event(sid, float(i), "PersonArrived", {"i": i})
        store.add_turn(sid, TurnRecord(index=i, started_at=float(i), ended_at=i + 0.5, topic="t",
            user_text="u" * 500, user_affect=None, robot_text="r" * 500, response_source="rules",
            reward=0.1, listen_latency_s=0.1, respond_latency_s=0.1, extras={}))
        store.add_event(sid, i + 0.5, "ConnectionChanged", {"i": i})
        store.flush()
    store.end_session(sid, ended_at=time.time(), status="completed", summary={"turns": 60})
print("done", flush=True)
"""


def test_two_processes_writing_one_database_both_succeed(tmp_path: Path) -> None:
    """Two robots, one study database: both sessions land whole, side by side."""
    db = tmp_path / "shared.sqlite"
    SessionStore(db).close()
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", WRITER, str(db), robot],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for robot in ("pepper-a", "pepper-b")
    ]
    for proc in procs:
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0 and out.strip() == "done", err
    with SessionStore(db, readonly=True) as store:
        sessions = store.list_sessions()
        assert sorted(s.robot_id for s in sessions) == ["pepper-a", "pepper-b"]
        assert {s.status for s in sessions} == {"completed"}
        for s in sessions:
            assert [t.index for t in store.turns(s.id)] == list(range(60))
            assert len(store.events(s.id)) == 120
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    conn.close()


def test_two_writers_in_threads_of_two_stores_interleave_whole_rows(tmp_path: Path) -> None:
    """Two connections (as two processes have) adding turns as fast as they can."""
    db = tmp_path / "s.sqlite"
    errors: list[BaseException] = []

    def writer() -> None:
        try:
            with SessionStore(db) as store:
                sid = _start(store)
                for i in range(40):
                    store.add_turn(sid, _turn(i))
                    store.add_event(sid, float(i), "tick", {"i": i})
                    store.flush()
        except BaseException as exc:
            errors.append(exc)

    SessionStore(db).close()
    threads = [threading.Thread(target=writer) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors, errors
    with SessionStore(db, readonly=True) as store:
        for s in store.list_sessions():
            assert [t.index for t in store.turns(s.id)] == list(range(40))
            assert len(store.events(s.id)) == 40
