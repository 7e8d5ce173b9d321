"""The session database: every session, turn and notable event of a run, in SQLite.

Durability: WAL journal with `synchronous=FULL`, and `add_turn` commits before it
returns, so a turn that was added survives a SIGKILL (and a power cut) of the
process. Events are cheaper: they join the open transaction and are committed
with the next turn, `end_session`, `close`, or every `EVENT_BATCH` events, so a
crash can lose at most the events since the last turn, never a turn.

Safety: a file is only written to once it is known to be a pepper-app database
(its `application_id`) or an empty one. A foreign or corrupt SQLite file, or one
from a newer schema, raises `StoreError` and is left byte-for-byte untouched.

Schema versions live in `PRAGMA user_version`; `_MIGRATIONS[i]` upgrades version i
to i + 1, each in its own transaction.

Thread-safety: one `SessionStore` may be shared by the threads of a process
(every method holds an internal lock). Several processes may read one file at
once (WAL), and several may write it (two robots, one study): SQLite serialises
the writers, each write waits up to `lock_timeout_s` for the lock (the runtime
commits its events every tick, so it never holds the lock long), and a writer
kept out longer gets a `StoreError` saying so; a transaction is whole or absent.

Failures: an unwritable directory, a full disk, a file-size limit and a lock held
past the timeout are `StoreError`s with one line saying which (`preflight()`
checks them all before a session starts); a failed write rolls its transaction
back, so no torn row is left.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import json
import math
import os
import sqlite3
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

from pepper_app.core.errors import PepperAppError

DEFAULT_DB_PATH = Path("runs/sessions.sqlite")
"""Where `pepper-app run` writes and `pepper-app sessions` reads by default."""

APPLICATION_ID = 0x50505052
"""`PRAGMA application_id` of a pepper-app database ("PPPR")."""

SCHEMA_VERSION = 2
EVENT_BATCH = 256
LOCK_TIMEOUT_S = 5.0
"""How long a write waits for another process's write lock before a StoreError."""
PROBE_BYTES = 1 << 20
"""What `preflight` writes to prove the disk takes a session's worth of rows."""
_T = TypeVar("_T")

_MIGRATIONS: tuple[str, ...] = (
    """
    CREATE TABLE sessions (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        robot_id TEXT NOT NULL,
        user_id TEXT NOT NULL,
        persona TEXT,
        tree TEXT NOT NULL,
        condition TEXT NOT NULL,
        seed INTEGER,
        config_json TEXT NOT NULL,
        started_at REAL NOT NULL,
        ended_at REAL,
        status TEXT NOT NULL DEFAULT 'running',
        summary_json TEXT
    );
    CREATE TABLE turns (
        session_id INTEGER NOT NULL REFERENCES sessions(id),
        idx INTEGER NOT NULL,
        started_at REAL NOT NULL,
        ended_at REAL NOT NULL,
        topic TEXT NOT NULL,
        user_text TEXT NOT NULL,
        user_affect_json TEXT,
        robot_text TEXT NOT NULL,
        response_source TEXT NOT NULL,
        reward REAL,
        listen_latency_s REAL NOT NULL,
        respond_latency_s REAL NOT NULL,
        extras_json TEXT NOT NULL,
        PRIMARY KEY (session_id, idx)
    );
    CREATE TABLE events (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        session_id INTEGER NOT NULL REFERENCES sessions(id),
        t REAL NOT NULL,
        kind TEXT NOT NULL,
        payload_json TEXT NOT NULL
    );
    CREATE INDEX events_by_session ON events (session_id, t);
    """,
    # 2: the user study (pepper_app.study): participants, answers, one-time tokens,
    # and the steps of each participant's run that are done (for resuming).
    """
    CREATE TABLE study_participants (
        participant TEXT PRIMARY KEY,
        condition TEXT NOT NULL,
        persona TEXT,
        status TEXT NOT NULL DEFAULT 'assigned',
        updated_at REAL NOT NULL
    );
    CREATE TABLE study_answers (
        participant TEXT NOT NULL REFERENCES study_participants(participant),
        condition TEXT NOT NULL,
        session INTEGER NOT NULL,
        questionnaire TEXT NOT NULL,
        item TEXT NOT NULL,
        value INTEGER,
        session_id INTEGER REFERENCES sessions(id),
        answered_at REAL NOT NULL,
        PRIMARY KEY (participant, session, questionnaire, item)
    );
    CREATE TABLE study_tokens (
        token TEXT PRIMARY KEY,
        participant TEXT NOT NULL REFERENCES study_participants(participant),
        session INTEGER NOT NULL,
        questionnaire TEXT NOT NULL,
        issued_at REAL NOT NULL,
        used_at REAL,
        answer_json TEXT
    );
    CREATE TABLE study_steps (
        participant TEXT NOT NULL REFERENCES study_participants(participant),
        step TEXT NOT NULL,
        done_at REAL NOT NULL,
        PRIMARY KEY (participant, step)
    );
    """,
)


class StoreError(PepperAppError):
    """The database is missing, foreign, corrupt, newer, locked, unwritable, or an id is unknown."""

    exit_code = 3


def _os_reason(exc: OSError) -> str:
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return "the disk is full"
    if exc.errno == errno.EFBIG:
        return "the file size limit is reached"
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return "the directory is not writable"
    return exc.strerror or str(exc)


def _file_size_limit_reached(path: Path) -> int | None:
    """The process's file-size limit in bytes if a file of the database at `path` is at it.

    Why this is asked: SQLite reports a write the kernel refused with ENOSPC (a
    full disk) as SQLITE_FULL, but a write refused with EFBIG (the file-size
    limit, `ulimit -f` / RLIMIT_FSIZE, reached) as a plain SQLITE_IOERR_WRITE,
    "disk I/O error": it retries the short write that stopped at the limit, and
    the retry gets EFBIG. For the user both mean the same (the database cannot
    grow; the write failed whole and nothing stored before it is lost), so a
    disk I/O error with the database's main file, WAL or rollback journal at the
    limit is named as the limit, not as a failing disk.

    Returns None where there is no finite limit (or no `resource` module), or
    no file of the database has reached it.
    """
    try:
        import resource
    except ImportError:  # not a POSIX system: no file-size limit to reach
        return None
    soft, _hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    if soft == resource.RLIM_INFINITY or soft < 0:
        return None
    for suffix in ("", "-wal", "-journal"):
        try:
            if os.path.getsize(f"{path}{suffix}") >= soft:
                return soft
        except OSError:
            continue
    return None


def _explain(path: Path, exc: sqlite3.Error, timeout_s: float) -> str:
    """One line saying what an SQLite failure means for the user.

    A full disk and a reached file-size limit (see `_file_size_limit_reached`)
    both say so, whatever SQLite's own code for them.
    """
    text = str(exc).lower()
    if "locked" in text or "busy" in text:
        return (
            f"{path}: the database is locked by another writer for more than {timeout_s:g} s; "
            "try again, or give this run its own --db"
        )
    if "disk i/o" in text and (limit := _file_size_limit_reached(path)) is not None:
        return (
            f"{path}: the file size limit is reached ({exc}: a file of the database is at "
            f"the process's {limit}-byte limit, `ulimit -f`); raise the limit or choose "
            "another --db"
        )
    if "full" in text or "too large" in text:
        return f"{path}: the disk is full ({exc}); free space or choose another --db"
    if "readonly" in text or "read-only" in text or "unable to open" in text:
        return f"{path}: cannot write the database or its directory ({exc}); check permissions"
    if "disk i/o" in text:
        return f"{path}: disk I/O error ({exc}); is the disk full or failing?"
    return f"{path}: database error ({exc})"


@dataclass(frozen=True)
class TurnRecord:
    """One conversational turn as stored: what was said, felt, answered and scored."""

    index: int
    started_at: float
    ended_at: float
    topic: str
    user_text: str
    user_affect: dict[str, object] | None
    robot_text: str
    response_source: str
    reward: float | None
    listen_latency_s: float
    respond_latency_s: float
    extras: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class SessionRow:
    """One session's header, with its turn count."""

    id: int
    robot_id: str
    user_id: str
    persona: str | None
    tree: str
    condition: str
    seed: int | None
    config_json: str
    started_at: float
    ended_at: float | None
    status: str
    summary: dict[str, Any]
    turns: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "robot_id": self.robot_id,
            "user_id": self.user_id,
            "persona": self.persona,
            "tree": self.tree,
            "condition": self.condition,
            "seed": self.seed,
            "started_at": self.started_at,
            "ended_at": self.ended_at,
            "status": self.status,
            "summary": self.summary,
            "turns": self.turns,
        }


CSV_COLUMNS: tuple[str, ...] = (
    "index",
    "started_at",
    "ended_at",
    "topic",
    "user_text",
    "emotion",
    "valence",
    "arousal",
    "confidence",
    "robot_text",
    "response_source",
    "reward",
    "listen_latency_s",
    "respond_latency_s",
)


def _json(value: object, what: str) -> str:
    try:
        return json.dumps(value, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise StoreError(f"{what} is not JSON-serialisable: {exc}") from exc


def _finite(value: float, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise StoreError(f"{what} = {value!r}: expected a finite number")
    return float(value)


class SessionStore:
    """A pepper-app session database at `path` (created with its parents if absent).

    With `readonly=True` the file must exist and nothing is ever written (the
    `sessions` CLI); otherwise the schema is created or migrated on open.
    `preflight=True` also runs `preflight()`, its disk probe before the file is
    even opened (a full disk then fails the probe, not the schema migration).
    """

    def __init__(
        self,
        path: Path,
        *,
        readonly: bool = False,
        lock_timeout_s: float = LOCK_TIMEOUT_S,
        preflight: bool = False,
    ) -> None:
        self.path = Path(path)
        self.readonly = readonly
        self.lock_timeout_s = lock_timeout_s
        self._lock = threading.Lock()
        self._pending_events = 0
        exists = self.path.exists()
        if exists and not self.path.is_file():
            raise StoreError(f"{self.path}: not a file (expected a pepper-app SQLite database)")
        if readonly and not exists:
            raise StoreError(
                f"{self.path}: no such session database (run `pepper-app run --db {self.path}`"
                " first, or pass --db FILE)"
            )
        if exists:
            self._inspect_read_only()
        elif not readonly:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(
                    f"{self.path.parent}: cannot create the store directory ({exc.strerror})"
                ) from None
        if preflight and not readonly:
            self._probe_disk(PROBE_BYTES)
        self._conn: sqlite3.Connection | None = self._connect()
        if preflight:
            self.preflight(probe_bytes=0)

    def _inspect_read_only(self) -> None:
        """Check identity and version without any chance of writing to the file."""
        try:
            probe = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True)
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: cannot open ({exc})") from exc
        try:
            app_id = probe.execute("PRAGMA application_id").fetchone()[0]
            version = probe.execute("PRAGMA user_version").fetchone()[0]
            tables = probe.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            raise StoreError(
                f"{self.path}: not a readable SQLite database ({exc}); left untouched"
            ) from exc
        finally:
            probe.close()
        if app_id != APPLICATION_ID and not (app_id == 0 and version == 0 and tables == 0):
            raise StoreError(
                f"{self.path}: a SQLite database of another application "
                f"(application_id {app_id:#x}, expected {APPLICATION_ID:#x}); left untouched"
            )
        if version > SCHEMA_VERSION:
            raise StoreError(
                f"{self.path}: schema version {version} is newer than this pepper-app's "
                f"({SCHEMA_VERSION}); upgrade pepper-app; left untouched"
            )
        if self.readonly and version < SCHEMA_VERSION:
            raise StoreError(
                f"{self.path}: schema version {version}, expected {SCHEMA_VERSION}; open it "
                "once for writing (e.g. with `pepper-app run --db`) to migrate it"
            )

    def _connect(self) -> sqlite3.Connection:
        if self.readonly:
            target, uri = f"{self.path.resolve().as_uri()}?mode=ro", True
        else:
            target, uri = str(self.path), False
        try:
            conn = sqlite3.connect(
                target,
                uri=uri,
                isolation_level=None,
                check_same_thread=False,
                timeout=self.lock_timeout_s,
            )
        except sqlite3.Error as exc:
            raise StoreError(_explain(self.path, exc, self.lock_timeout_s)) from None
        try:
            conn.execute("PRAGMA foreign_keys = ON")
            if not self.readonly:
                conn.execute("PRAGMA journal_mode = WAL")
                conn.execute("PRAGMA synchronous = FULL")
                self._migrate(conn)
        except sqlite3.Error as exc:
            conn.close()
            raise StoreError(_explain(self.path, exc, self.lock_timeout_s)) from None
        return conn

    @contextlib.contextmanager
    def _writing(self) -> Iterator[None]:
        """Hold the store's lock around a write.

        An SQLite failure (locked, disk full, read-only) undoes the open transaction
        and becomes a StoreError saying which.
        """
        with self._lock:
            try:
                yield
            except sqlite3.OperationalError as exc:
                conn = self._conn
                if conn is not None and conn.in_transaction:
                    with contextlib.suppress(sqlite3.Error):
                        conn.execute("ROLLBACK")
                self._pending_events = 0
                raise StoreError(_explain(self.path, exc, self.lock_timeout_s)) from None

    def preflight(self, probe_bytes: int = PROBE_BYTES) -> None:
        """Refuse, before a session starts, a store the session could not write to.

        Takes the write lock once (waiting up to `lock_timeout_s` for another
        writer), and writes and removes a `probe_bytes` file beside the
        database, so a full disk or a file-size limit shows now, not mid-session.

        Raises:
            StoreError: the directory is not writable, the disk is full, or another
                writer holds the database locked past the timeout.
        """
        if self.readonly:
            return
        if probe_bytes:
            self._probe_disk(probe_bytes)
        with self._writing():
            conn = self._writable()
            self._begin(conn)
            self._commit(conn)

    def _probe_disk(self, probe_bytes: int) -> None:
        """Write, fsync and remove `probe_bytes` beside the database.

        The probe is a fresh file made with `tempfile.mkstemp` (O_CREAT | O_EXCL, so a
        name planted in a shared directory, a symlink included, is never opened), and
        only the file this call made is removed.
        """
        probe: Path | None = None
        try:
            fd, name = tempfile.mkstemp(
                prefix=f".{self.path.name}.", suffix=".probe", dir=self.path.parent
            )
            probe = Path(name)
            with os.fdopen(fd, "wb") as fh:
                fh.write(b"\0" * probe_bytes)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise StoreError(
                f"{self.path}: cannot write beside the database "
                f"({_os_reason(exc)}); free space or choose another --db"
            ) from None
        finally:
            if probe is not None:
                with contextlib.suppress(OSError):
                    probe.unlink()

    @staticmethod
    def _migrate(conn: sqlite3.Connection) -> None:
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        for target in range(version + 1, SCHEMA_VERSION + 1):
            conn.execute("BEGIN IMMEDIATE")
            try:
                for statement in _MIGRATIONS[target - 1].split(";"):
                    if statement.strip():
                        conn.execute(statement)
                conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                conn.execute(f"PRAGMA user_version = {target}")
            except BaseException:
                conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")

    @property
    def journal_mode(self) -> str:
        with self._lock:
            return str(self._db().execute("PRAGMA journal_mode").fetchone()[0])

    def _db(self) -> sqlite3.Connection:
        if self._conn is None:
            raise StoreError(f"{self.path}: the session store is closed")
        return self._conn

    def _writable(self) -> sqlite3.Connection:
        if self.readonly:
            raise StoreError(f"{self.path}: opened read-only")
        return self._db()

    def _begin(self, conn: sqlite3.Connection) -> None:
        if not conn.in_transaction:
            conn.execute("BEGIN IMMEDIATE")

    def _commit(self, conn: sqlite3.Connection) -> None:
        if conn.in_transaction:
            conn.execute("COMMIT")
        self._pending_events = 0

    def _require_session(self, session_id: int) -> None:
        row = self._db().execute("SELECT 1 FROM sessions WHERE id = ?", (session_id,)).fetchone()
        if row is None:
            raise StoreError(f"{self.path}: no session with id {session_id!r}")

    def start_session(
        self,
        *,
        robot_id: str,
        user_id: str,
        persona: str | None,
        tree: str,
        condition: str,
        seed: int | None,
        config_json: str,
        started_at: float,
    ) -> int:
        """Create a session (status 'running'), committed; returns its id."""
        with self._writing():
            conn = self._writable()
            self._begin(conn)
            cursor = conn.execute(
                "INSERT INTO sessions (robot_id, user_id, persona, tree, condition, seed,"
                " config_json, started_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    robot_id,
                    user_id,
                    persona,
                    tree,
                    condition,
                    seed,
                    config_json,
                    _finite(started_at, "started_at"),
                ),
            )
            self._commit(conn)
            return int(cursor.lastrowid or 0)

    def add_turn(self, session_id: int, turn: TurnRecord) -> None:
        """Store one turn; it is durable (committed, fsynced) when this returns.

        Raises:
            StoreError: the session already has a turn with this index.
        """
        affect = None if turn.user_affect is None else _json(turn.user_affect, "user_affect")
        extras = _json({k: _finite(v, f"extras[{k!r}]") for k, v in turn.extras.items()}, "extras")
        values = (
            session_id,
            turn.index,
            _finite(turn.started_at, "started_at"),
            _finite(turn.ended_at, "ended_at"),
            turn.topic,
            turn.user_text,
            affect,
            turn.robot_text,
            turn.response_source,
            None if turn.reward is None else _finite(turn.reward, "reward"),
            _finite(turn.listen_latency_s, "listen_latency_s"),
            _finite(turn.respond_latency_s, "respond_latency_s"),
            extras,
        )
        with self._writing():
            conn = self._writable()
            self._require_session(session_id)
            self._begin(conn)
            try:
                conn.execute(
                    "INSERT INTO turns VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", values
                )
            except sqlite3.IntegrityError as exc:
                self._commit(conn)
                raise StoreError(
                    f"{self.path}: session {session_id} already has a turn {turn.index} ({exc})"
                ) from exc
            self._commit(conn)

    def add_event(self, session_id: int, t: float, kind: str, payload: dict[str, Any]) -> None:
        """Record an event; committed with the next turn or every EVENT_BATCH events."""
        text = _json(payload, f"event {kind!r} payload")
        with self._writing():
            conn = self._writable()
            self._require_session(session_id)
            self._begin(conn)
            conn.execute(
                "INSERT INTO events (session_id, t, kind, payload_json) VALUES (?, ?, ?, ?)",
                (session_id, _finite(t, "t"), kind, text),
            )
            self._pending_events += 1
            if self._pending_events >= EVENT_BATCH:
                self._commit(conn)

    def end_session(
        self, session_id: int, *, ended_at: float, status: str, summary: dict[str, Any]
    ) -> None:
        """Close a session with its final status and summary, committed."""
        text = _json(summary, "summary")
        with self._writing():
            conn = self._writable()
            self._require_session(session_id)
            self._begin(conn)
            conn.execute(
                "UPDATE sessions SET ended_at = ?, status = ?, summary_json = ? WHERE id = ?",
                (_finite(ended_at, "ended_at"), status, text, session_id),
            )
            self._commit(conn)

    def transact(self, work: Callable[[sqlite3.Connection], _T]) -> _T:
        """Run `work(conn)` in this store's write transaction, then commit; returns its result.

        For tables beside the sessions (the study's answers) written while a
        session runs: SQLite has one writer, and this store's open event batch
        holds the write lock, so a second connection would wait for it. `work`
        runs under a savepoint: if it raises, only its own changes are undone
        (pending events stay) and the exception propagates.
        """
        with self._writing():
            conn = self._writable()
            self._begin(conn)
            conn.execute("SAVEPOINT work")
            try:
                result = work(conn)
            except BaseException:
                conn.execute("ROLLBACK TO work")
                conn.execute("RELEASE work")
                raise
            conn.execute("RELEASE work")
            self._commit(conn)
            return result

    def flush(self) -> None:
        """Commit pending events now."""
        with self._writing():
            if not self.readonly:
                self._commit(self._db())

    _SESSION_SELECT = (
        "SELECT s.id, s.robot_id, s.user_id, s.persona, s.tree, s.condition, s.seed,"
        " s.config_json, s.started_at, s.ended_at, s.status, s.summary_json,"
        " (SELECT count(*) FROM turns t WHERE t.session_id = s.id) FROM sessions s"
    )

    @staticmethod
    def _session_row(row: tuple[Any, ...]) -> SessionRow:
        return SessionRow(
            id=row[0],
            robot_id=row[1],
            user_id=row[2],
            persona=row[3],
            tree=row[4],
            condition=row[5],
            seed=row[6],
            config_json=row[7],
            started_at=row[8],
            ended_at=row[9],
            status=row[10],
            summary=json.loads(row[11]) if row[11] else {},
            turns=row[12],
        )

    def list_sessions(self) -> list[SessionRow]:
        with self._lock:
            rows = self._db().execute(self._SESSION_SELECT + " ORDER BY s.id").fetchall()
        return [self._session_row(r) for r in rows]

    def get_session(self, session_id: int) -> SessionRow:
        """The session row `session_id`.

        Raises:
            StoreError: there is no such session.
        """
        with self._lock:
            row = (
                self._db()
                .execute(self._SESSION_SELECT + " WHERE s.id = ?", (session_id,))
                .fetchone()
            )
        if row is None:
            raise StoreError(f"{self.path}: no session with id {session_id!r}")
        return self._session_row(row)

    def turns(self, session_id: int) -> list[TurnRecord]:
        """The session's turns in index order (StoreError if the id is unknown)."""
        with self._lock:
            self._require_session(session_id)
            rows = (
                self._db()
                .execute(
                    "SELECT idx, started_at, ended_at, topic, user_text, user_affect_json,"
                    " robot_text, response_source, reward, listen_latency_s, respond_latency_s,"
                    " extras_json FROM turns WHERE session_id = ? ORDER BY idx",
                    (session_id,),
                )
                .fetchall()
            )
        return [
            TurnRecord(
                index=r[0],
                started_at=r[1],
                ended_at=r[2],
                topic=r[3],
                user_text=r[4],
                user_affect=None if r[5] is None else json.loads(r[5]),
                robot_text=r[6],
                response_source=r[7],
                reward=r[8],
                listen_latency_s=r[9],
                respond_latency_s=r[10],
                extras=json.loads(r[11]),
            )
            for r in rows
        ]

    def events(self, session_id: int) -> list[tuple[float, str, dict[str, Any]]]:
        """The session's events as (t, kind, payload), in time order."""
        with self._lock:
            self._require_session(session_id)
            rows = (
                self._db()
                .execute(
                    "SELECT t, kind, payload_json FROM events WHERE session_id = ? ORDER BY t, id",
                    (session_id,),
                )
                .fetchall()
            )
        return [(r[0], r[1], json.loads(r[2])) for r in rows]

    def export_csv(self, session_id: int, path: Path) -> int:
        """Write the session's turns as CSV (affect and extras flattened); returns rows.

        The file is written next to `path` and renamed over it, so an existing file
        is replaced whole or not at all.

        Raises:
            StoreError: the file cannot be written.
        """
        turns = self.turns(session_id)
        extra_keys = sorted({k for turn in turns for k in turn.extras})
        path = Path(path)
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        try:
            with tmp.open("w", newline="", encoding="utf-8") as fh:
                writer = csv.writer(fh)
                writer.writerow([*CSV_COLUMNS, *(f"extra_{k}" for k in extra_keys)])
                for turn in turns:
                    affect = turn.user_affect or {}
                    writer.writerow(
                        [
                            turn.index,
                            turn.started_at,
                            turn.ended_at,
                            turn.topic,
                            turn.user_text,
                            affect.get("emotion", ""),
                            affect.get("valence", ""),
                            affect.get("arousal", ""),
                            affect.get("confidence", ""),
                            turn.robot_text,
                            turn.response_source,
                            "" if turn.reward is None else turn.reward,
                            turn.listen_latency_s,
                            turn.respond_latency_s,
                            *(turn.extras.get(k, "") for k in extra_keys),
                        ]
                    )
            tmp.replace(path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise StoreError(f"cannot write CSV {path}: {exc}") from exc
        return len(turns)

    def close(self) -> None:
        """Commit pending events and close (idempotent; closed even if the commit fails)."""
        try:
            with self._writing():
                if self._conn is not None and not self.readonly:
                    self._commit(self._conn)
        finally:
            with self._lock:
                if self._conn is not None:
                    self._conn.close()
                    self._conn = None

    def __enter__(self) -> SessionStore:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
