"""Clocks shared by the tick loop and the backends.

The simulator and the tree must agree on time, so both read one `Clock`. A
`VirtualClock` jumps instantly (fast, deterministic runs and tests); a `WallClock`
really sleeps (`--realtime`, the real robot). Listeners registered with
`on_advance` are called after every sleep with the seconds that passed since the
previous call: that is how the simulator steps its physics in lock-step with the tree.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable

AdvanceListener = Callable[[float], None]


class Clock(ABC):
    """Monotonic seconds since the clock started, plus a sleep that advances it."""

    def __init__(self) -> None:
        self._listeners: list[AdvanceListener] = []

    @abstractmethod
    def now(self) -> float:
        """Seconds since this clock started."""

    @abstractmethod
    def _sleep(self, seconds: float) -> float:
        """Let `seconds` pass; return how many passed on this clock since the last return."""

    def sleep(self, seconds: float) -> None:
        """Let time pass, then tell every listener how much passed.

        Raises:
            ValueError: `seconds` is negative.
        """
        if seconds < 0:
            raise ValueError(f"cannot sleep a negative time ({seconds} s)")
        elapsed = self._sleep(seconds)
        for listener in list(self._listeners):
            listener(elapsed)

    def on_advance(self, listener: AdvanceListener) -> None:
        self._listeners.append(listener)

    def remove_listener(self, listener: AdvanceListener) -> None:
        if listener in self._listeners:
            self._listeners.remove(listener)


class VirtualClock(Clock):
    """A clock that only moves when slept on: runs as fast as the code allows."""

    def __init__(self, start: float = 0.0) -> None:
        super().__init__()
        self._now = start
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._now

    def _sleep(self, seconds: float) -> float:
        with self._lock:
            self._now += seconds
        return seconds


class WallClock(Clock):
    """The real monotonic clock; `sleep` blocks.

    Listeners hear all the time that passed since they were last told, not only
    the sleep: a tick loop sleeps what is left of its period after its work, and
    a simulator advanced by the sleeps alone would fall behind `now()` by every
    tick's work (and stand still while a leaf blocks a whole period).
    """

    def __init__(self) -> None:
        super().__init__()
        self._start = time.monotonic()
        self._told = self._start
        self._lock = threading.Lock()

    def now(self) -> float:
        return time.monotonic() - self._start

    def on_advance(self, listener: AdvanceListener) -> None:
        """Register `listener`; the first one hears the time from now on, not since the start."""
        with self._lock:
            if not self._listeners:
                self._told = time.monotonic()
        super().on_advance(listener)

    def _sleep(self, seconds: float) -> float:
        time.sleep(seconds)
        with self._lock:
            now = time.monotonic()
            elapsed, self._told = now - self._told, now
        return elapsed
