"""Stored sessions as a person reads them: the session list and one session's turn table.

`sessions_table(sessions)` is one row per session (what `pepper-app sessions
list` prints); `session_text(session, turns)` a session's header, its summary
and its turn table (`sessions show`). Wall-clock times are shown as UTC dates,
virtual-clock ones as seconds; long utterances are cut with an ellipsis.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime

from pepper_app.record.store import SessionRow, TurnRecord

EPOCH_FLOOR = 1e9
"""Times at or above this are wall-clock epochs; below, virtual-clock seconds."""

LIST_HEADER = ["id", "started", "status", "turns", "user", "persona", "tree", "condition"]
TURN_HEADER = ["turn", "topic", "emotion", "valence", "reward", "source", "user", "robot"]


def format_time(value: float | None) -> str:
    """A stored time: `YYYY-MM-DD HH:MM:SS` (UTC) for an epoch, `12.3s` for session time."""
    if value is None:
        return "-"
    if value >= EPOCH_FLOOR:
        return datetime.fromtimestamp(value, UTC).strftime("%Y-%m-%d %H:%M:%S")
    return f"{value:.1f}s"


def _short(text: str, width: int) -> str:
    text = " ".join(text.split())
    return text if len(text) <= width else text[: width - 1] + "…"


def text_table(header: list[str], rows: list[list[str]]) -> str:
    """Left-aligned columns two spaces apart, the header first; no trailing spaces."""
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)
    ]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)).rstrip()]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    return "\n".join(lines)


def _number(value: object, fmt: str = "+.2f") -> str:
    return format(value, fmt) if isinstance(value, int | float) else "-"


def sessions_table(sessions: Sequence[SessionRow]) -> str:
    """One row per session: id, start, status, turns, user, persona, tree, condition."""
    return text_table(
        LIST_HEADER,
        [
            [
                str(s.id),
                format_time(s.started_at),
                s.status,
                str(s.turns),
                s.user_id,
                s.persona or "-",
                s.tree,
                s.condition,
            ]
            for s in sessions
        ],
    )


def session_text(session: SessionRow, turns: Sequence[TurnRecord]) -> str:
    """A session's header line, its summary line (if any) and its turn table."""
    lines = [
        f"session {session.id}: {session.status}, {session.turns} turns, user {session.user_id}"
        f" (persona {session.persona or '-'}), robot {session.robot_id}, tree {session.tree}"
        f" ({session.condition}), seed {session.seed if session.seed is not None else '-'},"
        f" {format_time(session.started_at)} .. {format_time(session.ended_at)}"
    ]
    if session.summary:
        lines.append(
            "summary: " + ", ".join(f"{k}={v}" for k, v in sorted(session.summary.items()))
        )
    rows = []
    for turn in turns:
        affect = turn.user_affect or {}
        rows.append(
            [
                str(turn.index),
                turn.topic,
                str(affect.get("emotion", "-")),
                _number(affect.get("valence")),
                _number(turn.reward),
                turn.response_source,
                _short(turn.user_text, 40),
                _short(turn.robot_text, 48),
            ]
        )
    lines.append(text_table(TURN_HEADER, rows) if rows else "no turns")
    return "\n".join(lines)
