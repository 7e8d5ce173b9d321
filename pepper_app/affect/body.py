"""Body: mediapipe pose landmarks over time -> motion energy, openness, lean -> affect.

`body_features` is plain numpy on a (T, 33, 3|4) sequence of pose landmarks in
pixel-like units (x right, y down, z toward the camera negative, optional 4th
column visibility), so it is testable without mediapipe; `PoseExtractor` only
produces the landmarks (mediapipe pose, `model_complexity=1`: 0 and 2 try to
download their models).

Distances are in shoulder widths, so the numbers do not depend on distance to
the camera. Arousal comes mostly from how much the person moves; engagement
from leaning in and an open posture (Mehrabian's immediacy cues).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pepper_app.affect.baseline import NeutralBaseline
from pepper_app.affect.modality import (
    ModalityReading,
    clean_frames,
    load_mediapipe,
    make_affect,
    probs_from_va,
    turn_confidence,
)
from pepper_app.core.observations import BODY_FEATURES, BodyObservation

NOSE = 0
SHOULDERS = (11, 12)
ELBOWS = (13, 14)
WRISTS = (15, 16)
HIPS = (23, 24)
UPPER_BODY = (NOSE, *SHOULDERS, *ELBOWS, *WRISTS, *HIPS)

SPEED_SCALE = 1.0
"""Mean upper-body joint speed (shoulder widths per second) at which energy reaches 1 - 1/e."""
OPEN_RANGE = (0.5, 3.0)
"""Wrist-to-wrist distance (shoulder widths) read as closed (0) and fully open (1)."""
MIN_VISIBILITY = 0.5

BODY_PRIOR: tuple[float, ...] = (0.2, 0.45, 0.0)
"""Population resting body, in `BODY_FEATURES` order."""
BODY_SCALE: tuple[float, ...] = (0.25, 0.25, 0.3)
BODY_RANGES: dict[str, tuple[float, float]] = {
    "motion_energy": (0.0, 1.0),
    "openness": (0.0, 1.0),
    "lean": (-1.0, 1.0),
}


def body_features(sequence: np.ndarray, dt_s: float) -> tuple[float, float, float]:
    """(motion_energy, openness, lean) of a pose sequence sampled every `dt_s` seconds.

    Frames whose shoulders are barely visible (4th column below 0.5) are left
    out, and so are hidden joints from the motion; mediapipe's z is relative to
    the hips, which it estimates even out of view, so lean works for a person
    seen from the waist up. A sequence with no usable frame raises ValueError.
    """
    seq = np.asarray(sequence, dtype=np.float64)
    if seq.ndim == 2:
        seq = seq[None]
    if seq.ndim != 3 or seq.shape[1] != 33 or seq.shape[2] < 3:
        raise ValueError(f"pose landmarks must be (T, 33, 3|4), got {seq.shape}")
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    keep = np.all(np.isfinite(seq[:, :, :3]), axis=(1, 2))
    visible = np.ones(seq.shape[:2], dtype=bool)
    if seq.shape[2] >= 4:
        visible = seq[:, :, 3] >= MIN_VISIBILITY
        keep &= visible[:, SHOULDERS].all(axis=1)
    seq, visible = seq[keep], visible[keep]
    if seq.shape[0] == 0:
        raise ValueError("no pose frame with finite landmarks and visible shoulders")
    shoulder_width = np.linalg.norm(seq[:, SHOULDERS[0], :2] - seq[:, SHOULDERS[1], :2], axis=1)
    scale = float(np.median(shoulder_width))
    if scale <= 1e-9:
        raise ValueError("pose landmarks are degenerate (shoulders coincide)")

    if seq.shape[0] > 1:
        steps = np.linalg.norm(np.diff(seq[:, UPPER_BODY, :2], axis=0), axis=2)
        seen = visible[1:, UPPER_BODY] & visible[:-1, UPPER_BODY]
        speed = float(steps[seen].mean()) / dt_s / scale if seen.any() else 0.0
        motion_energy = 1.0 - math.exp(-speed / SPEED_SCALE)
    else:
        motion_energy = 0.0

    # Out-of-view wrists (a close person) leave openness at its midpoint: unknown.
    arms = visible[:, WRISTS].all(axis=1)
    openness = 0.5
    if arms.any():
        span = np.linalg.norm(seq[arms, WRISTS[0], :2] - seq[arms, WRISTS[1], :2], axis=1)
        lo, hi = OPEN_RANGE
        openness = float(np.clip((np.mean(span / scale) - lo) / (hi - lo), 0.0, 1.0))

    shoulders = seq[:, SHOULDERS, :3].mean(axis=1)
    hips = seq[:, HIPS, :3].mean(axis=1)
    torso = np.linalg.norm(shoulders - hips, axis=1)
    toward = -(shoulders[:, 2] - hips[:, 2])  # mediapipe z: smaller = closer to the camera
    lean = float(np.clip(np.mean(toward / np.maximum(torso, 1e-9)), -1.0, 1.0))
    return float(motion_energy), openness, lean


def body_observation(
    sequence: np.ndarray, dt_s: float, *, t: float, person_id: str, confidence: float = 1.0
) -> BodyObservation:
    """The `BodyObservation` of a pose sequence (`body_features`), stamped `t` for `person_id`.

    Raises:
        ValueError: the sequence has no usable frame.
    """
    motion_energy, openness, lean = body_features(sequence, dt_s)
    return BodyObservation(
        t=t,
        person_id=person_id,
        motion_energy=motion_energy,
        openness=openness,
        lean=lean,
        confidence=confidence,
    )


class PoseExtractor:
    """RGB image -> 33 pose landmarks (x, y, z in pixels, visibility); `[vision]` extra."""

    def __init__(self, *, static_image_mode: bool = False) -> None:
        mp = load_mediapipe()
        self._pose = mp.solutions.pose.Pose(
            static_image_mode=static_image_mode, model_complexity=1, min_detection_confidence=0.5
        )

    def landmarks(self, image: np.ndarray) -> np.ndarray | None:
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(
                f"expected an RGB uint8 image (H, W, 3), got {image.shape} {image.dtype}"
            )
        result = self._pose.process(image)
        if result.pose_landmarks is None:
            return None
        height, width = image.shape[:2]
        return np.array(
            [
                [p.x * width, p.y * height, p.z * width, p.visibility]
                for p in result.pose_landmarks.landmark
            ]
        )

    def close(self) -> None:
        self._pose.close()


def engagement(motion_energy: float, openness: float, lean: float) -> float:
    """How engaged the posture looks, in [0, 1]: leaning in and open, a little movement."""
    score = 0.45 + 0.45 * lean + 0.25 * (openness - 0.5) + 0.15 * motion_energy
    return float(np.clip(score, 0.0, 1.0))


class BodyAffectEstimator:
    """A turn's body frames -> arousal (and a weak valence) plus engagement."""

    modality = "body"
    feature_dim = 2 * len(BODY_FEATURES)

    def __init__(self, *, baseline_frames: int = 60) -> None:
        self.baseline = NeutralBaseline(BODY_PRIOR, frames=baseline_frames)
        self._scale = np.asarray(BODY_SCALE)

    def read(self, frames: Sequence[BodyObservation], user_id: str) -> ModalityReading | None:
        values, confidences = clean_frames(frames, "body", BODY_FEATURES, BODY_RANGES)
        if values.shape[0] == 0:
            return None
        reference = self.baseline.baseline(user_id)
        self.baseline.absorb(user_id, values)
        mean = np.average(values, axis=0, weights=confidences)
        z = (mean - reference) / self._scale
        arousal = math.tanh(0.8 * z[0] + 0.25 * z[1])
        valence = math.tanh(0.25 * z[1] + 0.2 * z[2])
        probs = probs_from_va(valence, arousal, valence_weight=0.3)
        # Posture says little about which emotion: trust it at half the frame confidence.
        affect = make_affect(probs, valence, arousal, 0.5 * turn_confidence(confidences), "body")
        return ModalityReading(
            affect=affect,
            features=np.concatenate([z, mean]).astype(np.float32),
            extras={"engagement": engagement(*mean)},
        )
