"""The emulated robot's service directory: its qi session and the services it serves.

`ServiceDirectory` serves (`open`) the fake services of `services.SERVICES` on a
standalone libqi session, serves one more (`register`) or one less
(`unregister`) on the live session, keeps the ALMemory subscribers of that
session, and hands the session over to be closed (`detach`) when the robot is
killed. Thread-safe: every read and write of its state holds the core's lock.

libqi (3.1.5) announces a service to the directory (`serviceReady`, so clients see
it listed and get `serviceRegistered`) before its object is bound to the server's
sockets: `registerService` only queues that binding on the server's strand. A call
that overtakes it is answered "The call request could not be handled.". So `open`
and `register` return only once a probe session has made a round trip through that
strand and looked the service up (`_await_callable`): whatever a caller does next
can call it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from hardware.naoqi.qilog import retire
from hardware.naoqi_emulator.core import EmulatorCore
from hardware.naoqi_emulator.services import SERVICES, MemorySubscriber, Service

log = logging.getLogger(__name__)

CALLABLE_WITHIN_S = 10.0
"""How long `open` and `register` wait for a new service to answer calls (then RuntimeError)."""


@dataclass(frozen=True)
class Detached:
    """A session taken out of the directory, still to be closed."""

    session: Any
    service_ids: tuple[int, ...]
    services: tuple[Service, ...]

    def close(self) -> None:
        """Close the session (clients see `disconnected`), then drop its services."""
        self.session.close()
        # Unregistering (after the close, so clients see an abrupt loss) makes libqi
        # drop its references to the Python service objects now, not from one of
        # its threads while the interpreter exits (which aborts the process).
        for service_id in self.service_ids:
            try:
                self.session.unregisterService(service_id)
            except RuntimeError:
                log.debug("service %s already unregistered", service_id)
        retire((self.session, list(self.services)))


class ServiceDirectory:
    """The session the emulated robot serves on, its services and memory subscribers."""

    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self._session: Any = None
        self._url: str | None = None
        self._service_ids: dict[str, int] = {}
        self._services: list[Service] = []
        self._subscribers: dict[str, MemorySubscriber] = {}

    @property
    def session(self) -> Any:
        """The live `qi.Session`, None while not serving."""
        with self.core.lock:
            return self._session

    def open(self, listen: str, omit: Iterable[str] = ()) -> str:
        """Serve every service but `omit` on `listen`; the URL clients connect to.

        Raises:
            OSError: libqi cannot listen on `listen`.
        """
        omitted = frozenset(omit)
        session = self.core.qi.Session()
        try:
            session.listenStandalone(listen)
        except RuntimeError as exc:
            raise OSError(f"cannot serve NAOqi on {listen}: {exc}") from exc
        # ALMemory last: a client that waits for it (as the backend does) then meets the
        # whole directory, so a test's timing does not depend on the registration order;
        # `omit` and `register` reproduce a robot that loads a module late.
        classes = sorted(
            (cls for cls in SERVICES if cls.NAME not in omitted), key=lambda c: c.NAME == "ALMemory"
        )
        services = [cls(self.core) for cls in classes]
        ids = {svc.NAME: session.registerService(svc.NAME, svc) for svc in services}
        endpoints = [e for e in session.endpoints() if e.startswith("tcp://")]
        loopback = [e for e in endpoints if e.startswith("tcp://127.")]
        url = (loopback or endpoints)[0]
        with self.core.lock:
            self._session = session
            self._url = url
            self._services = services
            self._service_ids = ids
            self._subscribers = {}
        self._await_callable(url, "ALMemory")  # registered last: every binding is done
        return url

    def detach(self) -> Detached | None:
        """Stop serving: the session (None if there was none), for the caller to close."""
        with self.core.lock:
            session, ids, services = self._session, self._service_ids, self._services
            self._session, self._service_ids = None, {}
        if session is None:
            return None
        return Detached(session, tuple(ids.values()), tuple(services))

    def register(self, service: str) -> None:
        """Serve one more service (one left out or unregistered) on the live session.

        Raises:
            ValueError: `service` is not one the emulator has, or is already served,
                or the emulator is not serving.
        """
        classes = [cls for cls in SERVICES if service == cls.NAME]
        with self.core.lock:
            session = self._session
            if not classes or session is None or service in self._service_ids:
                raise ValueError(f"cannot register {service!r}: unknown, served, or not running")
        instance = classes[0](self.core)
        service_id = session.registerService(service, instance)
        with self.core.lock:
            self._service_ids[service] = service_id
            self._services.append(instance)
            url = self._url
        if url is not None:
            self._await_callable(url, service)

    def _await_callable(self, url: str, service: str) -> None:
        """Return once `service` answers calls on every client socket (module docstring).

        A probe session connects (its socket and its authentication are handled on the
        server's strand, after the bindings `registerService` queued there) and looks
        `service` up (a call to the service object itself). The lookup is repeated
        until it succeeds, for at most `CALLABLE_WITHIN_S`; with the strand's order it
        succeeds at once.

        Raises:
            RuntimeError: the service did not answer within `CALLABLE_WITHIN_S`.
        """
        deadline = time.monotonic() + CALLABLE_WITHIN_S
        probe = self.core.qi.Session()
        try:
            probe.connect(url, _async=True).value(round(CALLABLE_WITHIN_S * 1000))
            while True:
                left_ms = max(1, round((deadline - time.monotonic()) * 1000))
                try:
                    probe.service(service, _async=True).value(left_ms)
                    return
                except RuntimeError:
                    if time.monotonic() >= deadline:
                        raise
                    time.sleep(0.005)
        finally:
            try:
                probe.close()
            except RuntimeError:
                log.debug("closing the probe session", exc_info=True)
            retire(probe)

    def unregister(self, service: str) -> None:
        """Remove one service from the directory.

        Raises:
            KeyError: `service` is not served.
        """
        with self.core.lock:
            service_id = self._service_ids.pop(service)
            session = self._session
        session.unregisterService(service_id)

    def subscriber(self, key: str) -> MemorySubscriber:
        """The one `ALMemory.subscriber(key)` object of this session."""
        with self.core.lock:
            sub = self._subscribers.get(key)
            if sub is None:
                sub = self._subscribers[key] = MemorySubscriber()
            return sub

    def signal(self, key: str, value: Any) -> None:
        """Signal `key`'s subscriber, if the session serves and someone subscribed."""
        with self.core.lock:
            sub = self._subscribers.get(key) if self._session is not None else None
        if sub is not None:
            sub.signal(value)
