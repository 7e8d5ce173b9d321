"""People and their affect, as Pepper perceives them, turned into typed events.

ALPeoplePerception raises `PeoplePerception/JustArrived` / `JustLeft` with a
person id; ALFaceCharacteristics keeps `.../ExpressionProperties` up to date once
asked to analyse a face; ALMood summarises the person in front; and
ALVoiceEmotionAnalysis raises `EmotionRecognized`. Payloads are converted by
`hardware.naoqi.payloads`. Calls to the robot never run inside a libqi
signal callback: callbacks only queue work for this tracker's thread.

A robot restarted under a running session serves its services before its
people perception reports anyone, and NAOqi raises no "perception ready"
event. So after a lost link the tracker says the perception stopped
(`PerceptionChanged(running=False)`), and says it runs again at the first sign
of it on a new session: someone in `getVisiblePeopleList`, or a `JustArrived` /
`JustLeft`; a robot that reports nobody for `start_max_s` after the session
came up counts as running from then (nobody is in view).
"""

from __future__ import annotations

import functools
import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from hardware.errors import RobotError
from hardware.naoqi import payloads as robot_affect
from hardware.naoqi.connection import Connection
from pepper_app.core.clock import Clock
from pepper_app.core.events import (
    PerceptionChanged,
    PersonArrived,
    PersonLeft,
    RobotAffect,
    RobotEvent,
)

log = logging.getLogger(__name__)

JUST_ARRIVED = "PeoplePerception/JustArrived"
JUST_LEFT = "PeoplePerception/JustLeft"
VOICE_EMOTION = "ALVoiceEmotionAnalysis/EmotionRecognized"
SUBSCRIBER = "PepperApp"
CATCH_UP_RETRY_S = 0.2
"""How soon a failed catch-up query is made again while the perception starts."""


def person_key(person_id: int, leaf: str) -> str:
    """The ALMemory key of one of a person's values, e.g. `person_key(3, "Valence")`."""
    return f"PeoplePerception/Person/{person_id}/{leaf}"


class PerceptionTracker:
    """Tracks who is present and polls their affect at `rate_hz`.

    After a lost link it reports the people perception stopped, then running
    again (see the module docstring), at most `start_max_s` after the next
    session came up (0: as soon as it came up).
    """

    def __init__(
        self,
        conn: Connection,
        clock: Clock,
        emit: Callable[[RobotEvent], None],
        rate_hz: float,
        start_max_s: float = 0.0,
    ) -> None:
        self._conn = conn
        self._clock = clock
        self._emit = emit
        self._period = 1.0 / rate_hz if rate_hz > 0 else None
        self._start_max_s = start_max_s
        self._starting = False
        """True from a lost link until the new session's perception reports."""
        self._start_deadline: float | None = None
        """Monotonic time the start-up wait ends (set once a session is up)."""
        self._caught_up = True
        """False from a lost link until the new session's visible people were queried."""
        self._catch_up_retry_at: float | None = None
        """Monotonic time a failed catch-up is queued again (while the perception starts)."""
        self._work: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._present: dict[int, None] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.malformed = 0

    @property
    def present(self) -> list[str]:
        with self._lock:
            return [str(p) for p in self._present]

    @property
    def starting(self) -> bool:
        """Whether the robot's people perception is not known to run since the last lost link."""
        with self._lock:
            return self._starting

    def subscribe(self) -> None:
        """Watch the perception keys (once: the connection keeps them across sessions)."""
        self._conn.subscribe(JUST_ARRIVED, self._just_arrived)
        self._conn.subscribe(JUST_LEFT, self._just_left)
        self._conn.subscribe(VOICE_EMOTION, lambda v: self._work.put(("voice", v)))
        self._conn.on_services(self._services_changed)

    def _services_changed(self, names: frozenset[str]) -> None:
        """A service came or went mid-session (libqi's thread: only queue work)."""
        if "ALPeoplePerception" in names:
            self._catch_up_later()

    def _catch_up_later(self) -> None:
        """Queue the new session's query of who is visible, unless it was made."""
        with self._lock:
            due = not self._caught_up
        if due:
            self._work.put(("catch_up", None))

    def _catch_up(self) -> None:
        """Who the robot sees now: people no longer visible left, visible ones arrived.

        Made once per session after a lost link: at `on_session` when the robot serves
        ALPeoplePerception, else when it appears, or when its first event arrives
        (queued before that event, so a person who left during the restart is seen
        gone even if the service appeared unnoticed while the session was set up).
        It counts as made once the query answered: after a failed one the next
        trigger (or `_retry_catch_up` while the perception is starting) makes it.

        Raises:
            RobotError: the query failed (nothing changed).
        """
        visible = {int(p) for p in self._conn.call("ALPeoplePerception", "getVisiblePeopleList")}
        with self._lock:
            self._caught_up = True
            self._catch_up_retry_at = None
            gone = [p for p in self._present if p not in visible]
        for person_id in gone:
            self._work.put(("gone", person_id))
        for person_id in sorted(visible):
            self._just_arrived(person_id, "people in view after the reconnection")

    def link_lost(self) -> None:
        """The link went down: the robot's people perception counts as stopped until it reports."""
        with self._lock:
            self._caught_up = False
            self._catch_up_retry_at = None
            if self._starting:
                self._start_deadline = None
                return
            self._starting, self._start_deadline = True, None
        self._emit(PerceptionChanged(self._clock.now(), False, "robot link lost"))

    def _reported(self, reason: str) -> None:
        """The robot's perception reported something: it runs (queued before what it reported)."""
        with self._lock:
            if not self._starting:
                return
            self._starting, self._start_deadline = False, None
        self._work.put(("running", (reason, self._clock.now())))

    def _just_left(self, value: Any) -> None:
        self._catch_up_later()
        self._reported("the robot reports people again")
        self._work.put(("left", value))

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="naoqi-perception", daemon=True)
        self._thread.start()

    def _just_arrived(self, value: Any, reason: str = "the robot reports people again") -> None:
        """Mark the person present at once (a Heard right after names them); details later."""
        try:
            person_id = int(value)
        except (TypeError, ValueError, OverflowError):
            log.warning("malformed %s payload dropped: %r", JUST_ARRIVED, value)
            return
        self._catch_up_later()
        self._reported(reason)
        with self._lock:
            if person_id in self._present:
                return
            self._present[person_id] = None
        self._work.put(("arrived", (person_id, self._clock.now())))

    def on_session(self) -> None:
        """Catch up on a new session: who is there, who left, voice emotion analysis.

        Arrivals raised before we subscribed are never repeated, so the visible
        people are queried; voice emotion analysis is subscribed again because its
        subscription does not survive a reconnection. After a lost link, someone
        visible shows that the people perception runs; else the start-up wait of
        at most `start_max_s` begins. A restarted robot serves its core services
        first and may register ALPeoplePerception only later in the same session:
        then the wait goes on and the visible people are queried when it appears
        (`subscribe` watches the service list for that).
        """
        if self._conn.has("ALPeoplePerception"):
            self._catch_up()
        if self._start_max_s <= 0:
            self._reported("no start-up wait")
        else:
            with self._lock:
                if self._starting:
                    self._start_deadline = time.monotonic() + self._start_max_s
            self._work.put(("wake", None))  # the thread's wait now ends by the deadline
        if self._conn.has("ALVoiceEmotionAnalysis"):
            self._conn.call("ALVoiceEmotionAnalysis", "subscribe", SUBSCRIBER)

    def stop(self) -> None:
        self._stop.set()
        self._work.put(("stop", None))
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._thread = None

    def _run(self) -> None:
        next_poll = None if self._period is None else time.monotonic() + self._period
        while not self._stop.is_set():
            now = time.monotonic()
            if next_poll is not None and now >= next_poll:
                self._poll()
                next_poll = now + (self._period or 0.0)
            self._check_start_up(now)
            self._retry_catch_up(now)
            timeout = self._wait_s(now, next_poll)
            try:
                kind, value = self._work.get(timeout=timeout)
            except queue.Empty:
                continue
            try:
                self._handle(kind, value)
            except RobotError as exc:
                log.info("perception %s dropped: %s", kind, exc)

    def _wait_s(self, now: float, next_poll: float | None) -> float | None:
        """How long the thread may wait for work: the next poll, start-up deadline or retry."""
        with self._lock:
            deadline, retry = self._start_deadline, self._catch_up_retry_at
        ends = [t for t in (next_poll, deadline, retry) if t is not None]
        return max(0.0, min(ends) - now) if ends else None

    def _check_start_up(self, now: float) -> None:
        """Past the start-up deadline on a live link, a robot that reported nobody perceives.

        Past it on a session that never became ready, the wait is dropped: the
        next session starts its own.
        """
        with self._lock:
            deadline = self._start_deadline
            due = self._starting and deadline is not None and now >= deadline
            if due:
                self._start_deadline = None
                due = self._conn.is_connected
                self._starting = not due
        if due:
            reason = f"no people report within {self._start_max_s:g} s"
            self._emit(PerceptionChanged(self._clock.now(), True, reason))

    def _retry_catch_up(self, now: float) -> None:
        """Queue the catch-up again once a failed one's retry time came (a live link only).

        A query that failed while the perception was starting decides how its start is
        reported (someone in view, or nobody within `start_max_s`), so it is made again
        every `CATCH_UP_RETRY_S` until it answers or the start-up ends; later, the next
        people event queues it.
        """
        with self._lock:
            retry = self._catch_up_retry_at
            due = retry is not None and now >= retry
            if due:
                self._catch_up_retry_at = None
                due = self._starting and not self._caught_up
        if due and self._conn.is_connected and self._conn.has("ALPeoplePerception"):
            self._work.put(("catch_up", None))

    def _handle(self, kind: str, value: Any) -> None:
        if kind == "catch_up":
            with self._lock:
                due = not self._caught_up
            if due:
                try:
                    self._catch_up()
                except RobotError:
                    with self._lock:
                        if self._starting and not self._caught_up:
                            self._catch_up_retry_at = time.monotonic() + CATCH_UP_RETRY_S
                    raise
        elif kind == "running":
            reason, t = value
            self._emit(PerceptionChanged(t, True, reason))
        elif kind == "arrived":
            self._arrived(*value)
        elif kind in ("left", "gone"):
            try:
                person_id = int(value)
            except (TypeError, ValueError, OverflowError):
                self.malformed += 1
                log.warning("malformed %s payload dropped: %r", JUST_LEFT, value)
                return
            with self._lock:
                known = self._present.pop(person_id, 0) is None
            if known:
                self._emit(PersonLeft(self._clock.now(), str(person_id)))
        elif kind == "voice":
            self._affect(functools.partial(robot_affect.from_voice_emotion, value))

    def _arrived(self, person_id: int, t: float) -> None:
        """Details of an arrival noticed at `t` (the event keeps that time)."""
        try:
            distance = float(
                self._conn.call("ALMemory", "getData", person_key(person_id, "Distance"))
            )
        except RobotError:
            distance = 1.0
        if self._conn.has("ALFaceCharacteristics"):
            self._conn.call("ALFaceCharacteristics", "analyzeFaceCharacteristics", person_id)
        self._emit(PersonArrived(t, str(person_id), distance))

    def _affect(self, convert: Callable[[], Any], person_id: str | None = None) -> None:
        try:
            affect = convert()
        except robot_affect.RobotAffectError as exc:
            self.malformed += 1
            log.warning("malformed NAOqi affect payload dropped: %s", exc)
            return
        who = person_id if person_id is not None else next(iter(self.present), "")
        self._emit(RobotAffect(self._clock.now(), who, affect))

    def _poll(self) -> None:
        if not self._conn.is_connected:
            return
        with self._lock:
            people = list(self._present)
        try:
            for person_id in people:
                if self._conn.has("ALFaceCharacteristics"):
                    props = self._conn.call(
                        "ALMemory", "getData", person_key(person_id, "ExpressionProperties")
                    )
                    self._affect(
                        functools.partial(robot_affect.from_expression_properties, props),
                        str(person_id),
                    )
            if people and self._conn.has("ALMood"):
                state = self._conn.call("ALMood", "currentPersonState")
                who = str(state.get("personId", people[0])) if isinstance(state, dict) else None
                self._affect(functools.partial(robot_affect.from_person_state, state), who)
        except RobotError as exc:
            log.info("affect poll skipped: %s", exc)
