"""One live link to NAOqi: a bare `qi.Session` that survives the robot going away.

libqi never reconnects a session, never notices a robot that hangs without
closing its socket, and silently stops delivering ALMemory events when the
subscriber proxy is garbage-collected. This manager owns those problems:

- connect with a timeout (every remote call is async with `value(ms)`);
- `session.disconnected` marks the link lost at once; a supervisor thread then
  retries with exponential backoff, each time in a *new* session, fetches the
  services again and re-subscribes every ALMemory subscriber;
- a heartbeat (`ALMemory.ping`) catches a robot that stops answering;
- subscriber proxies stay referenced for as long as the subscription lives;
- a service lookup waits (within its timeout) for a service the directory lists
  but whose object is not bound yet (`_lookup`): libqi announces a service before
  its server can take calls for it, so a client that looks up a service as soon
  as `serviceRegistered` fires is otherwise told "The call request could not be
  handled." (NAOqi loading a module late, or the emulator's `register`).

It never uses `qi.Application`, a per-process singleton that cannot reconnect.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hardware.errors import RobotError, RobotNotConnected, RobotServiceMissing, RobotTimeout
from hardware.naoqi.auth import UserTokenAuthenticatorFactory
from hardware.naoqi.config import NaoqiConfig
from hardware.naoqi.qilog import import_qi, retire

log = logging.getLogger(__name__)

StateListener = Callable[[bool, str], None]
SessionHook = Callable[[Any], None]
EventCallback = Callable[[Any], None]

HEARTBEAT_SERVICE = "ALMemory"
REQUIRED_SERVICES: tuple[str, ...] = ("ALMemory",)
LINK_LOST: tuple[str, ...] = ("not connected", "disconnected", "session closed")
"""What libqi's errors say when a call failed because its session went away."""
NOT_BOUND = "the call request could not be handled"
"""What libqi answers a call to a service whose object its server has not bound (yet)."""
LOOKUP_RETRY_S = 0.01
"""How long `_lookup` waits before asking again for a service that is not bound yet."""


@dataclass
class Subscription:
    """An ALMemory key watched across reconnects; `proxy` is kept to keep delivery alive."""

    key: str
    callback: EventCallback
    proxy: Any = None
    link: int | None = None
    active: bool = True


@dataclass
class _Link:
    session: Any
    generation: int
    services: frozenset[str]
    proxies: dict[str, Any] = field(default_factory=dict)
    ready: bool = False


def _ms(seconds: float) -> int:
    return max(1, round(seconds * 1000))


def _wait(future: Any, seconds: float, what: str) -> Any:
    """Resolve a qi future within `seconds`, mapping qi's errors onto typed ones."""
    try:
        return future.value(_ms(seconds))
    except RuntimeError as exc:
        text = str(exc)
        if "timeout" in text.lower() and future.isRunning():
            raise RobotTimeout(f"{what}: no answer within {seconds:g} s") from exc
        if any(sign in text.lower() for sign in LINK_LOST):
            raise RobotNotConnected(f"{what}: the connection to the robot is lost") from exc
        raise RobotError(f"{what} failed: {text.splitlines()[0] if text else exc!r}") from exc


def _lookup(session: Any, service: str, seconds: float) -> Any:
    """The proxy of `service`, a listed service, waiting at most `seconds` for it to be bound.

    libqi (3.1.5) lists a service and signals `serviceRegistered` before its server
    has bound the service's object to its sockets; a lookup in between is refused
    with `NOT_BOUND`. That answer is only repeated while the deadline lasts; every
    other failure is raised at once.

    Raises:
        RobotTimeout: no answer within `seconds`.
        RobotNotConnected: the session went away.
        RobotError: the lookup failed (still `NOT_BOUND` at the deadline included).
    """
    deadline = time.monotonic() + seconds
    what = f"looking up {service}"
    while True:
        left = max(0.01, deadline - time.monotonic())
        try:
            return _wait(session.service(service, _async=True), left, what)
        except (RobotTimeout, RobotNotConnected):
            raise
        except RobotError as exc:
            if NOT_BOUND not in str(exc).lower() or time.monotonic() + LOOKUP_RETRY_S >= deadline:
                raise
            log.debug("%s: not bound yet, asking again", what)
        time.sleep(LOOKUP_RETRY_S)


class Connection:
    """The session, its service proxies and ALMemory subscriptions, kept alive."""

    def __init__(self, config: NaoqiConfig) -> None:
        self.config = config
        self._qi = import_qi(config.qi_log_level)
        self._lock = threading.RLock()
        self._wake = threading.Condition(self._lock)
        self._link: _Link | None = None
        self._generation = 0
        self._subs: list[Subscription] = []
        self._state_listeners: list[StateListener] = []
        self._session_hooks: list[SessionHook] = []
        self._service_listeners: list[Callable[[frozenset[str]], None]] = []
        self._closing = False
        self._supervisor: threading.Thread | None = None
        self.authenticator: UserTokenAuthenticatorFactory | None = None
        self.reconnects = 0
        self.last_lost_at: float | None = None
        self.last_connected_at: float | None = None

    # -- observers ---------------------------------------------------------

    def on_state(self, listener: StateListener) -> None:
        """`listener(connected, reason)` after every loss and every reconnection."""
        self._state_listeners.append(listener)

    def on_session(self, hook: SessionHook) -> None:
        """`hook(session)` on every new session, before it is reported connected."""
        self._session_hooks.append(hook)

    def on_services(self, listener: Callable[[frozenset[str]], None]) -> None:
        """`listener(names)` whenever a service appears or disappears mid-session."""
        self._service_listeners.append(listener)

    # -- lifecycle ---------------------------------------------------------

    @property
    def is_connected(self) -> bool:
        """True once a session is up and prepared (hooks run, subscriptions attached)."""
        with self._lock:
            return self._link is not None and self._link.ready

    @property
    def session(self) -> Any:
        """The current qi session.

        Raises:
            RobotNotConnected: there is no session now.
        """
        with self._lock:
            if self._link is None:
                raise RobotNotConnected(f"not connected to NAOqi at {self.config.url}")
            return self._link.session

    def connect(self, timeout_s: float | None = None) -> None:
        """Open the first session or raise a typed error saying what to check."""
        timeout = self.config.connect_timeout_s if timeout_s is None else timeout_s
        with self._lock:
            if self._link is not None:
                return
            self._closing = False
        try:
            link = self._open(timeout)
        except RobotError as exc:
            hint = (
                "is the robot on and reachable, and is the URL right "
                "(tcp://IP:9559 for NAOqi 2.5, tcps://IP:9503 with user/token for 2.9)?"
            )
            raise type(exc)(f"cannot connect to NAOqi at {self.config.url}: {exc}; {hint}") from exc
        try:
            self._install(link)
        except RuntimeError as exc:
            raise RobotNotConnected(
                f"NAOqi at {self.config.url} went away while connecting: {exc}"
            ) from exc
        self._supervisor = threading.Thread(
            target=self._supervise, name="naoqi-supervisor", daemon=True
        )
        self._supervisor.start()

    def close(self) -> None:
        with self._lock:
            self._closing = True
            link, self._link = self._link, None
            for sub in self._subs:
                sub.proxy = None
            self._wake.notify_all()
        if self._supervisor is not None and self._supervisor is not threading.current_thread():
            self._supervisor.join(timeout=self.config.connect_timeout_s + 1.0)
        self._supervisor = None
        if link is not None:
            self._close_session(link.session)

    # -- calls -------------------------------------------------------------

    def has(self, service: str) -> bool:
        with self._lock:
            return self._link is not None and service in self._link.services

    def services(self) -> frozenset[str]:
        with self._lock:
            return self._link.services if self._link is not None else frozenset()

    def proxy(self, service: str) -> Any:
        """The proxy of `service` in the current session, fetched once per session.

        Raises:
            RobotNotConnected: there is no session now.
            RobotServiceMissing: the robot offers no such service.
        """
        with self._lock:
            link = self._link
            if link is None:
                raise RobotNotConnected(f"not connected to NAOqi at {self.config.url}")
            cached = link.proxies.get(service)
        if cached is not None:
            return cached
        if service not in link.services:
            raise RobotServiceMissing(f"this robot offers no {service} service")
        proxy = _lookup(link.session, service, self.config.call_timeout_s)
        with self._lock:
            link.proxies[service] = proxy
        return proxy

    def call(self, service: str, method: str, *args: Any, timeout_s: float | None = None) -> Any:
        """Call `service.method(*args)` and wait at most `timeout_s` (call_timeout_s).

        A call still waiting when the link is lost (NAOqi killed, restarted or
        hung under it: its future then times out, or fails as its session is
        closed) raises `RobotNotConnected`, not `RobotTimeout` or `RobotError`:
        the caller waits for the link as for any other loss instead of treating
        it as a failing robot.

        Raises:
            RobotNotConnected: the link is down, or was lost during the call.
            RobotTimeout: the robot, still connected, did not answer in time.
            RobotError: the call failed on the robot.
        """
        before = self._generation_now()
        try:
            return _wait(
                self.call_async(service, method, *args),
                self.config.call_timeout_s if timeout_s is None else timeout_s,
                f"{service}.{method}",
            )
        except (RobotNotConnected, RobotServiceMissing):
            raise
        except RobotError as exc:
            if self._generation_now() != before:
                raise RobotNotConnected(
                    f"{service}.{method}: the link to the robot was lost during the call ({exc})"
                ) from exc
            raise

    def _generation_now(self) -> int | None:
        with self._lock:
            return None if self._link is None else self._link.generation

    def call_async(self, service: str, method: str, *args: Any) -> Any:
        """Start `service.method(*args)`; the qi future is the caller's to wait on.

        Raises:
            RobotNotConnected: the link is down.
            RobotServiceMissing: the service has no such method.
        """
        proxy = self.proxy(service)
        try:
            return getattr(proxy, method)(*args, _async=True)
        except AttributeError as exc:
            raise RobotServiceMissing(f"{service} has no method {method}") from exc
        except RuntimeError as exc:
            raise RobotNotConnected(f"{service}.{method}: {exc}") from exc

    # -- ALMemory subscriptions -------------------------------------------

    def subscribe(self, key: str, callback: EventCallback) -> Subscription:
        """Watch ALMemory `key` now and after every reconnection."""
        sub = Subscription(key, callback)
        with self._lock:
            self._subs.append(sub)
            link = self._link
        if link is not None:
            self._attach(link, sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            sub.active = False
            if sub in self._subs:
                self._subs.remove(sub)
            proxy, link_id = sub.proxy, sub.link
            sub.proxy = None
        if proxy is not None and link_id is not None:
            try:
                proxy.signal.disconnect(link_id)
            except RuntimeError:
                log.debug("subscriber of %s already gone", sub.key)

    def _attach(self, link: _Link, sub: Subscription) -> None:
        proxy = _wait(
            self.proxy(HEARTBEAT_SERVICE).subscriber(sub.key, _async=True),
            self.config.call_timeout_s,
            f"ALMemory.subscriber({sub.key!r})",
        )
        link_id = proxy.signal.connect(sub.callback)
        with self._lock:
            sub.proxy, sub.link = proxy, link_id

    # -- internals ---------------------------------------------------------

    def _open(self, timeout: float) -> _Link:
        """A new session, connected, with its service list and a live heartbeat."""
        deadline = time.monotonic() + timeout
        session = self._qi.Session()
        if self.config.user is not None and self.config.token is not None:
            self.authenticator = UserTokenAuthenticatorFactory(self.config.user, self.config.token)
            session.setClientAuthenticatorFactory(self.authenticator)
        try:
            try:
                future = session.connect(self.config.url, _async=True)
            except RuntimeError as exc:
                raise RobotNotConnected(str(exc)) from exc
            try:
                _wait(future, timeout, "connecting")
            except RobotTimeout:
                raise
            except RobotError as exc:
                raise RobotNotConnected(str(exc)) from exc
            left = max(0.01, deadline - time.monotonic())
            infos = _wait(session.services(_async=True), left, "listing services")
            names = frozenset(str(info["name"]) for info in infos)
            missing = [s for s in REQUIRED_SERVICES if s not in names]
            if missing:
                raise RobotServiceMissing(f"no {', '.join(missing)} service: is this NAOqi?")
            link = _Link(session, self._generation + 1, names)
            memory = _lookup(session, HEARTBEAT_SERVICE, max(0.01, deadline - time.monotonic()))
            link.proxies[HEARTBEAT_SERVICE] = memory
            _wait(
                memory.ping(_async=True), max(0.01, deadline - time.monotonic()), "first heartbeat"
            )
        except BaseException:
            self._close_session(session)
            raise
        return link

    def _install(self, link: _Link) -> None:
        """Make `link` current, prepare it, then mark it ready; undo all on failure.

        Subscriptions attach before the session hooks run, so an event raised while
        a hook catches up (who is already there?) is delivered, not lost between
        the hook's query and the subscription.
        """
        generation = link.generation
        session = link.session
        session.disconnected.connect(lambda reason: self._lost(generation, str(reason)))
        session.serviceUnregistered.connect(lambda _id, name: self._service(link, name, False))
        session.serviceRegistered.connect(lambda _id, name: self._service(link, name, True))
        with self._lock:
            self._generation = generation
            self._link = link
        try:
            with self._lock:
                subs = [s for s in self._subs if s.active]
            for sub in subs:
                self._attach(link, sub)
            for hook in list(self._session_hooks):
                hook(link.session)
        except BaseException:
            with self._lock:
                if self._link is link:
                    self._link = None
            self._close_session(link.session)
            raise
        with self._lock:
            link.ready = True
        self.last_connected_at = time.monotonic()

    def _service(self, link: _Link, name: str, present: bool) -> None:
        with self._lock:
            if present:
                link.services = link.services | {name}
            else:
                link.services = link.services - {name}
                link.proxies.pop(name, None)
            current = self._link is link and link.ready
            names = link.services
        if current and not present and name in REQUIRED_SERVICES:
            self._lost(link.generation, f"the robot's {name} service disappeared")
            return
        if current:
            log.info("service %s %s", name, "appeared" if present else "disappeared")
            for listener in list(self._service_listeners):
                listener(names)

    def _lost(self, generation: int, reason: str) -> None:
        with self._lock:
            link = self._link
            if link is None or link.generation != generation or self._closing:
                return
            if not link.ready:
                self._link = None
                self._wake.notify_all()
                return
            self._link = None
            for sub in self._subs:
                sub.proxy = None
            self._wake.notify_all()
        self.last_lost_at = time.monotonic()
        log.warning("lost NAOqi at %s: %s", self.config.url, reason)
        self._notify(False, reason)
        threading.Thread(
            target=self._close_session, args=(link.session,), name="naoqi-close", daemon=True
        ).start()

    def _notify(self, connected: bool, reason: str) -> None:
        for listener in list(self._state_listeners):
            try:
                listener(connected, reason)
            except Exception:
                log.exception("connection listener failed")

    def _close_session(self, session: Any) -> None:
        try:
            session.close()
        except RuntimeError:
            log.debug("closing a broken session", exc_info=True)
        retire(session)

    def _heartbeat(self) -> None:
        with self._lock:
            link = self._link
        if link is None:
            return
        memory = link.proxies.get(HEARTBEAT_SERVICE)
        if memory is None:
            self._lost(link.generation, f"no {HEARTBEAT_SERVICE} to check the robot with")
            return
        try:
            _wait(
                memory.ping(_async=True),
                self.config.heartbeat_timeout_s,
                "heartbeat",
            )
        except RobotError as exc:
            self._lost(link.generation, f"robot stopped answering ({exc})")
        except RuntimeError as exc:
            self._lost(link.generation, f"heartbeat failed ({exc})")

    def _supervise(self) -> None:
        backoff = self.config.reconnect_initial_s
        while True:
            with self._lock:
                if self._closing:
                    return
                connected = self._link is not None
                if connected:
                    self._wake.wait(self.config.heartbeat_s)
                    if self._closing:
                        return
                    connected = self._link is not None
            if connected:
                backoff = self.config.reconnect_initial_s
                self._heartbeat()
                continue
            try:
                link = self._open(self.config.connect_timeout_s)
            except (RobotError, RuntimeError) as exc:
                log.debug("reconnect to %s failed: %s", self.config.url, exc)
                with self._lock:
                    if self._closing:
                        return
                    self._wake.wait(backoff)
                backoff = min(backoff * 2.0, self.config.reconnect_max_s)
                continue
            with self._lock:
                if self._closing:
                    self._close_session(link.session)
                    return
            try:
                self._install(link)
            except (RobotError, RuntimeError) as exc:
                log.debug("preparing the new session failed: %s", exc)
                continue
            self.reconnects += 1
            log.warning("reconnected to NAOqi at %s", self.config.url)
            self._notify(True, "reconnected")
