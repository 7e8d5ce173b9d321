"""Configuration of affect estimation (the `[affect]` table)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from pepper_app.core.affect_types import MODALITIES
from pepper_app.core.errors import ConfigError
from pepper_app.core.tables import check_range


@dataclass(frozen=True)
class AffectConfig:
    """The `[affect]` table: which estimators run and how their readings are fused.

    Attributes:
        fusion: the fusion level ("decision", "feature" or "model").
        text_model: the text model directory (None: the packaged model).
        modalities: the modalities estimated, each one of `MODALITIES`.
        min_confidence: readings below it are left out of the fusion.
        fusion_model: the directory of the fitted fusion (None: the packaged one).
        baseline_frames: frames of a person's face/body that set their neutral baseline.
        remote: a served text model's zenoh endpoint (`pepper-app serve affect`).

    `validate()` raises `ConfigError` naming the field and the expectation.
    """

    fusion: Literal["decision", "feature", "model"] = "decision"
    text_model: Path | None = None
    modalities: tuple[str, ...] = ("text", "face", "body", "voice", "pepper")
    min_confidence: float = 0.05
    fusion_model: Path | None = None
    baseline_frames: int = 60
    remote: str | None = None

    def validate(self) -> None:
        check_range("[affect]", "min_confidence", self.min_confidence, 0.0, 1.0)
        check_range("[affect]", "baseline_frames", self.baseline_frames, 1, None)
        for modality in self.modalities:
            if modality not in MODALITIES:
                raise ConfigError(
                    "[affect]", "modalities", modality, "one of " + ", ".join(MODALITIES)
                )
