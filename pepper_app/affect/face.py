"""Face: mediapipe face-mesh landmarks -> action-unit-like ratios -> affect.

`face_features` is plain numpy on a (468|478, 2|3) landmark array in pixel
units, so it is testable and usable without mediapipe; `FaceMeshExtractor` only
produces that array from an RGB image (the optional `[vision]` extra).

Geometry is measured in the face's own frame: the x axis runs from the right
eye's centre to the left eye's, so a tilted head reads like an upright one, and
every distance is divided by a facial distance (mouth width, inter-ocular
distance, eye width), so the ratios do not depend on how far the person stands.

`FaceAffectEstimator` reads each turn's frames as deviations from the user's own
neutral (`NeutralBaseline`) in units of a typical expressive change, matches
them against emotion prototypes and takes valence/arousal from the circumplex.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from pepper_app.affect.baseline import NeutralBaseline
from pepper_app.affect.circumplex import expected_va
from pepper_app.affect.modality import (
    ModalityReading,
    clean_frames,
    load_mediapipe,
    make_affect,
    softmax,
    turn_confidence,
)
from pepper_app.core.affect_types import EMOTIONS, Affect
from pepper_app.core.observations import FACE_FEATURES, FaceObservation

# mediapipe face-mesh indices (subject's right = image left).
MOUTH_CORNERS = (61, 291)
INNER_LIPS = (13, 14)
RIGHT_EYE: dict[str, Any] = {
    "outer": 33,
    "inner": 133,
    "upper": (160, 159, 158),
    "lower": (144, 145, 153),
}
LEFT_EYE: dict[str, Any] = {
    "outer": 263,
    "inner": 362,
    "upper": (387, 386, 385),
    "lower": (373, 374, 380),
}
RIGHT_BROW = (70, 63, 105, 66, 107)
LEFT_BROW = (300, 293, 334, 296, 336)
INNER_BROWS = (107, 336)

FACE_PRIOR: tuple[float, ...] = (0.0, 0.05, 0.40, 0.50, 0.28)
"""Population neutral face, in `FACE_FEATURES` order (observations.py)."""

FACE_SCALE: tuple[float, ...] = (0.12, 0.25, 0.09, 0.10, 0.10)
"""A typical expressive change of each feature: deviations are read in these units."""

FACE_RANGES: dict[str, tuple[float, float]] = {
    "lip_corner": (-0.6, 0.6),
    "mouth_open": (0.0, 1.5),
    "brow_raise": (0.0, 1.5),
    "brow_gap": (0.0, 1.5),
    "eye_open": (0.0, 1.0),
}
"""What a real face can produce; anything outside is a broken frame."""

# Deviation from neutral (in FACE_SCALE units) typical of each emotion, in
# FACE_FEATURES order: lip_corner, mouth_open, brow_raise, brow_gap, eye_open.
PROTOTYPES: dict[str, tuple[float, ...]] = {
    "neutral": (0.0, 0.0, 0.0, 0.0, 0.0),
    "joy": (1.0, 0.2, 0.0, 0.0, -0.2),
    "surprise": (0.0, 1.0, 1.0, 0.2, 1.0),
    "anger": (-0.2, 0.0, -0.6, -1.0, 0.0),
    "sadness": (-0.45, 0.0, 0.1, -0.2, -0.5),
    "disgust": (-0.45, 0.1, -0.3, -0.4, -0.3),
    "fear": (-0.3, 0.8, 0.9, -0.5, 1.0),
}
_PROTOTYPES = np.array([PROTOTYPES[e] for e in EMOTIONS], dtype=np.float64)
_TEMPERATURE = 0.4
_NEUTRAL_BONUS = 1.5
"""Log-odds in favour of neutral, so small jitter around a user's neutral stays neutral."""
_BONUS = np.array([_NEUTRAL_BONUS if e == "neutral" else 0.0 for e in EMOTIONS])


def _point(landmarks: np.ndarray, index: int | Sequence[int]) -> np.ndarray:
    idx = [index] if isinstance(index, int) else list(index)
    result: np.ndarray = landmarks[idx, :2].mean(axis=0)
    return result


def face_features(landmarks: np.ndarray) -> tuple[float, ...]:
    """(lip_corner, mouth_open, brow_raise, brow_gap, eye_open) of one face.

    `landmarks` is mediapipe's (468, ·) or refined (478, ·) mesh in pixel units
    (x right, y down); only x and y are used.
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    if lm.ndim != 2 or lm.shape[0] not in (468, 478) or lm.shape[1] < 2:
        raise ValueError(f"face landmarks must be (468|478, 2|3), got {lm.shape}")
    if not np.all(np.isfinite(lm[:, :2])):
        raise ValueError("face landmarks contain non-finite coordinates")
    right_eye = (_point(lm, RIGHT_EYE["outer"]) + _point(lm, RIGHT_EYE["inner"])) / 2
    left_eye = (_point(lm, LEFT_EYE["outer"]) + _point(lm, LEFT_EYE["inner"])) / 2
    axis = left_eye - right_eye
    inter_ocular = float(np.linalg.norm(axis))
    if inter_ocular <= 1e-9:
        raise ValueError("face landmarks are degenerate (eyes coincide)")
    x_axis = axis / inter_ocular
    up = np.array([x_axis[1], -x_axis[0]])  # image y points down; "up" is toward the brows

    def height(index: int | Sequence[int]) -> float:
        return float(_point(lm, index) @ up)

    left_corner, right_corner = (_point(lm, i) for i in MOUTH_CORNERS)
    mouth_width = max(float(np.linalg.norm(left_corner - right_corner)), 1e-9)
    lip_midline = (height(INNER_LIPS[0]) + height(INNER_LIPS[1])) / 2
    corners = (height(MOUTH_CORNERS[0]) + height(MOUTH_CORNERS[1])) / 2
    lip_corner = (corners - lip_midline) / mouth_width
    mouth_open = float(np.linalg.norm(_point(lm, INNER_LIPS[0]) - _point(lm, INNER_LIPS[1])))
    mouth_open /= mouth_width

    brow_raise = (
        (height(RIGHT_BROW) - float(right_eye @ up)) + (height(LEFT_BROW) - float(left_eye @ up))
    ) / (2 * inter_ocular)
    brow_gap = float(np.linalg.norm(_point(lm, INNER_BROWS[0]) - _point(lm, INNER_BROWS[1])))
    brow_gap /= inter_ocular

    def openness(eye: dict[str, Any]) -> float:
        width = float(np.linalg.norm(_point(lm, eye["outer"]) - _point(lm, eye["inner"])))
        gaps = [
            float(np.linalg.norm(_point(lm, u) - _point(lm, d)))
            for u, d in zip(eye["upper"], eye["lower"], strict=True)
        ]
        return float(np.mean(gaps)) / max(width, 1e-9)

    eye_open = (openness(RIGHT_EYE) + openness(LEFT_EYE)) / 2
    return (float(lip_corner), mouth_open, float(brow_raise), brow_gap, eye_open)


def face_observation(
    landmarks: np.ndarray, *, t: float, person_id: str, confidence: float = 1.0
) -> FaceObservation:
    """The `FaceObservation` of one face mesh (`face_features`), stamped `t` for `person_id`.

    Raises:
        ValueError: `landmarks` is not a (468|478, 2|3) mesh.
    """
    values = dict(zip(FACE_FEATURES, face_features(landmarks), strict=True))
    return FaceObservation(t=t, person_id=person_id, confidence=confidence, **values)


class FaceMeshExtractor:
    """RGB image -> face-mesh landmarks in pixels (mediapipe, the `[vision]` extra)."""

    def __init__(self, *, static_image_mode: bool = False, refine_landmarks: bool = True) -> None:
        mp = load_mediapipe()
        self._mesh = mp.solutions.face_mesh.FaceMesh(
            static_image_mode=static_image_mode,
            max_num_faces=1,
            refine_landmarks=refine_landmarks,
            min_detection_confidence=0.5,
        )

    def landmarks(self, image: np.ndarray) -> np.ndarray | None:
        """(478|468, 3) landmarks of the most prominent face, or None when no face is seen."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(
                f"expected an RGB uint8 image (H, W, 3), got {image.shape} {image.dtype}"
            )
        result = self._mesh.process(image)
        if not result.multi_face_landmarks:
            return None
        height, width = image.shape[:2]
        points = result.multi_face_landmarks[0].landmark
        return np.array([[p.x * width, p.y * height, p.z * width] for p in points])

    def observe(self, image: np.ndarray, *, t: float, person_id: str) -> FaceObservation | None:
        lm = self.landmarks(image)
        return None if lm is None else face_observation(lm, t=t, person_id=person_id)

    def close(self) -> None:
        self._mesh.close()


class FaceAffectEstimator:
    """A turn's face frames -> affect, against each user's own neutral face."""

    modality = "face"
    feature_dim = 2 * len(FACE_FEATURES)

    def __init__(self, *, baseline_frames: int = 60) -> None:
        self.baseline = NeutralBaseline(FACE_PRIOR, frames=baseline_frames)
        self._scale = np.asarray(FACE_SCALE)

    def read(self, frames: Sequence[FaceObservation], user_id: str) -> ModalityReading | None:
        """Deviation from the baseline held before this turn; the turn then joins the baseline."""
        values, confidences = clean_frames(frames, "face", FACE_FEATURES, FACE_RANGES)
        if values.shape[0] == 0:
            return None
        reference = self.baseline.baseline(user_id)
        self.baseline.absorb(user_id, values)
        z = (np.average(values, axis=0, weights=confidences) - reference) / self._scale
        spread = values.std(axis=0) / self._scale if values.shape[0] > 1 else np.zeros_like(z)
        return ModalityReading(
            affect=self.affect_of(z, turn_confidence(confidences)),
            features=np.concatenate([z, spread]).astype(np.float32),
        )

    @staticmethod
    def affect_of(z: np.ndarray, confidence: float) -> Affect:
        """Affect of a deviation vector (FACE_SCALE units): prototype match + circumplex."""
        distances = ((z[None, :] - _PROTOTYPES) ** 2).sum(axis=1)
        probs = softmax(_BONUS - distances / (2 * _TEMPERATURE**2))
        surprise_sign = 1.0 if z[0] >= -0.1 else -1.0
        valence, arousal = expected_va(probs.tolist(), surprise_sign=surprise_sign)
        return make_affect(probs, valence, arousal, confidence, "face")
