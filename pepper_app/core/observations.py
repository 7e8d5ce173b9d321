"""Per-frame features of the face, body and voice, as the extractors produce them.

These are the contract between perception and affect: the real extractors
(mediapipe landmarks, prosody from audio) and the simulator both emit exactly these
types in these ranges, so fusion trained on the simulator reads real data the same.

Face features are geometric ratios, scale-free because each divides by a facial
distance (typical neutral value, then what moves them):
  lip_corner   mouth-corner height above the lip midline / mouth width
               (neutral ~0.00; joy +0.10..+0.15; sadness/disgust -0.04..-0.06)
  mouth_open   inner-lip gap / mouth width (neutral ~0.05; surprise/fear +0.2..+0.35)
  brow_raise   mean brow-to-eye distance / inter-ocular distance
               (neutral ~0.40; surprise/fear +0.08..+0.10; anger -0.05)
  brow_gap     inner-brow distance / inter-ocular distance (neutral ~0.50; anger -0.10)
  eye_open     eyelid gap / eye width (neutral ~0.28; surprise/fear +0.10; sadness -0.05)
People differ in their neutral face, so estimators normalise against each user's
own baseline.

Body features: motion_energy in [0, 1] (mean joint speed, saturating), openness in
[0, 1] (arm span / shoulder width, rescaled), lean in [-1, 1] (torso pitch toward
the robot is positive).

Voice features: pitch_hz (mean F0 of voiced frames), pitch_std_hz, energy_db (RMS
level in dBFS, about -45 quiet .. -5 loud), speech_rate (syllable nuclei per second,
about 2..7), duration_s.
"""

from __future__ import annotations

from dataclasses import dataclass

FACE_FEATURES: tuple[str, ...] = ("lip_corner", "mouth_open", "brow_raise", "brow_gap", "eye_open")
BODY_FEATURES: tuple[str, ...] = ("motion_energy", "openness", "lean")
VOICE_FEATURES: tuple[str, ...] = (
    "pitch_hz",
    "pitch_std_hz",
    "energy_db",
    "speech_rate",
    "duration_s",
)


@dataclass(frozen=True)
class FaceObservation:
    """One frame's face features (module docstring), with the extractor's confidence."""

    t: float
    person_id: str
    lip_corner: float
    mouth_open: float
    brow_raise: float
    brow_gap: float
    eye_open: float
    confidence: float = 1.0

    def vector(self) -> tuple[float, ...]:
        return tuple(getattr(self, f) for f in FACE_FEATURES)


@dataclass(frozen=True)
class BodyObservation:
    """One window's body features (module docstring), with the extractor's confidence."""

    t: float
    person_id: str
    motion_energy: float
    openness: float
    lean: float
    confidence: float = 1.0

    def vector(self) -> tuple[float, ...]:
        return tuple(getattr(self, f) for f in BODY_FEATURES)


@dataclass(frozen=True)
class VoiceObservation:
    """One utterance's voice features (module docstring), with the extractor's confidence."""

    t: float
    person_id: str
    pitch_hz: float
    pitch_std_hz: float
    energy_db: float
    speech_rate: float
    duration_s: float
    confidence: float = 1.0

    def vector(self) -> tuple[float, ...]:
        return tuple(getattr(self, f) for f in VOICE_FEATURES)
