"""A 2D picture of the robot's surroundings, for visualisation only.

Backends that know the room (the simulator, the emulator backed by it) return one
from `Robot.world_snapshot()`; a real robot returns None.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class PersonPose:
    """One person in the room: metres and radians in the world frame, affect in [-1, 1]."""

    person_id: str
    x: float
    y: float
    heading: float
    perceived: bool
    valence: float = 0.0
    arousal: float = 0.0


@dataclass(frozen=True)
class WorldSnapshot:
    """The room at time `t`: the robot's pose, the people, walls as (x0, y0, x1, y1)."""

    t: float
    robot_x: float
    robot_y: float
    robot_heading: float
    people: tuple[PersonPose, ...] = ()
    walls: tuple[tuple[float, float, float, float], ...] = field(default_factory=tuple)
