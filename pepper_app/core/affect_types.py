"""The `Affect` value every modality, the fusion and the reward speak.

Emotions are MELD's seven classes in the fixed order `EMOTIONS`; valence and
arousal live in [-1, 1] (the circumplex, NRC-VAD rescaled 2x-1); confidence in
[0, 1] says how much a fusion should trust this estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

EMOTIONS: tuple[str, ...] = ("neutral", "joy", "surprise", "anger", "sadness", "disgust", "fear")
MODALITIES: tuple[str, ...] = ("text", "face", "body", "voice", "pepper")


@dataclass(frozen=True)
class Affect:
    """One affect estimate from one source (a modality, or the fusion)."""

    probs: tuple[float, ...]
    valence: float
    arousal: float
    confidence: float
    source: str = "fused"

    def __post_init__(self) -> None:
        if len(self.probs) != len(EMOTIONS):
            raise ValueError(f"Affect.probs needs {len(EMOTIONS)} values, got {len(self.probs)}")
        for name in ("valence", "arousal", "confidence"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"Affect.{name} must be finite, got {value}")

    @property
    def emotion(self) -> str:
        """The most probable emotion."""
        return EMOTIONS[max(range(len(self.probs)), key=self.probs.__getitem__)]

    def prob(self, emotion: str) -> float:
        return self.probs[EMOTIONS.index(emotion)]

    def to_dict(self) -> dict[str, object]:
        return {
            "source": self.source,
            "emotion": self.emotion,
            "probs": dict(zip(EMOTIONS, self.probs, strict=True)),
            "valence": self.valence,
            "arousal": self.arousal,
            "confidence": self.confidence,
        }

    @staticmethod
    def neutral(source: str = "fused", confidence: float = 0.0) -> Affect:
        probs = tuple(1.0 if e == "neutral" else 0.0 for e in EMOTIONS)
        return Affect(probs, 0.0, 0.0, confidence, source)


@dataclass(frozen=True)
class FusedAffect:
    """The fused estimate with the per-modality estimates it was made from."""

    fused: Affect
    per_modality: dict[str, Affect] = field(default_factory=dict)
