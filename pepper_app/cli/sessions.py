"""`pepper-app sessions list|show|export`: read the session database that `run` writes.

Examples:
  pepper-app sessions list
  pepper-app sessions show 3 --db runs/study.sqlite
  pepper-app sessions export 3 --csv session3.csv
  pepper-app sessions list --json

The database is opened read-only: these commands never change it.
"""

from __future__ import annotations

import argparse
import dataclasses
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

_EPOCH_FLOOR = 1e9
"""Times at or above this are wall-clock epochs; below, virtual-clock seconds."""


_LIST_HEADER = ["id", "started", "status", "turns", "user", "persona", "tree", "condition"]
_TURN_HEADER = ["turn", "topic", "emotion", "valence", "reward", "source", "user", "robot"]


def add_parser(sub: Any) -> None:
    """Register `pepper-app sessions list|show|export` and its options on the sub-parsers `sub`."""
    from pepper_app.record.store import DEFAULT_DB_PATH

    parser = sub.add_parser(
        "sessions",
        help="list, show and export the recorded sessions",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    actions = parser.add_subparsers(dest="sessions_verb", metavar="ACTION")
    actions.required = True

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--db",
            type=Path,
            default=DEFAULT_DB_PATH,
            metavar="FILE",
            help=f"session database (default: {DEFAULT_DB_PATH})",
        )
        p.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
        p.set_defaults(handler=run)

    common(actions.add_parser("list", help="one line per session"))
    show = actions.add_parser("show", help="a session's header and its turn table")
    show.add_argument("id", type=int, metavar="ID", help="session id (see `sessions list`)")
    common(show)
    export = actions.add_parser("export", help="write a session's turns as CSV")
    export.add_argument("id", type=int, metavar="ID", help="session id (see `sessions list`)")
    export.add_argument("--csv", type=Path, required=True, metavar="FILE", help="output CSV file")
    common(export)


def _time(value: float | None) -> str:
    if value is None:
        return "-"
    if value >= _EPOCH_FLOOR:
        return datetime.fromtimestamp(value, UTC).strftime("%Y-%m-%d %H:%M:%S")
    return f"{value:.1f}s"


def _short(text: str, width: int) -> str:
    text = " ".join(text.split())
    return text if len(text) <= width else text[: width - 1] + "…"


def _table(header: list[str], rows: list[list[str]]) -> str:
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)
    ]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)).rstrip()]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    return "\n".join(lines)


def _number(value: object, fmt: str = "+.2f") -> str:
    return format(value, fmt) if isinstance(value, int | float) else "-"


def run(args: argparse.Namespace) -> int:
    """List, show or export stored sessions, by sub-verb.

    Args:
        args: the parsed command line of `pepper-app sessions`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    from pepper_app.cli.output import emit_json
    from pepper_app.record.store import SessionStore

    with SessionStore(args.db, readonly=True) as store:
        if args.sessions_verb == "list":
            sessions = store.list_sessions()
            if sessions:
                print(
                    _table(
                        [
                            "id",
                            "started",
                            "status",
                            "turns",
                            "user",
                            "persona",
                            "tree",
                            "condition",
                        ],
                        [
                            [
                                str(s.id),
                                _time(s.started_at),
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
                )
            else:
                print(f"no sessions in {args.db}")
            if args.json:
                emit_json({"db": str(args.db), "sessions": [s.to_dict() for s in sessions]})
            return 0

        session = store.get_session(args.id)
        if args.sessions_verb == "export":
            count = store.export_csv(args.id, args.csv)
            print(f"wrote {count} turns of session {args.id} to {args.csv}")
            if args.json:
                emit_json({"db": str(args.db), "id": args.id, "csv": str(args.csv), "turns": count})
            return 0

        turns = store.turns(args.id)
        print(
            f"session {session.id}: {session.status}, {session.turns} turns, user {session.user_id}"
            f" (persona {session.persona or '-'}), robot {session.robot_id}, tree {session.tree}"
            f" ({session.condition}), seed {session.seed if session.seed is not None else '-'},"
            f" {_time(session.started_at)} .. {_time(session.ended_at)}"
        )
        if session.summary:
            print("summary: " + ", ".join(f"{k}={v}" for k, v in sorted(session.summary.items())))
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
        print(
            _table(
                ["turn", "topic", "emotion", "valence", "reward", "source", "user", "robot"], rows
            )
            if rows
            else "no turns"
        )
        if args.json:
            emit_json(
                {
                    "db": str(args.db),
                    "session": session.to_dict(),
                    "turns": [dataclasses.asdict(t) for t in turns],
                }
            )
    return 0
