"""The `Robot` interface every backend implements (one ABC for the whole family).

Calls that act on the robot are non-blocking where the robot is slow (speech,
listening): they start the action and its outcome arrives as an event from
`poll_events`, which the runtime drains once per tick on the tick thread.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import ClassVar, Literal, ParamSpec, TypeVar

from hardware.capabilities import Capabilities
from hardware.errors import RobotNotConnected
from hardware.world_snapshot import WorldSnapshot
from pepper_app.core.clock import Clock
from pepper_app.core.events import RobotEvent

BodyLanguage = Literal["contextual", "random", "disabled"]
Gesture = Literal["hey", "explain", "yes", "no", "enthusiastic", "calm", "think", "bow"]
GESTURES: tuple[str, ...] = ("hey", "explain", "yes", "no", "enthusiastic", "calm", "think", "bow")
LED_GROUPS: tuple[str, ...] = ("FaceLeds", "ChestLeds", "EarLeds")

P = ParamSpec("P")
R = TypeVar("R")


@dataclass(frozen=True)
class RobotConfig:
    """Fields every backend shares; each backend subclasses this with its own."""

    robot_id: str = "pepper"


def requires_connection(method: Callable[P, R]) -> Callable[P, R]:
    """Guard: raise `RobotNotConnected` instead of failing deep inside a backend."""

    @functools.wraps(method)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        robot = args[0]
        if not isinstance(robot, Robot) or not robot.is_connected:
            raise RobotNotConnected(f"{method.__name__}() needs a connected robot")
        return method(*args, **kwargs)

    return wrapper


class Robot(ABC):
    """A Pepper (real, emulated or simulated) as the behaviours see it.

    The runtime calls every method from the tick thread; a backend may produce
    events on its own threads, and `poll_events` hands them over. Every action
    needs a connection: called while the link is down it raises `RobotNotConnected`
    (the `requires_connection` guard); a robot that refuses or fails an action
    raises a `RobotError` subclass; arguments outside the documented ranges raise
    ValueError.

    Args:
        config: the backend's `RobotConfig` subclass.
        clock: the session clock that stamps events.
    """

    backend: ClassVar[str]

    def __init__(self, config: RobotConfig, clock: Clock) -> None:
        self.config = config
        self.clock = clock

    @property
    def robot_id(self) -> str:
        return self.config.robot_id

    @property
    @abstractmethod
    def capabilities(self) -> Capabilities:
        """What this backend offers; valid before `connect` and refined by it."""

    @property
    @abstractmethod
    def is_connected(self) -> bool: ...

    @abstractmethod
    def connect(self, timeout_s: float = 5.0) -> None:
        """Connect within `timeout_s` seconds; a no-op when already connected.

        Raises:
            RobotNotConnected: the robot cannot be reached.
            RobotTimeout: it did not answer in time.
        """

    @abstractmethod
    def disconnect(self) -> None:
        """Leave the robot safe (speech stopped, LEDs reset) and close the link."""

    @abstractmethod
    def say(
        self, text: str, *, animated: bool = True, body_language: BodyLanguage = "contextual"
    ) -> None:
        """Start speaking; a `SpeechDone` event follows."""

    @abstractmethod
    def is_speaking(self) -> bool: ...

    @abstractmethod
    def stop(self) -> None:
        """Stop speech and motion at once."""

    @abstractmethod
    def set_leds(
        self, group: str, rgb: tuple[float, float, float], duration_s: float = 0.3
    ) -> None:
        """Fade an LED group (one of `LED_GROUPS`) to an RGB colour in [0, 1].

        Raises:
            ValueError: an unknown group, or an intensity outside [0, 1].
        """

    @abstractmethod
    def go_to_posture(self, name: str, speed: float = 0.5) -> None: ...

    @abstractmethod
    def gesture(self, name: str) -> None:
        """Play a named gesture (one of `GESTURES`).

        Raises:
            ValueError: an unknown gesture.
        """

    @abstractmethod
    def show_tablet(self, url: str) -> None: ...

    @abstractmethod
    def hide_tablet(self) -> None: ...

    @abstractmethod
    def listen(self, vocabulary: Sequence[str] | None = None) -> None:
        """Start listening: a vocabulary for word spotting, or None for free speech.

        Results arrive as `Heard` events until `stop_listening`.
        """

    @abstractmethod
    def stop_listening(self) -> None: ...

    @abstractmethod
    def poll_events(self) -> list[RobotEvent]:
        """Return (and forget) the events produced since the last poll, oldest first."""

    def input_faults(self) -> dict[str, int]:
        """How much of the robot's input was malformed and left out, by kind, so far.

        The session summary copies it (`SessionSummary.input_faults`); the first
        of each kind is also said once as an `InputFault` event. A backend whose
        input cannot be malformed keeps this default: nothing to count.
        """
        return {}

    def world_snapshot(self) -> WorldSnapshot | None:
        """The room as the backend knows it (None where it knows none, e.g. a real robot)."""
        return None

    def __enter__(self) -> Robot:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.disconnect()
