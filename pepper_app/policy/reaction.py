"""The reward a person's reaction earns the response before it: what Learn hands the policy.

The score combines the reward sources with the `[reward]` weights: the
circumplex reward of the fused affect that followed the response (weighted by the
estimate's confidence) and, when the person gave one since, their SAM
self-report mapped onto the same circumplex reward (valence and arousal 1..9
rescaled to [-1, 1]; r = sign(V) * min(1, sqrt(V^2 + A^2))).

`reaction` says what the affect part measures. "change" (the default) is the
change in that reward since the affect the response answered: a person's mood
carries over from turn to turn, so its level mostly credits a response for what
came before it. "level" scores the reward itself. "valence-change" scores the
change in the fused valence alone, for people pleased by calm (the circumplex
reward counts arousal as reward too). The measured effect of each is in
CHANGELOG.md and `benchmarks/bench_personalisation.py`.

Pure functions: no state, safe from any thread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

from pepper_app.affect.circumplex import affect_reward
from pepper_app.core.affect_types import FusedAffect
from pepper_app.core.errors import ConfigError
from pepper_app.core.events import SamRating
from pepper_app.core.tables import check_range

Reaction = Literal["change", "level", "valence-change"]
REACTIONS: tuple[str, ...] = get_args(Reaction)


@dataclass(frozen=True)
class RewardConfig:
    """`[reward]`: the weights of the reward sources and what a reaction measures.

    Attributes:
        affect_weight: weight of the fused affect after the response (times its confidence).
        self_report_weight: weight of a SAM self-report given since the response.
        reaction: "change", "level" or "valence-change" (see the module docstring).
    """

    affect_weight: float = 1.0
    self_report_weight: float = 0.5
    reaction: Reaction = "change"

    def validate(self) -> None:
        """Raise `ConfigError` naming the `[reward]` field that is out of range."""
        check_range("[reward]", "affect_weight", self.affect_weight, 0.0, 100.0)
        check_range("[reward]", "self_report_weight", self.self_report_weight, 0.0, 100.0)
        if self.affect_weight + self.self_report_weight <= 0:
            raise ConfigError(
                "[reward]", "affect_weight", self.affect_weight, "at least one weight > 0"
            )


def sam_reward(valence: int, arousal: int) -> float:
    """The circumplex reward of a SAM report.

    Args:
        valence: 1..9, 9 = pleasant (5 is neutral).
        arousal: 1..9, 9 = excited.

    Returns:
        sign(V) * min(1, hypot(V, A)) with V, A rescaled to [-1, 1]; 0 for neutral valence.
    """
    v = (valence - 5) / 4.0
    a = (arousal - 5) / 4.0
    if v == 0:
        return 0.0
    return math.copysign(min(1.0, math.hypot(v, a)), v)


def reaction_value(affect: FusedAffect, reaction: Reaction) -> float:
    """What a reaction is measured on: the fused valence, or its circumplex reward."""
    if reaction == "valence-change":
        return affect.fused.valence
    return affect_reward(affect.fused)


def score_reaction(
    affect: FusedAffect | None,
    before: float | None,
    sam: SamRating | None,
    config: RewardConfig,
) -> float | None:
    """The score of one response from the reaction that followed it.

    Args:
        affect: the fused affect after the response, or None when there is no new one.
        before: `reaction_value` of the affect the response answered (None: 0).
        sam: a self-report given since the response and not yet used, or None.
        config: the weights and the reaction measure.

    Returns:
        The weighted mean of the available sources, or None when none is available
        (no confident affect and no usable self-report): then there is nothing to learn.
    """
    total = 0.0
    weight = 0.0
    if affect is not None and affect.fused.confidence > 0:
        reward = reaction_value(affect, config.reaction)
        if config.reaction != "level":
            reward -= before if before is not None else 0.0
        w = config.affect_weight * affect.fused.confidence
        total += w * reward
        weight += w
    if sam is not None and config.self_report_weight > 0:
        total += config.self_report_weight * sam_reward(sam.valence, sam.arousal)
        weight += config.self_report_weight
    return total / weight if weight > 0 else None
