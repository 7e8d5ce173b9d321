"""Faults the emulated robot injects on command, as a real NAOqi fails.

`FaultInjection` is mixed into `NaoqiEmulator`: `kill()` closes the session
(clients see `disconnected`), `restart()` serves again on the same port (its
people perception starting `perception_startup_s` later, as at every start), `hang()`
stops answering without closing anything (like a SIGSTOPped NAOqi), `unregister()`
removes a service, `slow()` delays every call, `drop_every()` kills and restarts
periodically from a thread of its own.
"""

from __future__ import annotations

import logging
import threading
from typing import Any, Protocol

from hardware.naoqi.qilog import retire

log = logging.getLogger(__name__)


class _Host(Protocol):
    _lock: threading.RLock
    _session: Any
    _service_ids: dict[str, int]
    _services: list[Any]
    _audio: dict[str, threading.Event]
    _hung: bool
    _pending: list[Any]
    _delay_s: float
    _dropper: threading.Thread | None
    _dropping: threading.Event
    asr_subscribers: set[str]
    voice_subscribers: set[str]

    @property
    def running(self) -> bool: ...

    def start(self) -> Any: ...

    def kill(self) -> None: ...

    def restart(self) -> Any: ...

    def resume(self) -> None: ...

    def stop_dropping(self) -> None: ...

    def stop_speech(self) -> None: ...

    def _complete(self, item: Any) -> None: ...

    def perception_stopped(self) -> int: ...


class FaultInjection:
    """Kill, restart, hang, slow, unregister, periodic drops (mixed into `NaoqiEmulator`)."""

    _session: Any
    _service_ids: dict[str, int]
    _pending: list[Any]
    _hung: bool
    _delay_s: float
    _dropper: threading.Thread | None

    def kill(self: _Host) -> None:
        """Close the session at once, as if NAOqi crashed: clients see `disconnected`."""
        with self._lock:
            session, ids = self._session, self._service_ids
            self._session, self._service_ids = None, {}
            for stop in self._audio.values():
                stop.set()
            self._audio.clear()
            self.asr_subscribers.clear()
            self.voice_subscribers.clear()
        self.perception_stopped()
        if session is not None:
            session.close()
            # Unregistering (after the close, so clients see an abrupt loss) makes libqi
            # drop its references to the Python service objects now, not from one of
            # its threads while the interpreter exits (which aborts the process).
            for service_id in ids.values():
                try:
                    session.unregisterService(service_id)
                except RuntimeError:
                    log.debug("service %s already unregistered", service_id)
            retire((session, self._services))
        # Only now end the blocked calls: their replies can no longer reach anyone.
        self.stop_speech()

    def restart(self: _Host) -> Any:
        """Serve again on the same port after `kill`."""
        if self.running:
            return self
        return self.start()

    def hang(self: _Host) -> None:
        """Stop answering every call (the socket stays open) until `resume`."""
        with self._lock:
            self._hung = True

    def resume(self: _Host) -> None:
        """Answer again, including every call held while hung."""
        with self._lock:
            self._hung = False
            pending = self._pending
            self._pending = []
        for item in pending:
            threading.Thread(target=self._complete, args=(item,), daemon=True).start()

    def slow(self: _Host, delay_s: float) -> None:
        """Delay every call by `delay_s` seconds (0 to stop)."""
        with self._lock:
            self._delay_s = max(0.0, delay_s)

    def unregister(self: _Host, service: str) -> None:
        """Remove one service from the directory, as when a NAOqi module crashes."""
        with self._lock:
            service_id = self._service_ids.pop(service)
            session = self._session
        session.unregisterService(service_id)

    def register(self: _Host, service: str) -> None:
        """Serve one more service (one left out by `omit` or `unregister`) on the live session.

        A restarted NAOqi loads its modules one after another, so a client may meet
        a session whose directory lacks ALPeoplePerception for a while; this is how a
        test makes that moment last.

        Raises:
            ValueError: `service` is not one the emulator has, or is already served,
                or the emulator is not serving.
        """
        from hardware.naoqi_emulator.services import SERVICES

        classes = [cls for cls in SERVICES if service == cls.NAME]
        with self._lock:
            session = self._session
            if not classes or session is None or service in self._service_ids:
                raise ValueError(f"cannot register {service!r}: unknown, served, or not running")
        instance = classes[0](self)  # type: ignore[arg-type]  # the host is the EmulatorCore
        service_id = session.registerService(service, instance)
        with self._lock:
            self._service_ids[service] = service_id
            self._services.append(instance)

    def drop_every(self: _Host, period_s: float, down_s: float = 0.2) -> None:
        """Kill the session every `period_s` seconds and restart it `down_s` later."""
        self.stop_dropping()
        self._dropping.clear()

        def run() -> None:
            while not self._dropping.wait(period_s):
                self.kill()
                if self._dropping.wait(down_s):
                    return
                self.restart()

        dropper = threading.Thread(target=run, name="emulator-dropper", daemon=True)
        self._dropper = dropper
        dropper.start()

    def stop_dropping(self: _Host) -> None:
        self._dropping.set()
        if self._dropper is not None:
            self._dropper.join()
            self._dropper = None
