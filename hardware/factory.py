"""Build a robot by backend name; each backend is imported only when asked for.

A backend pairs its config dataclass with its implementation, so the factory can
validate the `[robot.<backend>]` table before anything connects.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from hardware.errors import BackendUnavailable
from hardware.robot import Robot, RobotConfig
from pepper_app.core.clock import Clock
from pepper_app.core.tables import from_table


@dataclass(frozen=True)
class BackendSpec:
    """Where a backend lives: its robot class and its config class, by module path."""

    module: str
    robot_class: str
    config_module: str
    config_class: str


BACKENDS: dict[str, BackendSpec] = {
    "sim": BackendSpec("sim.robot", "SimRobot", "sim.config", "SimRobotConfig"),
    "naoqi": BackendSpec(
        "hardware.naoqi.robot", "NaoqiRobot", "hardware.naoqi.config", "NaoqiConfig"
    ),
}


def _load(module: str, name: str, backend: str) -> Any:
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError as exc:
        raise BackendUnavailable(
            f"backend '{backend}' cannot be imported ({exc}); is the project installed "
            "with its dependencies (see README set-up)?"
        ) from exc


def _spec(backend: str) -> BackendSpec:
    if backend not in BACKENDS:
        known = ", ".join(sorted(BACKENDS))
        raise BackendUnavailable(f"unknown backend '{backend}': expected one of {known}")
    return BACKENDS[backend]


def config_class(backend: str) -> type[RobotConfig]:
    """The config dataclass of `backend` (its `[robot.<backend>]` table), imported lazily.

    Raises:
        BackendUnavailable: the backend is unknown or its modules cannot be imported.
    """
    spec = _spec(backend)
    cls: type[RobotConfig] = _load(spec.config_module, spec.config_class, backend)
    return cls


def make_config(backend: str, table: dict[str, Any], where: str) -> RobotConfig:
    """Validate a backend's TOML table (`where` names it in errors)."""
    return from_table(config_class(backend), table, where)


def make_robot(backend: str, config: RobotConfig, clock: Clock, **options: Any) -> Robot:
    """Build the backend's robot on `config`, not yet connected.

    Args:
        backend: a key of `BACKENDS`.
        config: the validated `[robot.<backend>]` table (`make_config`).
        clock: the session clock.
        **options: backend-specific constructor keywords (e.g. the NAOqi backend's
            `listen`).

    Raises:
        BackendUnavailable: the backend is unknown or cannot be imported.
    """
    spec = _spec(backend)
    cls: type[Robot] = _load(spec.module, spec.robot_class, backend)
    return cls(config, clock, **options)
