"""build_estimator: every modality a turn carries, fused; never raises on odd input."""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import ClassVar

import numpy as np
import pytest

from hardware.naoqi.payloads import from_expression_properties
from pepper_app.affect.base import AffectEstimator, TurnObservations
from pepper_app.affect.circumplex import expected_va
from pepper_app.affect.config import AffectConfig
from pepper_app.affect.factory import build_estimator
from pepper_app.core.affect_types import EMOTIONS, Affect
from pepper_app.core.errors import ConfigError
from pepper_app.core.observations import BodyObservation, FaceObservation, VoiceObservation
from pepper_app.core.tables import from_table


class LexiconTextModel:
    """A small but real text affect model: emotion words vote, otherwise neutral."""

    WORDS: ClassVar[dict[str, str]] = {
        "love": "joy",
        "great": "joy",
        "hate": "anger",
        "sad": "sadness",
        "wow": "surprise",
    }

    def predict(
        self, texts: Sequence[str], contexts: Sequence[Sequence[str]] | None = None
    ) -> list[Affect]:
        out = []
        for text in texts:
            votes = np.full(len(EMOTIONS), 0.2)
            votes[0] = 1.0
            for word in text.lower().replace("!", " ").split():
                if word in self.WORDS:
                    votes[EMOTIONS.index(self.WORDS[word])] += 3.0
            probs = votes / votes.sum()
            v, a = expected_va(probs)
            out.append(Affect(tuple(probs), v, a, 0.8, "text"))
        return out


def face(lip: float = 0.0, **kw: float) -> FaceObservation:
    values = {"mouth_open": 0.05, "brow_raise": 0.4, "brow_gap": 0.5, "eye_open": 0.28} | kw
    return FaceObservation(0.0, "p", lip_corner=lip, **values)


def turn(**kw: object) -> TurnObservations:
    defaults: dict[str, object] = {
        "text": "I love this, it is great!",
        "face": (face(0.12),) * 4,
        "body": (BodyObservation(0.0, "p", 0.5, 0.7, 0.3),) * 3,
        "voice": (VoiceObservation(0.0, "p", 200.0, 35.0, -16.0, 5.2, 2.0),),
        "pepper": (from_expression_properties([0.1, 0.8, 0.05, 0.0, 0.05]),),
        "user_id": "p",
    }
    return TurnObservations(**(defaults | kw))  # type: ignore[arg-type]


@pytest.fixture
def estimator() -> AffectEstimator:
    return build_estimator(AffectConfig(), text_model=LexiconTextModel())


def finite(a: Affect) -> bool:
    return all(math.isfinite(x) for x in (*a.probs, a.valence, a.arousal, a.confidence))


def test_default_fuses_every_modality_present(estimator: AffectEstimator) -> None:
    result = estimator.estimate(turn())
    assert set(result.per_modality) == {"text", "face", "body", "voice", "pepper"}
    assert result.fused.source == "fused"
    assert result.fused.emotion == "joy" and result.fused.valence > 0.4
    assert result.fused.confidence > max(a.confidence for a in result.per_modality.values())


def test_with_and_without_text(estimator: AffectEstimator) -> None:
    without = build_estimator(AffectConfig(modalities=("face", "body", "voice", "pepper")))
    obs = turn(text="I hate this, it is sad")
    assert "text" in estimator.estimate(obs).per_modality
    assert "text" not in without.estimate(obs).per_modality
    # Angry words against a smiling face: text pulls the fused valence down.
    assert estimator.estimate(obs).fused.valence < without.estimate(turn()).fused.valence


def test_missing_modalities_are_simply_left_out(estimator: AffectEstimator) -> None:
    only_voice = estimator.estimate(turn(text=None, face=(), body=(), pepper=()))
    assert set(only_voice.per_modality) == {"voice"}
    nothing = estimator.estimate(TurnObservations())
    assert nothing.per_modality == {}
    assert nothing.fused.emotion == "neutral" and nothing.fused.confidence == 0.0
    blank_text = estimator.estimate(turn(text="   ", face=(), body=(), voice=(), pepper=()))
    assert blank_text.per_modality == {}


def test_nan_and_out_of_range_modalities_warn_and_stay_finite(
    estimator: AffectEstimator, caplog: pytest.LogCaptureFixture
) -> None:
    broken_pepper = Affect((math.nan,) * 7, 0.0, 0.0, 0.5, "pepper")
    wild_pepper = Affect((1.0, 0, 0, 0, 0, 0, 0), 4.0, 0.0, 0.5, "pepper")
    obs = turn(
        face=(face(math.nan), face(0.9)),
        body=(BodyObservation(0.0, "p", math.inf, 0.5, 0.0),),
        voice=(VoiceObservation(0.0, "p", -5.0, 10.0, 30.0, 4.0, 1.0),),
        pepper=(broken_pepper, wild_pepper),
    )
    with caplog.at_level(logging.WARNING):
        result = estimator.estimate(obs)
    assert set(result.per_modality) == {"text"}
    assert finite(result.fused) and result.fused.emotion == "joy"
    for needle in (
        "lip_corner = nan",
        "lip_corner = 0.9",
        "motion_energy = inf",
        "pitch_hz = -5.0",
    ):
        assert needle in caplog.text
    assert "pepper reading ignored" in caplog.text


def test_a_failing_text_model_drops_only_the_text(caplog: pytest.LogCaptureFixture) -> None:
    class Exploding(LexiconTextModel):
        def predict(
            self, texts: Sequence[str], contexts: Sequence[Sequence[str]] | None = None
        ) -> list[Affect]:
            raise RuntimeError("tokenizer fell over")

    est = build_estimator(AffectConfig(), text_model=Exploding())
    with caplog.at_level(logging.WARNING):
        result = est.estimate(turn())
    assert "text" not in result.per_modality and "face" in result.per_modality
    assert "text affect failed" in caplog.text


def test_min_confidence_filters_weak_readings() -> None:
    strict = build_estimator(AffectConfig(min_confidence=0.9), text_model=LexiconTextModel())
    assert strict.estimate(turn()).per_modality == {}


def test_face_baseline_is_kept_per_user(estimator: AffectEstimator) -> None:
    glum = (face(-0.05),) * 4
    for _ in range(10):
        estimator.estimate(turn(text=None, face=glum, body=(), voice=(), pepper=(), user_id="g"))
    own = estimator.estimate(turn(text=None, face=glum, body=(), voice=(), pepper=(), user_id="g"))
    new = estimator.estimate(turn(text=None, face=glum, body=(), voice=(), pepper=(), user_id="n"))
    assert own.per_modality["face"].valence > new.per_modality["face"].valence + 0.1


def test_config_table_is_validated() -> None:
    cfg = from_table(AffectConfig, {"fusion": "model", "baseline_frames": 12}, "[affect]")
    assert cfg.fusion == "model" and cfg.baseline_frames == 12
    with pytest.raises(ConfigError, match=r"modalities.*'smell'"):
        from_table(AffectConfig, {"modalities": ["text", "smell"]}, "[affect]")
    with pytest.raises(ConfigError, match="baseline_frames"):
        from_table(AffectConfig, {"baseline_frames": 0}, "[affect]")
    with pytest.raises(ConfigError, match="fusion"):
        from_table(AffectConfig, {"fusion": "late"}, "[affect]")


def test_default_text_model_ships_and_reads_text() -> None:
    est = build_estimator(AffectConfig())
    result = est.estimate(turn(text="I am so happy to see you, this is wonderful!", face=()))
    assert "text" in result.per_modality
    assert result.per_modality["text"].source == "text"
    assert result.fused.valence > 0
