"""The zenoh bus that carries robot events between the backend, perception and the tree.

Every event goes to `pepper/<robot_id>/events/<EventTypeName>`, encoded by
`pepper_app.transport.codec`. A subscriber on `pepper/<robot_id>/events/*` decodes what
other sessions send and appends it to a queue; it never touches the
blackboard, because zenoh calls it on its own threads. The runtime calls
`drain()` on the tick thread. A malformed or unknown payload is logged, counted
in `dropped` and skipped: one bad sender can never break a tick.

An event published on this bus is queued for this bus's own `drain()` at once,
in publish order, and sent to remote sessions only (zenoh's local loop-back
would hand it back a few microseconds later, on another thread, re-decoded):
the backend and the tick loop of one process stay in lock step, which a
virtual-clock run needs to be deterministic.

Defaults are loopback-only with multicast scouting off (zenoh's own defaults
listen on every interface and scout the LAN). A second process joins by
connecting to `Bus.endpoints()` of the first.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from dataclasses import dataclass
from types import TracebackType
from typing import Literal

import zenoh

from pepper_app.core.errors import ConfigError, PepperAppError
from pepper_app.core.events import EVENT_TYPES, RobotEvent
from pepper_app.core.tables import check_range
from pepper_app.transport.codec import CodecError, decode, encode
from pepper_app.transport.zenoh_config import DEFAULT_PORT, PROTOCOLS, zenoh_config

log = logging.getLogger(__name__)


class BusError(PepperAppError):
    """The bus could not open, or was used after `close()`."""


@dataclass(frozen=True)
class BusConfig:
    """The `[bus]` table: zenoh endpoints and mode.

    `listen` "tcp/127.0.0.1:0" binds a free loopback port (read it back with
    `Bus.endpoints()`); `connect` lists the endpoints of other buses to join.
    `require_peers` is how many other buses of this robot a session needs
    (a perception node, a bridge to the robot; 0: none); while fewer are on the
    bus the conversation pauses, and after `peer_wait_s` wall-clock seconds of
    that the session ends as "bus peer lost" (`pepper_app.session.linkwatch`).
    """

    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    connect: tuple[str, ...] = ()
    mode: Literal["peer", "client"] = "peer"
    multicast_scouting: bool = False
    require_peers: int = 0
    peer_wait_s: float = 30.0

    def validate(self) -> None:
        check_range("[bus]", "require_peers", self.require_peers, 0, 64)
        check_range("[bus]", "peer_wait_s", self.peer_wait_s, 0.0, 86_400.0)
        for field in ("listen", "connect"):
            for i, endpoint in enumerate(getattr(self, field)):
                protocol, sep, address = endpoint.partition("/")
                if not sep or protocol not in PROTOCOLS or not address:
                    raise ConfigError(
                        "[bus]",
                        f"{field}[{i}]",
                        endpoint,
                        f"a zenoh endpoint PROTOCOL/ADDRESS with PROTOCOL in {PROTOCOLS}"
                        f" (e.g. 'tcp/127.0.0.1:{DEFAULT_PORT}')",
                    )
        if self.mode == "client" and not self.connect:
            raise ConfigError(
                "[bus]", "connect", self.connect, "at least one endpoint in client mode"
            )

    def to_zenoh(self) -> zenoh.Config:
        """The zenoh config (`pepper_app.transport.zenoh_config`): no default leaks in."""
        return zenoh_config(
            mode=self.mode,
            listen=self.listen,
            connect=self.connect,
            multicast_scouting=self.multicast_scouting,
            # Events are small; zenoh's shared-memory transport keeps one /dev/shm file
            # descriptor open per closed session, which an all-day process runs out of.
            shared_memory=False,
        )


def event_key(robot_id: str, event_type: str) -> str:
    """The zenoh key expression one event type travels on."""
    return f"pepper/{robot_id}/events/{event_type}"


class Bus:
    """One zenoh session publishing and receiving the events of one robot.

    Thread-safety: `publish` may be called from any thread; `drain` is meant for
    the tick thread only (it is safe elsewhere, but then the blackboard rule is
    broken). `dropped` is updated under a lock by zenoh's threads.
    """

    def __init__(self, config: BusConfig, robot_id: str) -> None:
        if not robot_id or any(c in robot_id for c in "/*$?#"):
            raise ConfigError(
                "[robot]", "robot_id", robot_id, "a non-empty id without '/', '*', '$', '?', '#'"
            )
        config.validate()
        self.config = config
        self.robot_id = robot_id
        # A C-level FIFO: zenoh's threads put, drain() gets; a blocked get wakes on
        # a put without the Python-level Condition round trip (the bus's latency).
        self._queue: queue.SimpleQueue[RobotEvent] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._dropped = 0
        self._closed = False
        try:
            self._session = zenoh.open(config.to_zenoh())
        except zenoh.ZError as exc:
            raise BusError(
                f"cannot open the zenoh session (listen={list(config.listen)}, "
                f"connect={list(config.connect)}): {exc}"
            ) from exc
        self._topics = {event_key(robot_id, name): cls for name, cls in EVENT_TYPES.items()}
        self._publishers: dict[type, zenoh.Publisher] = {
            cls: self._session.declare_publisher(
                event_key(robot_id, name), allowed_destination=zenoh.Locality.REMOTE
            )
            for name, cls in EVENT_TYPES.items()
        }
        self._subscriber = self._session.declare_subscriber(
            f"pepper/{robot_id}/events/*", self._on_sample, allowed_origin=zenoh.Locality.REMOTE
        )
        self.zid = str(self._session.info.zid())
        self._peer_zids: set[str] = set()
        self._peer_watch = self._session.liveliness().declare_subscriber(
            f"pepper/{robot_id}/buses/*", self._on_peer_token, history=True
        )
        self._token = self._session.liveliness().declare_token(
            f"pepper/{robot_id}/buses/{self.zid}"
        )

    @property
    def dropped(self) -> int:
        """How many received payloads were malformed or of an unknown type."""
        with self._lock:
            return self._dropped

    def publish(self, event: RobotEvent) -> None:
        """Encode `event` and put it on its typed key (CodecError if not an event)."""
        if self._closed:
            raise BusError("publish() on a closed bus")
        payload = encode(event)
        self._publishers[type(event)].put(payload)
        self._queue.put(event)

    def drain(self, min_events: int = 0, timeout_s: float = 1.0) -> list[RobotEvent]:
        """Every event published here or received since the last call, in arrival order.

        Remote events arrive asynchronously: a caller that knows how many are in
        flight (a test, a lock-stepped remote producer) passes `min_events` to
        wait up to `timeout_s` for them.
        """
        pending = self._queue
        events: list[RobotEvent] = []
        while not pending.empty():
            events.append(pending.get_nowait())
        if len(events) < min_events:
            deadline = time.monotonic() + timeout_s
            while len(events) < min_events:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                try:
                    events.append(pending.get(timeout=remaining))
                except queue.Empty:
                    break
            while not pending.empty():
                events.append(pending.get_nowait())
        return events

    def endpoints(self) -> tuple[str, ...]:
        """The endpoints this session actually listens on (ports resolved).

        Raises:
            BusError: the bus is closed.
        """
        if self._closed:
            raise BusError("endpoints() on a closed bus")
        for reply in self._session.get(f"@/{self.zid}/{self.config.mode}"):
            if reply.ok is not None:
                info = json.loads(reply.ok.payload.to_bytes())
                return tuple(str(locator) for locator in info.get("locators", ()))
        return ()

    def peers(self) -> tuple[str, ...]:
        """The zenoh ids of the peers this session is connected to right now.

        Raises:
            BusError: the bus is closed.
        """
        if self._closed:
            raise BusError("peers() on a closed bus")
        return tuple(str(zid) for zid in self._session.info.peers_zid())

    def live_peers(self) -> tuple[str, ...]:
        """The zenoh ids of the other buses of this robot that are ready to receive.

        Raises:
            BusError: the bus is closed.
        """
        if self._closed:
            raise BusError("live_peers() on a closed bus")
        found = []
        for reply in self._session.liveliness().get(f"pepper/{self.robot_id}/buses/*", timeout=1.0):
            if reply.ok is not None:
                zid = str(reply.ok.key_expr).rsplit("/", 1)[-1]
                if zid != self.zid:
                    found.append(zid)
        return tuple(sorted(found))

    def peer_count(self) -> int:
        """How many other buses of this robot are on the bus now (their tokens are alive).

        Kept by a liveliness subscriber, so it costs a lock, not a query: the
        runtime reads it every tick. A peer that closes, or whose process dies
        (its OS closes the socket), is gone at once; one cut off silently, within
        zenoh's lease.
        """
        with self._lock:
            return len(self._peer_zids)

    def _on_peer_token(self, sample: zenoh.Sample) -> None:
        # On a zenoh thread: only the set changes, under the lock.
        zid = str(sample.key_expr).rsplit("/", 1)[-1]
        if zid == self.zid:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._peer_zids.add(zid)
            else:
                self._peer_zids.discard(zid)

    def wait_for_peers(self, count: int = 1, timeout_s: float = 5.0) -> bool:
        """Wait until `count` other buses of this robot can receive what we publish.

        zenoh drops a publication that no known subscriber matches, and a new
        peer's subscription reaches us a little after the connection itself. Each
        bus declares a liveliness token after its subscriber, on the same link, so
        once the token is seen its subscription is known: a producer that must
        not lose its first events waits here first.
        """
        deadline = time.monotonic() + timeout_s
        while len(self.live_peers()) < count:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Runs on a zenoh thread; an exception here would only be printed by zenoh.
        key = str(sample.key_expr)
        try:
            event = decode(sample.payload.to_bytes())
            if type(event) is not self._topics.get(key):
                expected = key.rsplit("/", 1)[-1]
                raise CodecError(
                    f"payload type {type(event).__name__!r} on the key of {expected!r}"
                    if expected in EVENT_TYPES
                    else f"unknown event topic {expected!r}"
                )
        except CodecError as exc:
            self._drop(key, str(exc))
            return
        except Exception as exc:
            self._drop(key, f"{type(exc).__name__}: {exc}")
            return
        self._queue.put(event)

    def _drop(self, key: str, reason: str) -> None:
        with self._lock:
            self._dropped += 1
            count = self._dropped
        log.warning("bus: dropped a payload on %s (%d dropped so far): %s", key, count, reason)

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for publisher in self._publishers.values():
            publisher.undeclare()
        self._publishers.clear()
        self._token.undeclare()
        self._peer_watch.undeclare()
        self._subscriber.undeclare()
        self._session.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"Bus(robot_id={self.robot_id!r}, mode={self.config.mode!r}, {state})"
