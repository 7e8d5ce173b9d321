"""The session database under faults: refused up front with one clear line, never torn.

Real SQLite files, real processes: an unwritable store directory, a full disk
(a file-size limit in a child process, and a 1 MiB tmpfs where this machine
lets us mount one), a database another process holds locked, and two processes
writing one database at once.
"""

from __future__ import annotations

import os
import resource
import shutil
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from pepper_app.store import SessionStore, StoreError, TurnRecord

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


def _limit_file_size() -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))


def test_a_full_disk_is_refused_before_the_session(tmp_path: Path) -> None:
    """A 64 KiB file-size limit: the 1 MiB preflight probe cannot be written."""
    proc = subprocess.run(
        [*RUN, "--db", str(tmp_path / "s.sqlite")],
        capture_output=True,
        text=True,
        timeout=180,
        preexec_fn=_limit_file_size,
        cwd=tmp_path,
    )
    assert proc.returncode == 3, proc.stderr
    line = _one_error_line(proc)
    assert "file size limit" in line or "disk is full" in line, line
    assert "pepper:" not in proc.stdout


@pytest.fixture
def tiny_tmpfs(tmp_path: Path) -> Iterator[Path]:
    mount = tmp_path / "small"
    mount.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)],
        capture_output=True,
        timeout=20,
    )
    if done.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs CAP_SYS_ADMIN)")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True, timeout=20)


def test_a_full_tmpfs_is_refused_and_a_disk_filling_mid_write_tears_nothing(
    tiny_tmpfs: Path,
) -> None:
    with pytest.raises(StoreError, match="disk is full"):
        SessionStore(tiny_tmpfs / "s.sqlite").preflight()
    db = tiny_tmpfs / "t.sqlite"
    written = 0
    with SessionStore(db) as store:
        sid = _start(store)
        with pytest.raises(StoreError, match="disk is full"):
            for i in range(100_000):
                store.add_turn(sid, _turn(i))
                written += 1
        (tiny_tmpfs / "filler").unlink(missing_ok=True)
    assert written > 0
    copy = tiny_tmpfs.parent / "copy.sqlite"
    for suffix in ("", "-wal", "-shm"):
        src = Path(str(db) + suffix)
        if src.exists():
            shutil.copy(src, str(copy) + suffix)
    conn = sqlite3.connect(copy)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    (count,) = conn.execute("SELECT count(*) FROM turns").fetchone()
    assert count == written  # every turn that returned is there, the failed one is not
    conn.close()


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
from pepper_app.store import SessionStore, TurnRecord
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
