"""Entry point of `pepper-app`: dispatch to one module per verb.

Each verb module defines `add_parser(subparsers)` and `run(args) -> int` and keeps
heavy imports inside `run`, so `pepper-app --help` stays fast. Every error the user
can cause is a `PepperAppError`: printed as one line on stderr with its exit code,
never as a traceback.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import importlib
import os
import sys
import threading
from collections.abc import Sequence
from typing import NoReturn

from pepper_app.core.errors import PepperAppError

VERBS: tuple[str, ...] = (
    "run",
    "tree",
    "sessions",
    "affect",
    "emulate",
    "policy",
    "chat",
    "study",
    "listen",
    "serve",
    "router",
    "certs",
)


class _Parser(argparse.ArgumentParser):
    """argparse that exits 2 with a one-line message naming the bad argument."""

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        """Refuse `--option=--` before argparse sees it.

        argparse drops a `--` value as if it were the end-of-options marker, so
        `--seed=--` would silently run with the default seed.
        """
        argv = list(sys.argv[1:] if args is None else args)
        for arg in argv:
            name, sep, value = arg.partition("=")
            if arg.startswith("--") and sep and value == "--":
                self.error(f"argument {name}: expected a value, got '--'")
        return super().parse_known_args(argv, namespace)

    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        sys.stderr.write(f"pepper-app: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """The `pepper-app` parser with every verb of `VERBS` (each module imported here)."""
    parser = _Parser(
        prog="pepper-app",
        description="Behaviour-tree runtime for emotion-aware conversation on Pepper.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    sub.required = True
    for verb in VERBS:
        module = importlib.import_module(f"pepper_app.cli.{verb}")
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one `pepper-app` command line; the exit code, never a traceback.

    Args:
        argv: the arguments after the program name (None: `sys.argv[1:]`).

    Returns:
        The verb's exit code; a `PepperAppError`'s own code (its message printed
        on one line), 130 on Ctrl-C.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.handler(args)
    except PepperAppError as exc:
        sys.stderr.write(f"pepper-app {args.verb}: error: {exc}\n")
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write(f"pepper-app {args.verb}: interrupted\n")
        return 130
    return code


def run() -> NoReturn:
    """The `pepper-app` program (console script and `python -m`): `main`, then `_exit`."""
    _exit(main())


def _exit(code: int) -> NoReturn:
    """End the process with `code` without the interpreter's finalization.

    A last resort, kept because the cause lies in the native libraries: zenoh's
    runtime threads and libqi's call their Python callbacks from threads Python
    does not own. One that takes the GIL while the interpreter finalizes is ended
    with `pthread_exit`, whose forced unwind is caught by the library's catch-all
    (pyo3's `catch_unwind`, libqi's `catch (...)`): glibc prints `FATAL: exception
    not rethrown` and aborts, so a run that ended correctly exits with SIGABRT
    (-6). Every verb closes its sessions before it returns; this ends the process
    the way finalization would, minus that phase: `threading._shutdown` (what
    finalization calls: executors' exit hooks, then a join of the non-daemon
    threads), the `atexit` handlers (libqi's retired sessions are released there), output
    is flushed, then `os._exit`.
    """
    threading._shutdown()  # type: ignore[attr-defined]  # as finalization: hooks, then joins
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a closed pipe: nothing more to write
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    run()
