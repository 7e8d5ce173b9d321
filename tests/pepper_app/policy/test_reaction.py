"""Reaction scoring without a tree: SAM's circumplex reward, the three reaction measures,
the weighting by confidence and by source, and the [reward] validation."""

from __future__ import annotations

import pytest

from pepper_app.affect.circumplex import affect_reward
from pepper_app.core.affect_types import Affect, FusedAffect
from pepper_app.core.errors import ConfigError
from pepper_app.core.events import SamRating
from pepper_app.policy.reaction import RewardConfig, reaction_value, sam_reward, score_reaction


def _fused(valence: float, arousal: float, confidence: float = 1.0) -> FusedAffect:
    probs = (0.1, 0.1, 0.1, 0.4, 0.1, 0.1, 0.1)  # joy-leaning, normalised
    affect = Affect(probs=probs, valence=valence, arousal=arousal, confidence=confidence)
    return FusedAffect(fused=affect, per_modality={"text": affect})


def test_sam_reward_is_the_circumplex_reward_of_the_rescaled_ratings() -> None:
    assert sam_reward(5, 9) == 0.0
    assert sam_reward(9, 5) == pytest.approx(1.0)
    assert sam_reward(1, 5) == pytest.approx(-1.0)
    assert sam_reward(7, 3) == pytest.approx((0.5**2 + 0.5**2) ** 0.5)
    assert sam_reward(9, 9) == 1.0  # capped


def test_change_scores_how_much_the_reward_moved_and_level_the_reward_itself() -> None:
    after = _fused(0.6, 0.2)
    before = reaction_value(_fused(-0.2, 0.1), "change")
    change = score_reaction(after, before, None, RewardConfig(reaction="change"))
    level = score_reaction(after, before, None, RewardConfig(reaction="level"))
    assert change == pytest.approx(affect_reward(after.fused) - before)
    assert level == pytest.approx(affect_reward(after.fused))


def test_valence_change_ignores_arousal() -> None:
    calm, excited = _fused(0.5, -0.8), _fused(0.5, 0.8)
    config = RewardConfig(reaction="valence-change")
    assert score_reaction(calm, 0.1, None, config) == pytest.approx(0.4)
    assert score_reaction(excited, 0.1, None, config) == pytest.approx(0.4)


def test_sources_are_weighted_and_affect_by_its_confidence() -> None:
    affect = _fused(0.8, 0.0, confidence=0.5)
    sam = SamRating(0.0, "p1", 1, 5)  # reward -1
    config = RewardConfig(affect_weight=1.0, self_report_weight=0.5, reaction="level")
    expected = (0.5 * affect_reward(affect.fused) + 0.5 * -1.0) / (0.5 + 0.5)
    assert score_reaction(affect, None, sam, config) == pytest.approx(expected)


def test_no_confident_affect_and_no_rating_is_nothing_to_learn_from() -> None:
    config = RewardConfig()
    assert score_reaction(None, 0.3, None, config) is None
    assert score_reaction(_fused(0.9, 0.1, confidence=0.0), 0.3, None, config) is None
    assert score_reaction(None, None, SamRating(0.0, "p", 9, 5), config) == pytest.approx(1.0)
    no_sam = RewardConfig(self_report_weight=0.0)
    assert score_reaction(None, None, SamRating(0.0, "p", 9, 5), no_sam) is None


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"affect_weight": -1.0}, "affect_weight"),
        ({"self_report_weight": 101.0}, "self_report_weight"),
        ({"affect_weight": 0.0, "self_report_weight": 0.0}, "affect_weight"),
    ],
)
def test_bad_weights_name_the_field(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError, match=rf"\[reward\].*{field}"):
        RewardConfig(**kwargs).validate()  # type: ignore[arg-type]
