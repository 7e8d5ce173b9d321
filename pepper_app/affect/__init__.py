"""Affect: emotion probabilities on Russell's circumplex, per modality and fused.

Knows nothing of trees, robots or the simulator.
"""

from pepper_app.core.affect_types import EMOTIONS, MODALITIES, Affect, FusedAffect

__all__ = ["EMOTIONS", "MODALITIES", "Affect", "FusedAffect"]
