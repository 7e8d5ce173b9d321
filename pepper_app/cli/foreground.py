"""Keep a serving verb (`emulate`, `serve`, `router`) in the foreground until told to stop.

`Foreground` is a context manager: on entry SIGTERM starts to mean "stop" (as
Ctrl-C does), `wait(duration_s)` returns on Ctrl-C, SIGTERM or the duration,
and on exit the previous SIGTERM handler is back. The verb releases what it
serves in a `finally` around `wait`, inside the block, so a SIGTERM that arrives
during that clean-up does not kill it half-way. Main thread only (signal handlers).
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from types import FrameType, TracebackType
from typing import Any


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
