"""Body: pose sequences -> motion energy, openness, lean -> arousal and engagement."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from pepper_app.affect.body import (
    BodyAffectEstimator,
    body_features,
    body_observation,
    engagement,
)
from pepper_app.core.observations import BodyObservation

DT = 0.2


def pose(
    frames: int = 10,
    *,
    wrist_span: float = 1.0,
    lean: float = 0.0,
    jitter: float = 0.0,
    visibility: float = 1.0,
    seed: int = 0,
) -> np.ndarray:
    """A standing person (shoulder width 100 px) facing the camera."""
    rng = np.random.default_rng(seed)
    base = np.zeros((33, 4))
    base[:, 3] = visibility
    base[0, :3] = (0.0, -80.0, 0.0)
    base[11, :3] = (50.0, 0.0, 0.0)
    base[12, :3] = (-50.0, 0.0, 0.0)
    base[13, :3] = (60.0, 80.0, 0.0)
    base[14, :3] = (-60.0, 80.0, 0.0)
    base[15, :3] = (50.0 * wrist_span, 150.0, 0.0)
    base[16, :3] = (-50.0 * wrist_span, 150.0, 0.0)
    base[23, :3] = (30.0, 200.0, 0.0)
    base[24, :3] = (-30.0, 200.0, 0.0)
    # Leaning toward the camera brings the shoulders closer (more negative z).
    base[[0, 11, 12], 2] -= 200.0 * math.sin(lean)
    seq = np.repeat(base[None], frames, axis=0)
    seq[:, :, :2] += rng.normal(0.0, jitter, size=(frames, 33, 2))
    return seq


def test_motion_energy_rises_with_movement() -> None:
    still = body_features(pose(), DT)[0]
    fidget = body_features(pose(jitter=5.0), DT)[0]
    wave = body_features(pose(jitter=25.0), DT)[0]
    assert still == 0.0
    assert 0.0 < fidget < wave <= 1.0


def test_openness_reads_arm_span() -> None:
    crossed = body_features(pose(wrist_span=0.3), DT)[1]
    wide = body_features(pose(wrist_span=2.6), DT)[1]
    assert crossed == 0.0
    assert wide > 0.7


def test_lean_toward_the_camera_is_positive() -> None:
    forward = body_features(pose(lean=0.4), DT)[2]
    back = body_features(pose(lean=-0.4), DT)[2]
    upright = body_features(pose(), DT)[2]
    assert forward > 0.3 and back < -0.3 and upright == pytest.approx(0.0)


def test_features_do_not_depend_on_distance() -> None:
    near = pose(jitter=5.0)
    far = near.copy()
    far[:, :, :3] *= 0.4
    assert body_features(far, DT) == pytest.approx(body_features(near, DT))


def test_hidden_wrists_leave_openness_unknown_and_hidden_shoulders_are_an_error() -> None:
    seq = pose(wrist_span=2.6)
    seq[:, [15, 16], 3] = 0.1
    assert body_features(seq, DT)[1] == 0.5
    seq[:, [11, 12], 3] = 0.1
    with pytest.raises(ValueError, match="visible shoulders"):
        body_features(seq, DT)
    with pytest.raises(ValueError, match=r"\(T, 33, 3\|4\)"):
        body_features(np.zeros((5, 17, 3)), DT)
    with pytest.raises(ValueError, match="dt_s"):
        body_features(pose(), 0.0)


def test_moving_open_body_reads_higher_arousal_and_leaning_in_more_engagement() -> None:
    calm = body_observation(pose(), DT, t=0.0, person_id="p")
    lively = body_observation(pose(jitter=20.0, wrist_span=2.4), DT, t=0.0, person_id="p")
    r_calm = BodyAffectEstimator().read([calm] * 3, "a")
    r_lively = BodyAffectEstimator().read([lively] * 3, "b")
    assert r_calm is not None and r_lively is not None
    assert r_lively.affect.arousal > r_calm.affect.arousal + 0.3
    assert engagement(0.2, 0.5, 0.5) > engagement(0.2, 0.5, -0.5)
    assert 0.0 <= r_lively.extras["engagement"] <= 1.0
    # Posture is weak evidence of which emotion: the body is trusted less than a face.
    assert r_lively.affect.confidence <= 0.5


def test_bad_body_frames_are_ignored_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    bad = [
        BodyObservation(0.0, "p", math.nan, 0.5, 0.0),
        BodyObservation(0.2, "p", 0.3, 0.5, 3.0),
    ]
    with caplog.at_level(logging.WARNING):
        assert BodyAffectEstimator().read(bad, "p") is None
        reading = BodyAffectEstimator().read([*bad, BodyObservation(0.4, "p", 0.3, 0.5, 0.1)], "p")
    assert reading is not None and np.all(np.isfinite(reading.features))
    assert "motion_energy = nan" in caplog.text and "lean = 3.0" in caplog.text


def test_pose_landmarks_from_a_real_photo() -> None:
    try:
        import mediapipe  # noqa: F401
    except ImportError:
        pytest.skip("mediapipe not installed: `pip install -e .[vision]` enables the photo test")
    from skimage import data

    from pepper_app.affect.body import PoseExtractor

    extractor = PoseExtractor(static_image_mode=True)
    try:
        landmarks = extractor.landmarks(data.astronaut())
    finally:
        extractor.close()
    assert landmarks is not None and landmarks.shape == (33, 4)
    motion, openness, lean = body_features(landmarks[None], DT)
    assert motion == 0.0
    assert 0.0 <= openness <= 1.0 and -1.0 <= lean <= 1.0
