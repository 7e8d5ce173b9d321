"""Keep a serving verb (`emulate`, `serve`, `router`) in the foreground until told to stop.

`Foreground` is a context manager: on entry SIGTERM starts to mean "stop" (as
Ctrl-C does), `wait(duration_s)` returns on Ctrl-C, SIGTERM or the duration,
and on exit the previous SIGTERM handler is back. `serve(banner, stop, duration_s)`
is the whole loop a verb runs inside the block: the banner, the wait, and `stop`
in a `finally`, so a SIGTERM that arrives during that clean-up does not kill it
half-way. Main thread only (signal handlers).
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time
from collections.abc import Callable
from types import FrameType, TracebackType
from typing import Any, TypeVar

T = TypeVar("T")


class Foreground:
    """Ctrl-C, SIGTERM or a duration ends `wait`; `served_s` is the time since entry."""

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._previous: Any = None
        self._started = 0.0

    def __enter__(self) -> Foreground:
        self._previous = signal.signal(signal.SIGTERM, self._on_sigterm)
        self._started = time.monotonic()
        return self

    def _on_sigterm(self, signum: int, frame: FrameType | None) -> None:
        self._stop.set()

    def wait(self, duration_s: float | None) -> None:
        """Block until Ctrl-C, SIGTERM or `duration_s` seconds (None: no limit)."""
        with contextlib.suppress(KeyboardInterrupt):
            self._stop.wait(duration_s)

    def serve(self, banner: str, stop: Callable[[], T], duration_s: float | None) -> T:
        """Print `banner` with "; Ctrl-C to stop", wait as `wait` does, then run `stop`.

        Args:
            banner: what is served and where, one line without its end.
            stop: releases what was served; it runs even when the wait raises.
            duration_s: the most seconds to serve (None: until Ctrl-C or SIGTERM).

        Returns:
            What `stop` returned (a final status, say).
        """
        sys.stdout.write(f"{banner}; Ctrl-C to stop\n")
        sys.stdout.flush()
        try:
            self.wait(duration_s)
        finally:
            result = stop()
        return result

    @property
    def served_s(self) -> float:
        """Seconds since the block was entered."""
        return time.monotonic() - self._started

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        signal.signal(signal.SIGTERM, self._previous)
