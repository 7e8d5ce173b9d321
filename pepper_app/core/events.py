"""Typed events a backend produces; each is a frozen dataclass with a time `t`.

The bus codec serialises exactly the classes in `EVENT_TYPES` (by name), so a new
event type is added here and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass

from pepper_app.core.affect_types import Affect
from pepper_app.core.observations import BodyObservation, FaceObservation, VoiceObservation


@dataclass(frozen=True)
class PersonArrived:
    """Someone came into perception, `distance_m` from the robot."""

    t: float
    person_id: str
    distance_m: float


@dataclass(frozen=True)
class PersonLeft:
    """Someone the robot perceived is no longer there."""

    t: float
    person_id: str


@dataclass(frozen=True)
class Heard:
    """Recognised speech: the phrase and the recogniser's confidence in [0, 1].

    For free speech `engine` names the speech-to-text engine that heard it ("" for
    word spotting).
    """

    t: float
    text: str
    confidence: float
    person_id: str = ""
    engine: str = ""


@dataclass(frozen=True)
class HeardPartial:
    """The person is still speaking: the recogniser's hypothesis so far.

    The text is "" as speech starts. Listeners wait while these arrive; the final
    words come as `Heard`.
    """

    t: float
    text: str
    person_id: str = ""


@dataclass(frozen=True)
class SpeechDone:
    """The robot finished (or was stopped in) an utterance."""

    t: float
    text: str
    interrupted: bool = False


@dataclass(frozen=True)
class TabletInput:
    """A touch on the tablet page: a named control and its value."""

    t: float
    name: str
    value: str


@dataclass(frozen=True)
class SamRating:
    """A SAM self-report: valence and arousal on the 1..9 manikin scales."""

    t: float
    person_id: str
    valence: int
    arousal: int


@dataclass(frozen=True)
class RobotAffect:
    """An affect estimate the robot computed itself (ALMood, ALFaceCharacteristics...)."""

    t: float
    person_id: str
    affect: Affect


@dataclass(frozen=True)
class ConnectionChanged:
    """The robot link went up or down; `reason` says why it went down."""

    t: float
    connected: bool
    reason: str = ""


@dataclass(frozen=True)
class PerceptionChanged:
    """The robot's people perception stopped or started reporting; `reason` says why.

    A robot (re)started under a running session serves its services before its
    people perception reports anyone: a backend that knows this sends
    `running=False` when such a link comes up and `running=True` once the robot
    reports people again, or once its own bound on the start-up has passed
    (`hardware.naoqi.config.NaoqiConfig.perception_start_max_s`). Until then
    someone unseen is not known to have left: the `PersonPresent` guard holds,
    and its grace counts from the start. A backend that never sends this event
    perceives whenever its link is up.
    """

    t: float
    running: bool
    reason: str = ""


@dataclass(frozen=True)
class InputFault:
    """Some of the robot's input is malformed and left out: said once, counted on.

    A backend sends one per `source` and `fault` in a session, at the first
    malformed item (`detail` describes it); how many there were in all is in
    `hardware.robot.Robot.input_faults`, which the session summary copies. A
    source whose every item is malformed ends the session with a RobotError
    instead.
    """

    t: float
    source: str
    fault: str
    detail: str = ""


RobotEvent = (
    PersonArrived
    | PersonLeft
    | Heard
    | HeardPartial
    | SpeechDone
    | TabletInput
    | SamRating
    | RobotAffect
    | ConnectionChanged
    | PerceptionChanged
    | InputFault
    | FaceObservation
    | BodyObservation
    | VoiceObservation
)

EVENT_TYPES: dict[str, type] = {
    cls.__name__: cls
    for cls in (
        PersonArrived,
        PersonLeft,
        Heard,
        HeardPartial,
        SpeechDone,
        TabletInput,
        SamRating,
        RobotAffect,
        ConnectionChanged,
        PerceptionChanged,
        InputFault,
        FaceObservation,
        BodyObservation,
        VoiceObservation,
    )
}
