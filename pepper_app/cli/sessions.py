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
from pathlib import Path
from typing import Any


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
    from pepper_app.record.session_report import session_text, sessions_table
    from pepper_app.record.store import SessionStore

    with SessionStore(args.db, readonly=True) as store:
        if args.sessions_verb == "list":
            sessions = store.list_sessions()
            print(sessions_table(sessions) if sessions else f"no sessions in {args.db}")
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
        print(session_text(session, turns))
        if args.json:
            emit_json(
                {
                    "db": str(args.db),
                    "session": session.to_dict(),
                    "turns": [dataclasses.asdict(t) for t in turns],
                }
            )
    return 0
