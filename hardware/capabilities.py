"""What a backend can do, known without a connection (and refined on connect)."""

from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class Capabilities:
    """One flag per feature a leaf may rely on; True means the backend offers it.

    Leaves check a flag before using the feature (e.g. no tablet: skip the form)
    instead of catching the error a missing service would raise.
    """

    speech: bool = True
    animated_speech: bool = True
    speech_recognition: bool = True
    free_speech: bool = False
    leds: bool = True
    motion: bool = True
    tablet: bool = False
    face_observations: bool = False
    body_observations: bool = False
    voice_observations: bool = False
    robot_affect: bool = False
    remote_audio: bool = False

    def without(self, *names: str) -> Capabilities:
        """A copy with the named capabilities switched off."""
        return replace(self, **{n: False for n in names})
