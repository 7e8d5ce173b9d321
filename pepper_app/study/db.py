"""The study's answers, tokens and progress, in the study folder's session database.

The tables (participants, answers, tokens, steps) are part of the session
database's schema (`pepper_app.record.store`, version 2): opening a study database
first opens it as a `SessionStore`, which creates it, migrates an older one and
refuses a foreign or newer file untouched. Sessions themselves are written by
the runtime into the same file, so an answer can name its `sessions.id`.

Answers are raw values (before reverse scoring); a missing answer is a row with
a NULL value or no row. Writes commit before they return. SQLite has one
writer and a running session's store holds the write lock between turns, so
every write goes through a `SessionStore.transact`: the study's own store, or
while a session runs, that session's (`use_store`).

Thread-safety: one `StudyDB` may be shared by threads (the tablet server's
request threads and the study runner); every method holds a lock.
"""

from __future__ import annotations

import json
import secrets
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

from pepper_app.record.store import SessionStore, StoreError

_T = TypeVar("_T")


@dataclass(frozen=True)
class Answer:
    """One questionnaire item's answer by a participant in a session (None: not answered)."""

    participant: str
    condition: str
    session: int
    questionnaire: str
    item: str
    value: int | None


@dataclass(frozen=True)
class Token:
    """A one-time token: who may answer which questionnaire of which session."""

    token: str
    participant: str
    session: int
    questionnaire: str
    used: bool
    answer_json: str | None

    @property
    def closed(self) -> bool:
        """Closed unanswered: the robot stopped waiting for it (`StudyDB.close_token`)."""
        return self.used and self.answer_json is None


class TokenError(Exception):
    """The token is unknown, or stale (already used with other answers, or revoked)."""


class StudyDB:
    """The study tables of the database at `path` (created and migrated on open)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._own = SessionStore(self.path)
        self._store: SessionStore = self._own
        self._lock = threading.Lock()
        try:
            self._conn: sqlite3.Connection | None = sqlite3.connect(
                str(self.path), isolation_level=None, check_same_thread=False, timeout=30.0
            )
        except sqlite3.Error as exc:
            self._own.close()
            raise StoreError(f"{self.path}: cannot open the study tables ({exc})") from exc

    def use_store(self, store: SessionStore | None) -> None:
        """Write through `store` (a running session's, on the same file); None: our own."""
        with self._lock:
            self._store = self._own if store is None else store

    def _db(self) -> sqlite3.Connection:
        if self._conn is None:
            raise StoreError(f"{self.path}: the study database is closed")
        return self._conn

    def _transact(self, work: Callable[[sqlite3.Connection], _T]) -> _T:
        with self._lock:
            store = self._store
        if store is self._own:
            return store.transact(work)
        try:
            return store.transact(work)
        except StoreError:
            # The session's store closed under us (an answer arriving as it ended):
            # our own store is then the only writer.
            return self._own.transact(work)

    def _write(self, sql: str, params: tuple[Any, ...] = ()) -> None:
        self._transact(lambda conn: conn.execute(sql, params))

    def enrol(self, participant: str, condition: str, persona: str | None = None) -> None:
        """Add a participant (or update the persona of a known one); committed."""
        self._write(
            "INSERT INTO study_participants (participant, condition, persona, updated_at)"
            " VALUES (?, ?, ?, ?) ON CONFLICT(participant) DO UPDATE SET"
            " persona = coalesce(excluded.persona, persona)",
            (participant, condition, persona, time.time()),
        )

    def set_status(self, participant: str, status: str) -> None:
        self._write(
            "UPDATE study_participants SET status = ?, updated_at = ? WHERE participant = ?",
            (status, time.time(), participant),
        )

    def status(self, participant: str) -> str | None:
        with self._lock:
            row = (
                self._db()
                .execute(
                    "SELECT status FROM study_participants WHERE participant = ?", (participant,)
                )
                .fetchone()
            )
        return None if row is None else str(row[0])

    def participants(self) -> list[tuple[str, str, str | None, str]]:
        """(participant, condition, persona, status) of everyone enrolled."""
        with self._lock:
            rows = (
                self._db()
                .execute(
                    "SELECT participant, condition, persona, status FROM study_participants"
                    " ORDER BY participant"
                )
                .fetchall()
            )
        return [(r[0], r[1], r[2], r[3]) for r in rows]

    def mark_step(self, participant: str, step: str) -> None:
        self._write(
            "INSERT OR IGNORE INTO study_steps VALUES (?, ?, ?)", (participant, step, time.time())
        )

    def steps_done(self, participant: str) -> set[str]:
        with self._lock:
            rows = (
                self._db()
                .execute("SELECT step FROM study_steps WHERE participant = ?", (participant,))
                .fetchall()
            )
        return {r[0] for r in rows}

    def reset(self, participant: str) -> None:
        """Forget a participant's steps, answers and tokens (for `study run --again`)."""

        def work(conn: sqlite3.Connection) -> None:
            for table in ("study_steps", "study_answers", "study_tokens"):
                conn.execute(f"DELETE FROM {table} WHERE participant = ?", (participant,))
            conn.execute(
                "UPDATE study_participants SET status = 'assigned' WHERE participant = ?",
                (participant,),
            )

        self._transact(work)

    def add_answers(
        self,
        participant: str,
        session: int,
        questionnaire: str,
        values: dict[str, int | None],
        session_id: int | None = None,
    ) -> None:
        """Store raw answers of one questionnaire; an item already answered is replaced."""
        now = time.time()

        def work(conn: sqlite3.Connection) -> None:
            row = conn.execute(
                "SELECT condition FROM study_participants WHERE participant = ?", (participant,)
            ).fetchone()
            if row is None:
                raise StoreError(f"{self.path}: participant {participant!r} is not enrolled")
            conn.executemany(
                "INSERT OR REPLACE INTO study_answers VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                [
                    (participant, row[0], session, questionnaire, item, v, session_id, now)
                    for item, v in values.items()
                ],
            )

        self._transact(work)

    def answers(self) -> list[Answer]:
        """Every stored answer, ordered by participant, session, questionnaire, item."""
        with self._lock:
            rows = (
                self._db()
                .execute(
                    "SELECT participant, condition, session, questionnaire, item, value"
                    " FROM study_answers ORDER BY participant, session, questionnaire, item"
                )
                .fetchall()
            )
        return [Answer(*r) for r in rows]

    def issue_token(self, participant: str, session: int, questionnaire: str) -> str:
        """A fresh unguessable token for one questionnaire of one session."""
        token = secrets.token_urlsafe(24)
        self._write(
            "INSERT INTO study_tokens (token, participant, session, questionnaire, issued_at)"
            " VALUES (?, ?, ?, ?, ?)",
            (token, participant, session, questionnaire, time.time()),
        )
        return token

    def token(self, token: str) -> Token:
        """The token's record.

        Raises:
            TokenError: unknown token.
        """
        with self._lock:
            row = (
                self._db()
                .execute(
                    "SELECT token, participant, session, questionnaire, used_at, answer_json"
                    " FROM study_tokens WHERE token = ?",
                    (token,),
                )
                .fetchone()
            )
        if row is None:
            raise TokenError("unknown token")
        return Token(row[0], row[1], row[2], row[3], row[4] is not None, row[5])

    def close_token(self, token: str) -> bool:
        """Close an unanswered token, so a later submission is refused; committed.

        Returns True when it was open (False: answered or closed before, or unknown).
        """

        def work(conn: sqlite3.Connection) -> bool:
            cur = conn.execute(
                "UPDATE study_tokens SET used_at = ? WHERE token = ? AND used_at IS NULL",
                (time.time(), token),
            )
            return cur.rowcount > 0

        return self._transact(work)

    def close_open_tokens(self, participant: str) -> int:
        """Close every unanswered token of a participant (a run that was cut off); the count."""

        def work(conn: sqlite3.Connection) -> int:
            cur = conn.execute(
                "UPDATE study_tokens SET used_at = ? WHERE participant = ? AND used_at IS NULL",
                (time.time(), participant),
            )
            return int(cur.rowcount)

        return self._transact(work)

    def redeem(self, token: str, values: dict[str, int | None], canonical: str) -> bool:
        """Store the answers under a one-time token, atomically.

        Returns True when stored now, False when the same answers (same canonical
        JSON) were already stored with this token (an idempotent repeat).

        Raises:
            TokenError: unknown token, used before with different answers, or closed.
        """
        now = time.time()

        def work(conn: sqlite3.Connection) -> bool:
            row = conn.execute(
                "SELECT t.participant, t.session, t.questionnaire, t.used_at, t.answer_json,"
                " p.condition FROM study_tokens t JOIN study_participants p"
                " ON p.participant = t.participant WHERE t.token = ?",
                (token,),
            ).fetchone()
            if row is None:
                raise TokenError("unknown token")
            participant, session, qid, used_at, previous, condition = row
            if used_at is not None:
                if previous == canonical:
                    return False
                if previous is None:
                    raise TokenError("this form is closed: the robot stopped waiting for it")
                raise TokenError("this page was already answered")
            conn.executemany(
                "INSERT OR REPLACE INTO study_answers VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                [
                    (participant, condition, session, qid, item, v, None, now)
                    for item, v in values.items()
                ],
            )
            conn.execute(
                "UPDATE study_tokens SET used_at = ?, answer_json = ? WHERE token = ?",
                (now, canonical, token),
            )
            return True

        return self._transact(work)

    def session_ids(self, participant: str) -> list[int]:
        """The participant's sessions (ids in the sessions table), oldest first."""
        with self._lock:
            rows = (
                self._db()
                .execute("SELECT id FROM sessions WHERE user_id = ? ORDER BY id", (participant,))
                .fetchall()
            )
        return [int(r[0]) for r in rows]

    def close(self) -> None:
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None
            self._own.close()

    def __enter__(self) -> StudyDB:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def canonical_json(values: dict[str, int | None]) -> str:
    """The answers as compact JSON with sorted keys, so equal answers give equal text."""
    return json.dumps(values, sort_keys=True, separators=(",", ":"))
