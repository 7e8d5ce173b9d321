"""`build_estimator`: the affect estimator the EstimateAffect leaf calls every turn.

It reads every modality the turn carries (text through AFFECT-TEXT's
`TextAffectModel`, face/body/voice through their feature estimators with
per-user baselines, Pepper's own estimates as given) and fuses them with the
strategy `AffectConfig.fusion` names. A modality that is missing, broken or
raises is left out with a warning: the conversation goes on with the others.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from pepper_app.affect.base import AffectEstimator, TurnObservations
from pepper_app.affect.body import BodyAffectEstimator
from pepper_app.affect.config import AffectConfig
from pepper_app.affect.face import FaceAffectEstimator
from pepper_app.affect.fusion import DecisionFusion, Fusion, build_fusion, usable
from pepper_app.affect.modality import ModalityEstimator, ModalityReading, make_affect
from pepper_app.affect.voice import VoiceAffectEstimator
from pepper_app.core.affect_types import Affect, FusedAffect
from pepper_app.core.errors import PepperAppError

log = logging.getLogger(__name__)


class TextModel(Protocol):
    """What the estimator needs of a text model (`pepper_app.affect.text.TextAffectModel`)."""

    def predict(
        self, texts: Sequence[str], contexts: Sequence[Sequence[str]] | None = None
    ) -> list[Affect]: ...


def load_text_model(config: AffectConfig) -> TextModel | None:
    """The configured text model, or None (with a warning) when the default cannot load.

    An explicitly configured `text_model` directory that fails to load is the
    user's error and raises; the shipped default missing only drops the text.
    """
    if config.text_model is not None:
        from pepper_app.affect.text import TextAffectModel

        return TextAffectModel.load(config.text_model)
    try:
        from pepper_app.affect.text import TextAffectModel

        return TextAffectModel.load_default()
    except (ImportError, OSError, PepperAppError) as exc:
        log.warning("text affect unavailable, estimating without it: %s", exc)
        return None


def pepper_reading(estimates: Sequence[Affect]) -> ModalityReading | None:
    """Pepper's own estimates of the turn, confidence-weighted into one reading."""
    good = [a for a in estimates if usable("pepper", ModalityReading(affect=a))]
    weights = np.array([a.confidence for a in good])
    if not good or weights.sum() <= 0:
        return None
    probs = np.average([a.probs for a in good], axis=0, weights=weights)
    valence = float(np.average([a.valence for a in good], weights=weights))
    arousal = float(np.average([a.arousal for a in good], weights=weights))
    return ModalityReading(
        affect=make_affect(probs, valence, arousal, float(weights.max()), "pepper")
    )


class MultimodalEstimator(AffectEstimator):
    """Reads each configured modality of a turn and fuses what was usable."""

    def __init__(
        self,
        config: AffectConfig,
        fusion: Fusion,
        *,
        text_model: TextModel | None,
        readers: Mapping[str, ModalityEstimator] | None = None,
    ) -> None:
        self.config = config
        self.fusion = fusion
        self.text_model = text_model
        self.readers: dict[str, ModalityEstimator] = dict(
            readers
            if readers is not None
            else {
                "face": FaceAffectEstimator(baseline_frames=config.baseline_frames),
                "body": BodyAffectEstimator(baseline_frames=config.baseline_frames),
                "voice": VoiceAffectEstimator(),
            }
        )
        self._fallback = DecisionFusion()

    def read(self, obs: TurnObservations) -> dict[str, ModalityReading]:
        """Each configured modality's usable, confident-enough reading of the turn."""
        readings: dict[str, ModalityReading] = {}
        for modality in self.config.modalities:
            try:
                reading = self._read(modality, obs)
            except Exception:
                log.warning("%s affect failed on this turn, ignored", modality, exc_info=True)
                continue
            if reading is None or not usable(modality, reading):
                continue
            if reading.affect.confidence < self.config.min_confidence:
                log.debug("%s reading below min_confidence, left out", modality)
                continue
            readings[modality] = reading
        return readings

    def _read(self, modality: str, obs: TurnObservations) -> ModalityReading | None:
        if modality == "text":
            if self.text_model is None or obs.text is None or not obs.text.strip():
                return None
            (affect,) = self.text_model.predict([obs.text])
            return ModalityReading(affect=affect)
        if modality == "pepper":
            return pepper_reading(obs.pepper)
        frames: Any = getattr(obs, modality)
        if not frames:
            return None
        return self.readers[modality].read(frames, obs.user_id)

    def estimate(self, obs: TurnObservations) -> FusedAffect:
        readings = self.read(obs)
        try:
            fused = self.fusion.fuse(readings)
        except Exception:
            log.warning("%s fusion failed, using decision fusion", self.fusion.kind, exc_info=True)
            fused = self._fallback.fuse(readings)
        return FusedAffect(fused=fused, per_modality={m: r.affect for m, r in readings.items()})


def build_estimator(
    config: AffectConfig, *, text_model: TextModel | None = None
) -> MultimodalEstimator:
    """The estimator `config` describes; pass `text_model` to share an already loaded one."""
    if text_model is None and "text" in config.modalities:
        text_model = load_text_model(config)
    return MultimodalEstimator(
        config, build_fusion(config.fusion, config.fusion_model), text_model=text_model
    )
