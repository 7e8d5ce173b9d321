"""What the robot has perceived, as the tree sees it: drained events, on the tick thread.

The runtime drains the bus once per tick and feeds the events here; leaves read
this object from the blackboard key `PERCEPTION_KEY`. Events get a sequence
number, so a leaf remembers `mark()` when it starts and later asks for what came
`since(mark, ...)` without consuming anything another leaf needs.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from typing import TypeVar

from pepper_app.core.events import (
    ConnectionChanged,
    PerceptionChanged,
    PersonArrived,
    PersonLeft,
    RobotEvent,
)

PERCEPTION_KEY = "/perception"

E = TypeVar("E")


class Perception:
    """People present, link state and a bounded log of recent events."""

    def __init__(self, *, connected: bool = True, capacity: int = 50_000) -> None:
        self._log: deque[tuple[int, RobotEvent]] = deque(maxlen=capacity)
        self._seq = 0
        self._last_of: dict[type, int] = {}
        self.connected = connected
        self.present: dict[str, float] = {}
        self.engaged: str | None = None
        self.link_losses = 0
        """How many times the link went down: a drop and its reconnection can
        arrive in one tick's events, leaving `connected` True, yet the running
        turn's speech or listening was cut."""
        self.connected_at: float | None = None
        """When the link last came up (event time): a person unseen since before
        it counts as unseen only from then (a restarted robot re-detects people)."""
        self.perceiving = True
        """Whether the robot's people perception reports: False from a
        `PerceptionChanged(running=False)` (a robot whose perception is still
        starting) to the next `PerceptionChanged(running=True)`. Nobody being
        perceived means nobody is there only while this is True."""
        self.perceiving_at: float | None = None
        """When people perception last started reporting (event time): a person
        unseen since before it counts as unseen only from then."""
        self.paused_by: dict[str, float] = {}
        """The links beside the robot's whose loss pauses the conversation (a
        required bus peer), each with the session time it was lost: the runtime
        (`pepper_app.session.linkwatch`) writes it each tick, the `LinksUp` guard holds
        the tree while it is not empty."""
        self.link_gone: str | None = None
        """The link that stayed away past its limit: the session is ending, and
        the `LinksUp` guards fail so that the tree closes with its farewell."""

    @property
    def seq(self) -> int:
        """How many events were seen so far."""
        return self._seq

    def mark(self) -> int:
        return self._seq

    @property
    def person_present(self) -> bool:
        """Whether the engaged person (the first to arrive) is still in range."""
        return self.engaged is not None and self.engaged in self.present

    def update(self, events: Iterable[RobotEvent]) -> int:
        """Take one tick's events (oldest first); returns how many were new."""
        count = 0
        for event in events:
            self._seq += 1
            count += 1
            self._log.append((self._seq, event))
            self._last_of[type(event)] = self._seq
            if isinstance(event, PersonArrived):
                self.present[event.person_id] = event.distance_m
                if self.engaged is None or self.engaged not in self.present:
                    self.engaged = event.person_id
            elif isinstance(event, PersonLeft):
                self.present.pop(event.person_id, None)
            elif isinstance(event, ConnectionChanged):
                self.connected = event.connected
                if event.connected:
                    self.connected_at = event.t
                else:
                    self.link_losses += 1
            elif isinstance(event, PerceptionChanged):
                self.perceiving = event.running
                if event.running:
                    self.perceiving_at = event.t
        return count

    def since(self, mark: int, kind: type[E]) -> list[E]:
        """Events of `kind` that arrived after `mark`, oldest first.

        Leaves ask every tick while they wait (for SpeechDone, Heard): when the
        newest event of exactly that type is not newer than `mark`, the answer
        is known without walking the log past the many observations.
        """
        last = self._last_of.get(kind)
        if last is not None and last <= mark:
            return []
        found: list[E] = []
        for seq, event in reversed(self._log):
            if seq <= mark:
                break
            if isinstance(event, kind):
                found.append(event)
        found.reverse()
        return found
