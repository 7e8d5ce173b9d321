"""KL-penalty coefficient controllers of lm-human-preferences (Ziegler et al. 2019).

The fixed controller keeps beta constant; the adaptive one nudges beta towards a
target KL with a proportional error clipped to +-0.2.

The adaptive horizon counts PPO updates, not episodes: after each update
beta *= 1 + e / horizon, with e = clip(KL/target - 1, -0.2, 0.2). The paper's
`1 + e * n/horizon` with n episodes per batch is the same law with the horizon
divided by the batch size; counting updates keeps beta's speed independent of the
batch size, which this project keeps small (16) where the paper's was hundreds.
Held at the clip for k updates, beta changes by a factor of (1 +- 0.2/horizon)^k,
so a horizon of h updates lets beta move by up to about e^(+-0.2 k/h): with the
default of `DEFAULT_HORIZON_UPDATES` it can nearly double or halve within a
30-update run, the length of this project's training runs.

Controller states saved before the change hold `horizon` in episodes;
`upgrade_state` converts one given the batch size of the run that saved it, and
`AdaptiveKLController.load_state_dict` refuses one unconverted.
"""

from __future__ import annotations

import math
from typing import Protocol

from pepper_app.core.errors import ConfigError, DataError

DEFAULT_HORIZON_UPDATES = 10.0
"""The adaptive controller's default horizon, in PPO updates."""

MIN_HORIZON_UPDATES = 1.0
"""The shortest horizon: beta then moves by at most 20% per update and stays > 0."""

_CLIP = 0.2
_LEGACY_KEY = "horizon"
_KEY = "horizon_updates"


class KLController(Protocol):
    """The KL penalty coefficient beta (`value`) and how it changes after each update."""

    value: float

    def update(self, current_kl: float) -> None:
        """Adjust beta after one PPO update whose batch's mean per-episode KL was `current_kl`."""

    def state_dict(self) -> dict[str, float]: ...

    def load_state_dict(self, state: dict[str, float]) -> None: ...


def check_horizon(where: str, field: str, horizon: float) -> None:
    """Raise `ConfigError` unless `horizon` is a finite number of PPO updates >= 1.

    A horizon below one update would let one update change beta by more than 20%
    (below 0.2 updates, flip it negative); NaN and infinity are refused too.
    """
    if not (math.isfinite(horizon) and horizon >= MIN_HORIZON_UPDATES):
        raise ConfigError(
            where, field, horizon, f"a finite number of PPO updates >= {MIN_HORIZON_UPDATES:g}"
        )


def upgrade_state(state: dict[str, float], episodes_per_update: int) -> dict[str, float]:
    """A controller state with its horizon in PPO updates, converting an old one in episodes.

    A state saved before the horizon counted updates holds `horizon` (episodes);
    `episodes_per_update` (the batch size of the run that saved it) converts it to
    `horizon_updates` = horizon / episodes_per_update, which keeps that run's beta
    law exactly. A fixed controller's state, or one already in updates, is
    returned unchanged.

    Raises:
        DataError: `episodes_per_update` is below 1.
    """
    if _LEGACY_KEY not in state or _KEY in state:
        return state
    if episodes_per_update < 1:
        raise DataError(
            f"KL controller state: cannot convert an episode horizon with {episodes_per_update} "
            "episodes per update; expected a batch size >= 1"
        )
    upgraded = {k: v for k, v in state.items() if k != _LEGACY_KEY}
    upgraded[_KEY] = float(state[_LEGACY_KEY]) / episodes_per_update
    return upgraded


class FixedKLController:
    """beta stays `value` forever."""

    def __init__(self, value: float) -> None:
        if not value >= 0.0:
            raise ConfigError("KL controller", "beta", value, "a number >= 0")
        self.value = float(value)

    def update(self, current_kl: float) -> None:
        return None

    def state_dict(self) -> dict[str, float]:
        return {"value": self.value}

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.value = float(state["value"])


class AdaptiveKLController:
    """e = clip(KL/target - 1, -0.2, 0.2); beta *= 1 + e / horizon after each PPO update.

    `horizon` counts PPO updates (module docstring): beta rises while the KL is
    above `target`, falls while it is below, by at most a factor 1 +- 0.2/horizon
    per update, and stays > 0.
    """

    def __init__(self, init_value: float, target: float, horizon: float) -> None:
        if not init_value > 0.0:
            raise ConfigError("KL controller", "beta", init_value, "a number > 0")
        if not target > 0.0:
            raise ConfigError("KL controller", "kl_target", target, "a number > 0 (nats)")
        check_horizon("KL controller", "kl_horizon_updates", horizon)
        self.value = float(init_value)
        self.target = float(target)
        self.horizon = float(horizon)

    def update(self, current_kl: float) -> None:
        error = min(max(current_kl / self.target - 1.0, -_CLIP), _CLIP)
        self.value *= 1.0 + error / self.horizon

    def state_dict(self) -> dict[str, float]:
        return {"value": self.value, "target": self.target, _KEY: self.horizon}

    def load_state_dict(self, state: dict[str, float]) -> None:
        """Restore a `state_dict`; convert an episode-horizon one with `upgrade_state` first.

        Raises:
            DataError: the state holds an unconverted episode horizon, or a horizon
                that is not a finite number of updates >= 1.
        """
        if _KEY not in state and _LEGACY_KEY in state:
            raise DataError(
                f"KL controller state: horizon {state[_LEGACY_KEY]!r} counts episodes (saved "
                "before the horizon counted PPO updates); convert it with "
                "pepper_app.policy.kl.upgrade_state(state, batch_size)"
            )
        horizon = float(state[_KEY])
        try:
            check_horizon("KL controller state", _KEY, horizon)
        except ConfigError as exc:
            raise DataError(str(exc)) from exc
        self.value = float(state["value"])
        self.target = float(state["target"])
        self.horizon = horizon
