"""Both KL controllers on hand-computed updates (lm-human-preferences' formulas).

The adaptive horizon counts PPO updates: beta *= 1 + clip(KL/target - 1, +-0.2) / H
after each update, so at the default H a README-length run (30 updates) can move
beta by up to 1.02^30 = 1.81x up or 0.98^30 = 0.545x down.
"""

from __future__ import annotations

import itertools
import math

import pytest

from pepper_app.core.errors import ConfigError, DataError
from pepper_app.policy.kl import (
    DEFAULT_HORIZON_UPDATES,
    AdaptiveKLController,
    FixedKLController,
    upgrade_state,
)
from pepper_app.policy.ppo import PPOConfig, make_kl_controller

RUN_UPDATES = 30  # the length of the README's PPO runs


def test_fixed_controller_never_moves() -> None:
    ctl = FixedKLController(0.2)
    ctl.update(100.0)
    ctl.update(0.0)
    assert ctl.value == 0.2


@pytest.mark.parametrize(
    ("kl", "expected"),
    [
        (12.0, 0.1 * (1 + 0.2 / 10)),  # error 1.0 clipped to +0.2
        (3.0, 0.1 * (1 - 0.2 / 10)),  # error -0.5 clipped to -0.2
        (6.6, 0.1 * (1 + 0.1 / 10)),  # error 0.1 inside the clip
        (6.0, 0.1),
    ],
)
def test_adaptive_controller_by_hand(kl: float, expected: float) -> None:
    ctl = AdaptiveKLController(0.1, target=6.0, horizon=10)
    ctl.update(kl)
    assert ctl.value == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    ("kl", "at_least", "at_most"),
    [
        (12.0, 1.80, 1.82),  # held at the +0.2 clip: 1.02^30 = 1.811
        (6.6, 1.34, 1.35),  # error +0.1: 1.01^30 = 1.348
        (3.0, 0.54, 0.55),  # held at the -0.2 clip: 0.98^30 = 0.545
        (0.0, 0.54, 0.55),  # no KL at all: the same clip
    ],
)
def test_default_beta_moves_towards_the_target_within_a_short_run(
    kl: float, at_least: float, at_most: float
) -> None:
    """With the default horizon, 30 updates off target move beta by the stated factor.

    Up while the KL is above the target, down while below, one step at a time.
    """
    config = PPOConfig(kl="adaptive", beta=0.1, kl_target=6.0)
    ctl = make_kl_controller(config)
    betas = [ctl.value]
    for _ in range(RUN_UPDATES):
        ctl.update(kl)
        betas.append(ctl.value)
    ratio = betas[-1] / betas[0]
    assert at_least <= ratio <= at_most
    steps = [b - a for a, b in itertools.pairwise(betas)]
    assert all(s > 0 for s in steps) if kl > 6.0 else all(s < 0 for s in steps)


def test_the_batch_size_does_not_change_how_fast_beta_moves() -> None:
    small = make_kl_controller(PPOConfig(kl="adaptive", beta=0.1, batch_size=4))
    large = make_kl_controller(PPOConfig(kl="adaptive", beta=0.1, batch_size=512, minibatches=1))
    for _ in range(5):
        small.update(20.0)
        large.update(20.0)
    assert small.value == large.value == pytest.approx(0.1 * 1.02**5)


def test_adaptive_controller_state_round_trips() -> None:
    ctl = AdaptiveKLController(0.1, target=6.0, horizon=50)
    ctl.update(20.0)
    other = AdaptiveKLController(1.0, target=1.0, horizon=1)
    other.load_state_dict(ctl.state_dict())
    ctl.update(1.0)
    other.update(1.0)
    assert other.value == ctl.value
    assert other.horizon == 50.0


def test_an_episode_horizon_state_is_refused_until_converted() -> None:
    """A state saved when the horizon counted episodes: 10,000 episodes at batch 16."""
    legacy = {"value": 0.1, "target": 6.0, "horizon": 10_000.0}
    ctl = AdaptiveKLController(0.1, target=6.0, horizon=DEFAULT_HORIZON_UPDATES)
    with pytest.raises(DataError, match="counts episodes"):
        ctl.load_state_dict(legacy)
    upgraded = upgrade_state(legacy, episodes_per_update=16)
    assert upgraded == {"value": 0.1, "target": 6.0, "horizon_updates": 625.0}
    ctl.load_state_dict(upgraded)
    ctl.update(12.0)
    # the old law on one batch of 16 episodes: 1 + 0.2 * 16 / 10,000
    assert ctl.value == pytest.approx(0.1 * (1 + 0.2 * 16 / 10_000), rel=1e-12)
    assert upgrade_state({"value": 0.3}, 16) == {"value": 0.3}
    assert upgrade_state(upgraded, 16) is upgraded


def test_a_saved_config_with_an_episode_horizon_converts() -> None:
    saved = PPOConfig(batch_size=16).to_dict()
    del saved["kl_horizon_updates"]
    saved["kl_horizon"] = 10_000.0
    config = PPOConfig.from_dict(saved)
    assert config.kl_horizon_updates == 625.0
    assert PPOConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ConfigError, match="kl_horizon"):
        PPOConfig.from_dict({**config.to_dict(), "kl_horizon": 10_000.0})
    with pytest.raises(ConfigError, match="kl_horizont"):
        PPOConfig.from_dict({"kl_horizont": 3.0})


@pytest.mark.parametrize("horizon", [0.0, -5.0, 0.5, math.nan, math.inf])
def test_a_horizon_that_is_not_a_number_of_updates_is_refused(horizon: float) -> None:
    with pytest.raises(ConfigError, match="kl_horizon_updates"):
        PPOConfig(kl_horizon_updates=horizon).validate()
    with pytest.raises(ConfigError, match="kl_horizon_updates"):
        AdaptiveKLController(0.1, target=6.0, horizon=horizon)
    ctl = AdaptiveKLController(0.1, target=6.0, horizon=10)
    with pytest.raises(DataError, match="horizon_updates"):
        ctl.load_state_dict({"value": 0.1, "target": 6.0, "horizon_updates": horizon})


def test_bad_controller_settings_name_the_field() -> None:
    with pytest.raises(ConfigError, match="kl_target"):
        AdaptiveKLController(0.1, target=0.0, horizon=10)
    with pytest.raises(ConfigError, match="beta"):
        FixedKLController(-1.0)
