"""Faults the emulated robot injects on command, as a real NAOqi fails.

`Faults` is a component of `NaoqiEmulator`, constructed with its `EmulatorCore`:
`hang()` stops answering without closing anything (like a SIGSTOPped NAOqi) until
`resume()`, `slow()` delays every call, `drop_every()` kills and restarts the
robot periodically from a thread of its own. Every call a client makes passes
through `answer`, which applies them. (Killing, restarting and (un)registering
a service are the emulator's own lifecycle: `NaoqiEmulator.kill` and friends.)

Thread-safe: its state (hung, held calls, delay) is guarded by a lock of its own,
never held while a call runs or the core is called.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hardware.naoqi_emulator.core import EmulatorCore


@dataclass
class _Held:
    fn: Callable[..., Any]
    obj: Any
    args: tuple[Any, ...]
    promise: Any


class Faults:
    """Hang, slow, periodic drops: how the emulated robot answers (or does not)."""

    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self._lock = threading.Lock()
        self._hung = False
        self._held: list[_Held] = []
        self._delay_s = 0.0
        self._dropper: threading.Thread | None = None
        self._dropping = threading.Event()

    def answer(self, fn: Callable[..., Any], obj: Any, args: tuple[Any, ...]) -> Any:
        """`fn(obj, *args)` now, after the delay (`slow`), or held until `resume` (a future)."""
        with self._lock:
            if self._hung:
                held = _Held(fn, obj, args, self.core.qi.Promise())
                self._held.append(held)
                return held.promise.future()
            delay = self._delay_s
        if delay:
            time.sleep(delay)
        return fn(obj, *args)

    def hang(self) -> None:
        """Stop answering every call (the socket stays open) until `resume`."""
        with self._lock:
            self._hung = True

    def resume(self) -> None:
        """Answer again, including every call held while hung."""
        with self._lock:
            self._hung = False
            held, self._held = self._held, []
        for item in held:
            threading.Thread(target=_complete, args=(item,), daemon=True).start()

    def slow(self, delay_s: float) -> None:
        """Delay every call by `delay_s` seconds (0 to stop)."""
        with self._lock:
            self._delay_s = max(0.0, delay_s)

    def drop_every(self, period_s: float, down_s: float = 0.2) -> None:
        """Kill the robot every `period_s` seconds and restart it `down_s` later."""
        self.stop_dropping()
        self._dropping.clear()

        def run() -> None:
            while not self._dropping.wait(period_s):
                self.core.kill()
                if self._dropping.wait(down_s):
                    return
                self.core.restart()

        dropper = threading.Thread(target=run, name="emulator-dropper", daemon=True)
        with self._lock:
            self._dropper = dropper
        dropper.start()

    def stop_dropping(self) -> None:
        """End `drop_every` (waits for its thread); a no-op when not dropping."""
        self._dropping.set()
        with self._lock:
            dropper, self._dropper = self._dropper, None
        if dropper is not None:
            dropper.join()


def _complete(item: _Held) -> None:
    try:
        item.promise.setValue(item.fn(item.obj, *item.args))
    except Exception as exc:
        item.promise.setError(str(exc))
