"""KL-penalty coefficient controllers of lm-human-preferences (Ziegler et al. 2019).

The fixed controller keeps beta constant; the adaptive one nudges beta towards a
target KL with a proportional error clipped to +-0.2, scaled by how many episodes
the step saw relative to the horizon, so beta moves slowly and smoothly.
"""

from __future__ import annotations

from typing import Protocol

from pepper_app.errors import ConfigError


class KLController(Protocol):
    """The KL penalty coefficient beta (`value`) and how it changes after each batch."""

    value: float

    def update(self, current_kl: float, n_steps: int) -> None:
        """Adjust beta after a batch whose mean per-episode KL was `current_kl`."""

    def state_dict(self) -> dict[str, float]: ...

    def load_state_dict(self, state: dict[str, float]) -> None: ...


class FixedKLController:
    """beta stays `value` forever."""

    def __init__(self, value: float) -> None:
        if not value >= 0.0:
            raise ConfigError("KL controller", "beta", value, "a number >= 0")
        self.value = float(value)

    def update(self, current_kl: float, n_steps: int) -> None:
        return None

    def state_dict(self) -> dict[str, float]:
        return {"value": self.value}

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.value = float(state["value"])


class AdaptiveKLController:
    """e = clip(KL/target - 1, -0.2, 0.2); beta *= 1 + e * n/horizon."""

    def __init__(self, init_value: float, target: float, horizon: float) -> None:
        if not init_value > 0.0:
            raise ConfigError("KL controller", "beta", init_value, "a number > 0")
        if not target > 0.0:
            raise ConfigError("KL controller", "kl_target", target, "a number > 0 (nats)")
        if not horizon > 0.0:
            raise ConfigError("KL controller", "kl_horizon", horizon, "a number > 0 (episodes)")
        self.value = float(init_value)
        self.target = float(target)
        self.horizon = float(horizon)

    def update(self, current_kl: float, n_steps: int) -> None:
        error = min(max(current_kl / self.target - 1.0, -0.2), 0.2)
        self.value *= 1.0 + error * n_steps / self.horizon

    def state_dict(self) -> dict[str, float]:
        return {"value": self.value, "target": self.target, "horizon": self.horizon}

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.value = float(state["value"])
        self.target = float(state["target"])
        self.horizon = float(state["horizon"])
