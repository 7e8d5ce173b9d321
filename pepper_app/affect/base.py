"""The interface between observations and an `Affect` estimate.

`AffectEstimator` is what the EstimateAffect leaf calls each turn; implementations
(rule-based from the observations, MiniLM text model, fusion) live beside it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field

from pepper_app.core.affect_types import Affect, FusedAffect
from pepper_app.core.observations import BodyObservation, FaceObservation, VoiceObservation


@dataclass(frozen=True)
class TurnObservations:
    """Everything perceived about the user during one turn."""

    text: str | None = None
    face: Sequence[FaceObservation] = field(default_factory=tuple)
    body: Sequence[BodyObservation] = field(default_factory=tuple)
    voice: Sequence[VoiceObservation] = field(default_factory=tuple)
    pepper: Sequence[Affect] = field(default_factory=tuple)
    user_id: str = "anonymous"


class AffectEstimator(ABC):
    """Turns one turn's observations into a fused affect estimate."""

    @abstractmethod
    def estimate(self, obs: TurnObservations) -> FusedAffect:
        """Estimate the user's affect; never raises on missing or odd modalities."""
