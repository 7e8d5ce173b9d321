"""How a simulated person's inner affect shows on the outside.

Each modality is informative but noisy in its own way, so that fusing them beats
any one of them (what `sim.dataset` is for):

- face: strong on valence (mouth corners follow valence and the emotion's
  prototype), emotion prototypes on mouth, brows and eyes; frame noise grows
  with distance beyond 1.2 m, and the frame's confidence falls with it.
- voice: strong on arousal (pitch, pitch spread, loudness and rate rise with it),
  only weakly on valence.
- body: weak (motion with arousal, openness and lean with valence, large noise).
- pepper: the robot's own coarse estimate (what ALMood/ALFaceCharacteristics
  give a real Pepper): a very noisy reading of valence and arousal turned into
  soft emotion probabilities, with a low confidence.
- SAM: the person's own report, 5 + 4 * affect, rounded, with a little noise.

Every individual has a neutral baseline of their own (persona baseline plus a
personal offset), so estimators must normalise per user. Features stay inside
the ranges documented in `pepper_app.core.observations`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pepper_app.affect.circumplex import CIRCUMPLEX
from pepper_app.core.affect_types import EMOTIONS, Affect
from pepper_app.core.observations import (
    FACE_FEATURES,
    BodyObservation,
    FaceObservation,
    VoiceObservation,
)
from sim.personas import Persona

# Displacement of each face feature from neutral at full intensity of an emotion,
# in FACE_FEATURES order (lip_corner, mouth_open, brow_raise, brow_gap, eye_open).
FACE_PROTOTYPES: dict[str, tuple[float, float, float, float, float]] = {
    "neutral": (0.0, 0.0, 0.0, 0.0, 0.0),
    "joy": (0.13, 0.06, 0.02, 0.0, -0.02),
    "surprise": (0.02, 0.28, 0.10, 0.02, 0.10),
    "fear": (-0.03, 0.20, 0.08, -0.05, 0.10),
    "anger": (-0.03, 0.0, -0.06, -0.10, 0.03),
    "sadness": (-0.05, -0.01, 0.02, -0.03, -0.06),
    "disgust": (-0.06, 0.04, -0.03, -0.06, -0.04),
}
FACE_NOISE = (0.04, 0.08, 0.05, 0.05, 0.05)
FACE_PERSONAL_SD = (0.02, 0.015, 0.03, 0.03, 0.025)
FACE_RANGES = ((-0.25, 0.3), (0.0, 0.6), (0.2, 0.65), (0.3, 0.7), (0.1, 0.5))
VOICE_RANGES = {
    "pitch_hz": (60.0, 400.0),
    "pitch_std_hz": (2.0, 80.0),
    "energy_db": (-45.0, -5.0),
    "speech_rate": (2.0, 7.0),
}


def nearest_emotion(valence: float, arousal: float) -> str:
    """The emotion whose circumplex point is nearest to (valence, arousal)."""
    return min(
        CIRCUMPLEX,
        key=lambda e: (CIRCUMPLEX[e][0] - valence) ** 2 + (CIRCUMPLEX[e][1] - arousal) ** 2,
    )


def intensity(emotion: str, valence: float, arousal: float) -> float:
    """How strongly (0..1) the affect expresses its emotion.

    Its distance from neutral, relative to the emotion's own circumplex point.
    """
    ev, ea = CIRCUMPLEX[emotion]
    full = math.hypot(ev, ea)
    return 0.0 if full == 0 else min(1.0, math.hypot(valence, arousal) / full)


def _clip(x: float, lo: float, hi: float) -> float:
    return max(lo, min(hi, x))


@dataclass(frozen=True)
class Physiognomy:
    """One individual's neutral face, voice and posture (persona plus a personal offset)."""

    face: tuple[float, ...]
    pitch_hz: float
    energy_db: float
    rate: float
    openness: float
    lean: float
    expressivity: float

    @staticmethod
    def sample(persona: Persona, rng: np.random.Generator) -> Physiognomy:
        base = [persona.face_baseline[f] for f in FACE_FEATURES]
        face = tuple(
            b + float(rng.normal(0.0, sd)) for b, sd in zip(base, FACE_PERSONAL_SD, strict=True)
        )
        return Physiognomy(
            face=face,
            pitch_hz=persona.voice_pitch_hz * float(np.exp(rng.normal(0.0, 0.1))),
            energy_db=persona.voice_energy_db + float(rng.normal(0.0, 3.0)),
            rate=persona.voice_rate + float(rng.normal(0.0, 0.4)),
            openness=0.5 + float(rng.normal(0.0, 0.08)),
            lean=0.1 + float(rng.normal(0.0, 0.08)),
            expressivity=persona.expressivity * float(np.exp(rng.normal(0.0, 0.15))),
        )


def face(
    t: float,
    person_id: str,
    phys: Physiognomy,
    valence: float,
    arousal: float,
    rng: np.random.Generator,
    distance_m: float = 1.2,
) -> FaceObservation:
    """What a face camera would measure of this person's affect at time `t`.

    Args:
        t: the session time of the observation.
        person_id: who is observed.
        phys: the individual's neutral face and expressivity.
        valence: their affect, in [-1, 1].
        arousal: their affect, in [-1, 1].
        rng: the noise source (seeded by the caller).
        distance_m: distance to the robot; farther faces are noisier and less
            confident.

    Returns:
        A `FaceObservation` with every feature clipped to its `FACE_RANGES`.
    """
    emotion = nearest_emotion(valence, arousal)
    k = intensity(emotion, valence, arousal) * phys.expressivity
    proto = FACE_PROTOTYPES[emotion]
    blur = max(1.0, distance_m / 1.2)
    values = []
    for i, (base, noise, (lo, hi)) in enumerate(
        zip(phys.face, FACE_NOISE, FACE_RANGES, strict=True)
    ):
        x = base + k * proto[i] + float(rng.normal(0.0, noise * blur))
        if i == 0:
            x += 0.04 * phys.expressivity * valence
        values.append(_clip(x, lo, hi))
    confidence = _clip(1.1 - 0.15 * distance_m + float(rng.normal(0.0, 0.03)), 0.3, 1.0)
    features = dict(zip(FACE_FEATURES, values, strict=True))
    return FaceObservation(t, person_id, confidence=confidence, **features)


def body(
    t: float,
    person_id: str,
    phys: Physiognomy,
    valence: float,
    arousal: float,
    rng: np.random.Generator,
) -> BodyObservation:
    """What body tracking would measure: motion from arousal, openness and lean from valence.

    Args:
        t: the session time of the observation.
        person_id: who is observed.
        phys: the individual's neutral posture.
        valence: their affect, in [-1, 1].
        arousal: their affect, in [-1, 1].
        rng: the noise source (seeded by the caller).

    Returns:
        A `BodyObservation` with motion and openness in [0, 1], lean in [-1, 1].
    """
    motion = 0.3 + 0.18 * arousal + float(rng.normal(0.0, 0.12))
    openness = phys.openness + 0.12 * valence + float(rng.normal(0.0, 0.15))
    lean = phys.lean + 0.12 * valence + float(rng.normal(0.0, 0.2))
    return BodyObservation(
        t,
        person_id,
        _clip(motion, 0.0, 1.0),
        _clip(openness, 0.0, 1.0),
        _clip(lean, -1.0, 1.0),
        confidence=0.9,
    )


def voice(
    t: float,
    person_id: str,
    phys: Physiognomy,
    valence: float,
    arousal: float,
    duration_s: float,
    rng: np.random.Generator,
) -> VoiceObservation:
    """What voice analysis would measure of an utterance spoken in this affect.

    Args:
        t: the session time of the observation.
        person_id: who spoke.
        phys: the individual's voice (pitch, loudness, rate).
        valence: their affect, in [-1, 1].
        arousal: their affect, in [-1, 1] (raises pitch, loudness and rate).
        duration_s: how long they spoke (at least 0.1 s is reported).
        rng: the noise source (seeded by the caller).

    Returns:
        A `VoiceObservation` with every value clipped to its `VOICE_RANGES`.
    """
    pitch = phys.pitch_hz * (1.0 + 0.18 * arousal + 0.03 * valence + float(rng.normal(0.0, 0.04)))
    spread = phys.pitch_hz * (0.09 + 0.06 * arousal + 0.015 * valence) + float(rng.normal(0.0, 3.0))
    energy = phys.energy_db + 7.0 * arousal + float(rng.normal(0.0, 2.0))
    rate = phys.rate + 1.1 * arousal + float(rng.normal(0.0, 0.35))
    return VoiceObservation(
        t,
        person_id,
        _clip(pitch, *VOICE_RANGES["pitch_hz"]),
        _clip(spread, *VOICE_RANGES["pitch_std_hz"]),
        _clip(energy, *VOICE_RANGES["energy_db"]),
        _clip(rate, *VOICE_RANGES["speech_rate"]),
        max(0.1, duration_s),
        confidence=0.9,
    )


def sam(value: float, rng: np.random.Generator) -> int:
    """A 1..9 SAM rating of an affect dimension in [-1, 1]."""
    return int(_clip(round(5.0 + 4.0 * value + float(rng.normal(0.0, 0.5))), 1, 9))


ROBOT_ESTIMATE_SD = 0.35
ROBOT_ESTIMATE_SHARPNESS = 4.0
ROBOT_ESTIMATE_CONFIDENCE = 0.4


def robot_estimate(valence: float, arousal: float, rng: np.random.Generator) -> Affect:
    """The robot's own affect estimate of the person (source "pepper")."""
    v = _clip(valence + float(rng.normal(0.0, ROBOT_ESTIMATE_SD)), -1.0, 1.0)
    a = _clip(arousal + float(rng.normal(0.0, ROBOT_ESTIMATE_SD)), -1.0, 1.0)
    d2 = np.array([(CIRCUMPLEX[e][0] - v) ** 2 + (CIRCUMPLEX[e][1] - a) ** 2 for e in EMOTIONS])
    weights = np.exp(-ROBOT_ESTIMATE_SHARPNESS * (d2 - d2.min()))
    probs = tuple(float(p) for p in weights / weights.sum())
    return Affect(probs, v, a, ROBOT_ESTIMATE_CONFIDENCE, source="pepper")
