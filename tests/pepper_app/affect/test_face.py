"""Face: landmark geometry, per-user neutral baseline, and a real photo through mediapipe."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from pepper_app.affect.baseline import NeutralBaseline
from pepper_app.affect.face import (
    FACE_PRIOR,
    FACE_RANGES,
    FaceAffectEstimator,
    face_features,
    face_observation,
)
from pepper_app.core.observations import FACE_FEATURES, FaceObservation


def synthetic_face(
    lip: float = 0.0,
    mouth: float = 0.05,
    brow: float = 0.40,
    gap: float = 0.50,
    eye: float = 0.28,
    *,
    roll_deg: float = 0.0,
    scale: float = 100.0,
    points: int = 478,
) -> np.ndarray:
    """A mesh whose measured features are exactly the arguments (face frame: IOD = 1)."""
    face = np.zeros((points, 2))
    eye_w, mouth_w = 0.3, 0.8

    def put(index: int, x: float, y: float) -> None:
        face[index] = (x, y)

    for sign, (outer, inner, upper, lower) in (
        (-1, (33, 133, (160, 159, 158), (144, 145, 153))),
        (1, (263, 362, (387, 386, 385), (373, 374, 380))),
    ):
        put(outer, sign * (0.5 + eye_w / 2), 0.0)
        put(inner, sign * (0.5 - eye_w / 2), 0.0)
        for u, d in zip(upper, lower, strict=True):
            put(u, sign * 0.5, eye * eye_w / 2)
            put(d, sign * 0.5, -eye * eye_w / 2)
    for index in (70, 63, 105, 66, 107):
        put(index, -0.5, brow)
    for index in (300, 293, 334, 296, 336):
        put(index, 0.5, brow)
    put(107, -gap / 2, brow)
    put(336, gap / 2, brow)
    put(61, -mouth_w / 2, -1.0 + lip * mouth_w)
    put(291, mouth_w / 2, -1.0 + lip * mouth_w)
    put(13, 0.0, -1.0 + mouth * mouth_w / 2)
    put(14, 0.0, -1.0 - mouth * mouth_w / 2)
    angle = math.radians(roll_deg)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    image = (face * [1.0, -1.0]) @ rot.T * scale + [320.0, 240.0]  # image y points down
    return np.concatenate([image, np.zeros((points, 1))], axis=1)


def frames(n: int = 5, **features: float) -> list[FaceObservation]:
    values = dict(zip(FACE_FEATURES, FACE_PRIOR, strict=True)) | features
    return [FaceObservation(t=0.2 * i, person_id="p", **values) for i in range(n)]


def test_features_measure_the_geometry() -> None:
    got = face_features(synthetic_face(0.12, 0.3, 0.45, 0.42, 0.33))
    assert got == pytest.approx((0.12, 0.3, 0.45, 0.42, 0.33), abs=1e-9)


def test_features_ignore_head_roll_scale_and_the_468_point_mesh() -> None:
    upright = face_features(synthetic_face(0.1, 0.2))
    tilted = face_features(synthetic_face(0.1, 0.2, roll_deg=25.0, scale=37.0, points=468))
    assert tilted == pytest.approx(upright, abs=1e-9)


def test_smile_raises_lip_corner_and_frown_lowers_it() -> None:
    assert face_features(synthetic_face(lip=0.1))[0] > 0.05
    assert face_features(synthetic_face(lip=-0.05))[0] < -0.03


@pytest.mark.parametrize(
    "landmarks",
    [np.zeros((100, 3)), np.zeros(478), np.full((478, 3), np.nan), np.zeros((478, 3))],
    ids=["too-few-points", "flat", "nan", "degenerate"],
)
def test_bad_landmarks_raise_a_clear_error(landmarks: np.ndarray) -> None:
    with pytest.raises(ValueError, match="landmarks"):
        face_features(landmarks)


def test_smiling_frames_read_as_joy_and_a_frown_as_negative() -> None:
    est = FaceAffectEstimator()
    joy = est.read(frames(lip_corner=0.13, mouth_open=0.1), "a")
    assert joy is not None
    assert joy.affect.emotion == "joy" and joy.affect.valence > 0.5
    surprise = FaceAffectEstimator().read(
        frames(mouth_open=0.32, brow_raise=0.49, eye_open=0.38), "b"
    )
    assert surprise is not None and surprise.affect.emotion == "surprise"
    assert surprise.affect.arousal > 0.5
    sad = FaceAffectEstimator().read(frames(lip_corner=-0.06, eye_open=0.23), "c")
    assert sad is not None and sad.affect.valence < 0


def test_each_user_is_read_against_their_own_neutral_face() -> None:
    est = FaceAffectEstimator(baseline_frames=10)
    # This user's mouth turns down at rest: after their first frames that reads neutral.
    est.read(frames(10, lip_corner=-0.05), "glum")
    own = est.read(frames(lip_corner=-0.05), "glum")
    stranger = FaceAffectEstimator().read(frames(lip_corner=-0.05), "new")
    assert own is not None and stranger is not None
    assert own.affect.emotion == "neutral"
    assert abs(own.affect.valence) < 0.1
    assert stranger.affect.valence < own.affect.valence - 0.1


def test_baseline_is_median_of_first_frames_shrunk_to_the_prior_then_frozen() -> None:
    base = NeutralBaseline([0.0, 0.0], frames=4, prior_weight=4.0)
    assert base.baseline("u").tolist() == [0.0, 0.0]
    base.absorb("u", np.array([[1.0, 2.0], [1.0, 2.0]]))
    assert base.baseline("u") == pytest.approx([1.0 / 3, 2.0 / 3])
    base.absorb("u", np.array([[1.0, 2.0], [1.0, 2.0], [9.0, 9.0]]))
    assert base.frames_seen("u") == 4
    assert base.baseline("u") == pytest.approx([1.0, 2.0])
    base.absorb("u", np.array([[50.0, 50.0]]))
    assert base.baseline("u") == pytest.approx([1.0, 2.0])
    assert base.baseline("other").tolist() == [0.0, 0.0]


def test_nan_and_out_of_range_frames_are_ignored_with_a_warning(
    caplog: pytest.LogCaptureFixture,
) -> None:
    good = frames(3, lip_corner=0.12)
    bad = [
        FaceObservation(0.0, "p", math.nan, 0.05, 0.4, 0.5, 0.28),
        FaceObservation(0.0, "p", 0.0, 7.0, 0.4, 0.5, 0.28),
        FaceObservation(0.0, "p", 0.0, 0.05, 0.4, 0.5, 0.28, confidence=math.inf),
    ]
    with caplog.at_level(logging.WARNING):
        reading = FaceAffectEstimator().read(good + bad, "p")
        only_bad = FaceAffectEstimator().read(bad, "p")
    assert reading is not None and reading.affect.emotion == "joy"
    assert np.all(np.isfinite(reading.features))
    assert only_bad is None
    assert "lip_corner = nan" in caplog.text and "mouth_open = 7.0" in caplog.text
    assert "confidence = inf" in caplog.text


def test_confidence_grows_with_frames() -> None:
    one = FaceAffectEstimator().read(frames(1), "u")
    many = FaceAffectEstimator().read(frames(12), "u")
    assert one is not None and many is not None
    assert 0 < one.affect.confidence < many.affect.confidence <= 1


@pytest.fixture(scope="module")
def astronaut_landmarks() -> np.ndarray:
    try:
        import mediapipe  # noqa: F401
    except ImportError:
        pytest.skip("mediapipe not installed: `pip install -e .[vision]` enables the photo test")
    from skimage import data

    from pepper_app.affect.face import FaceMeshExtractor

    extractor = FaceMeshExtractor(static_image_mode=True)
    try:
        landmarks = extractor.landmarks(data.astronaut())
    finally:
        extractor.close()
    assert landmarks is not None, "mediapipe found no face in skimage's astronaut photo"
    return landmarks


def test_real_photo_of_a_smile_reads_positive(astronaut_landmarks: np.ndarray) -> None:
    assert astronaut_landmarks.shape == (478, 3)
    obs = face_observation(astronaut_landmarks, t=0.0, person_id="eileen")
    for name in FACE_FEATURES:
        lo, hi = FACE_RANGES[name]
        assert lo <= getattr(obs, name) <= hi, name
    assert obs.lip_corner > FACE_PRIOR[0] + 0.05  # corners well above the lip line
    reading = FaceAffectEstimator().read([obs] * 5, "eileen")
    assert reading is not None
    assert reading.affect.emotion == "joy"
    assert reading.affect.valence > 0.3


def test_no_face_in_a_blank_image(astronaut_landmarks: np.ndarray) -> None:
    from pepper_app.affect.face import FaceMeshExtractor

    extractor = FaceMeshExtractor(static_image_mode=True)
    try:
        assert extractor.observe(np.zeros((240, 320, 3), np.uint8), t=0.0, person_id="x") is None
        with pytest.raises(ValueError, match="RGB uint8"):
            extractor.landmarks(np.zeros((240, 320), np.float32))
    finally:
        extractor.close()
