"""The hardware abstraction layer: one `Robot` interface, typed events, a factory.

Backends (`sim`, `hardware.naoqi`) implement `Robot`; the runtime only sees this.
"""

from hardware.capabilities import Capabilities
from hardware.errors import (
    BackendUnavailable,
    RobotError,
    RobotNotConnected,
    RobotServiceMissing,
    RobotTimeout,
)
from hardware.robot import Robot, RobotConfig
from pepper_app.core.events import RobotEvent

__all__ = [
    "BackendUnavailable",
    "Capabilities",
    "Robot",
    "RobotConfig",
    "RobotError",
    "RobotEvent",
    "RobotNotConnected",
    "RobotServiceMissing",
    "RobotTimeout",
]
