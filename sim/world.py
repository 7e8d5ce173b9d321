"""The room: a top-down pymunk world with walls, a door, the robot and its visitors.

The people walk in, stay for the conversation and walk out.

The robot perceives a person when they are within `PERCEPTION_RANGE_M` and no
wall blocks the straight line between them (a `segment_query_first` that only
sees walls). Physics advances in fixed steps of 1 / physics_hz; walking people
are steered by setting their velocity toward the next waypoint, so a step costs
one small loop plus one `space.step`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import pymunk

from hardware.world_snapshot import PersonPose, WorldSnapshot

ROOM_W_M = 8.0
ROOM_H_M = 6.0
DOOR_Y_M = (2.4, 3.6)
ROBOT_XY = (6.8, 3.0)
ROBOT_HEADING = math.pi
ROBOT_RADIUS_M = 0.3
HUMAN_RADIUS_M = 0.25
HUMAN_MASS_KG = 70.0
CONVERSATION_DISTANCE_M = 1.2
PERCEPTION_RANGE_M = 3.5
WALK_SPEED_M_S = 1.0
WAYPOINT_TOLERANCE_M = 0.05
DAMPING = 0.2

WALL_CATEGORY = 0b001
ROBOT_CATEGORY = 0b010
HUMAN_CATEGORY = 0b100
_WALLS_ONLY = pymunk.ShapeFilter(mask=WALL_CATEGORY)

Point = tuple[float, float]


class Phase(Enum):
    """Where a visitor is in their visit; GONE is final."""

    OUTSIDE = "outside"
    ENTERING = "entering"
    STAYING = "staying"
    LEAVING = "leaving"
    GONE = "gone"


@dataclass
class Visitor:
    """A person's body in the room and where it is walking to."""

    person_id: str
    body: pymunk.Body
    shape: pymunk.Circle
    phase: Phase = Phase.OUTSIDE
    waypoints: list[Point] = field(default_factory=list)

    @property
    def position(self) -> Point:
        p = self.body.position
        return (float(p.x), float(p.y))


class World:
    """The room and everyone in it; `step()` advances it by one physics step."""

    def __init__(self, physics_hz: float = 60.0, t0: float = 0.0) -> None:
        self.dt = 1.0 / physics_hz
        self.t0 = t0
        self.t = t0
        self.steps = 0
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.damping = DAMPING
        self.walls: list[tuple[float, float, float, float]] = []
        self.visitors: dict[str, Visitor] = {}
        self._moving: list[Visitor] = []
        self._hidden_until: dict[str, float] = {}
        door_lo, door_hi = DOOR_Y_M
        for a, b in (
            ((0.0, 0.0), (ROOM_W_M, 0.0)),
            ((ROOM_W_M, 0.0), (ROOM_W_M, ROOM_H_M)),
            ((ROOM_W_M, ROOM_H_M), (0.0, ROOM_H_M)),
            ((0.0, ROOM_H_M), (0.0, door_hi)),
            ((0.0, door_lo), (0.0, 0.0)),
        ):
            self.add_wall(a, b)
        robot = pymunk.Circle(self.space.static_body, ROBOT_RADIUS_M, offset=ROBOT_XY)
        robot.filter = pymunk.ShapeFilter(categories=ROBOT_CATEGORY)
        self.space.add(robot)

    @property
    def door(self) -> Point:
        return (0.0, sum(DOOR_Y_M) / 2)

    @property
    def conversation_spot(self) -> Point:
        return (ROBOT_XY[0] - CONVERSATION_DISTANCE_M, ROBOT_XY[1])

    def add_wall(self, a: Point, b: Point, thickness_m: float = 0.05) -> None:
        """A static wall segment; it blocks both walking and line of sight."""
        wall = pymunk.Segment(self.space.static_body, a, b, thickness_m)
        wall.filter = pymunk.ShapeFilter(categories=WALL_CATEGORY)
        wall.friction = 0.5
        self.space.add(wall)
        self.walls.append((a[0], a[1], b[0], b[1]))

    def add_visitor(self, person_id: str) -> Visitor:
        """A person waiting outside the door (not in the room until `enter`)."""
        body = pymunk.Body(HUMAN_MASS_KG, math.inf)
        body.position = (self.door[0] - 1.0, self.door[1])
        shape = pymunk.Circle(body, HUMAN_RADIUS_M)
        shape.filter = pymunk.ShapeFilter(categories=HUMAN_CATEGORY)
        shape.friction = 0.5
        self.space.add(body, shape)
        visitor = Visitor(person_id, body, shape)
        self.visitors[person_id] = visitor
        return visitor

    def enter(self, person_id: str) -> None:
        """Walk in through the door to conversation distance in front of the robot."""
        v = self.visitors[person_id]
        if v.phase is not Phase.OUTSIDE:
            return
        inside = (self.door[0] + 0.5, self.door[1])
        self._walk(v, Phase.ENTERING, [inside, self.conversation_spot])

    def leave(self, person_id: str) -> None:
        """Walk back out through the door; the person is gone once outside."""
        v = self.visitors[person_id]
        if v.phase in (Phase.LEAVING, Phase.GONE):
            return
        if v.phase is Phase.OUTSIDE:
            self._finish(v, Phase.GONE)
            return
        inside = (self.door[0] + 0.5, self.door[1])
        outside = (self.door[0] - 1.0, self.door[1])
        self._walk(v, Phase.LEAVING, [inside, outside])

    def place(self, person_id: str, xy: Point) -> None:
        """Put a person at a spot in the room and let them stay there."""
        v = self.visitors[person_id]
        v.body.position = xy
        self._finish(v, Phase.STAYING)
        self.space.reindex_shapes_for_body(v.body)

    def _walk(self, v: Visitor, phase: Phase, waypoints: list[Point]) -> None:
        v.phase = phase
        v.waypoints = waypoints
        if v not in self._moving:
            self._moving.append(v)

    def _finish(self, v: Visitor, phase: Phase) -> None:
        v.phase = phase
        v.waypoints = []
        v.body.velocity = (0.0, 0.0)
        if v in self._moving:
            self._moving.remove(v)
        if phase is Phase.GONE and v.body in self.space.bodies:
            self.space.remove(v.body, v.shape)

    def step(self) -> None:
        for v in list(self._moving):
            x, y = v.body.position
            tx, ty = v.waypoints[0]
            dx, dy = tx - x, ty - y
            dist = math.hypot(dx, dy)
            if dist < WAYPOINT_TOLERANCE_M:
                v.waypoints.pop(0)
                if not v.waypoints:
                    self._finish(v, Phase.STAYING if v.phase is Phase.ENTERING else Phase.GONE)
                continue
            speed = min(WALK_SPEED_M_S, dist / self.dt)
            v.body.velocity = (dx / dist * speed, dy / dist * speed)
        self.space.step(self.dt)
        self.steps += 1
        self.t = self.t0 + self.steps * self.dt

    def distance(self, person_id: str) -> float:
        x, y = self.visitors[person_id].position
        return math.hypot(x - ROBOT_XY[0], y - ROBOT_XY[1])

    def line_of_sight(self, person_id: str) -> bool:
        """True when no wall lies on the straight line from the robot to the person."""
        target = self.visitors[person_id].position
        return self.space.segment_query_first(ROBOT_XY, target, 0.0, _WALLS_ONLY) is None

    def hide(self, person_id: str, duration_s: float) -> None:
        """Keep the person out of the robot's perception for `duration_s` from now.

        It stands for looking away or someone walking between them, wherever they
        stand.
        """
        self._hidden_until[person_id] = self.t + duration_s

    def perceives(self, person_id: str) -> bool:
        v = self.visitors[person_id]
        if v.phase in (Phase.OUTSIDE, Phase.GONE):
            return False
        if self._hidden_until.get(person_id, -math.inf) > self.t:
            return False
        return self.distance(person_id) <= PERCEPTION_RANGE_M and self.line_of_sight(person_id)

    def heading(self, person_id: str) -> float:
        """Where the person faces: along their walk, else toward the robot."""
        v = self.visitors[person_id]
        vx, vy = v.body.velocity
        if math.hypot(vx, vy) > 1e-3:
            return math.atan2(vy, vx)
        x, y = v.position
        return math.atan2(ROBOT_XY[1] - y, ROBOT_XY[0] - x)

    def faces_robot(self, person_id: str) -> bool:
        """Whether the person's face is visible to the robot's camera.

        True when the robot is within 90 degrees of where the person faces.
        """
        x, y = self.visitors[person_id].position
        toward = math.atan2(ROBOT_XY[1] - y, ROBOT_XY[0] - x)
        off = (self.heading(person_id) - toward + math.pi) % (2 * math.pi) - math.pi
        return abs(off) < math.pi / 2

    def snapshot(
        self, t: float, affect: dict[str, tuple[float, float]] | None = None
    ) -> WorldSnapshot:
        people = []
        for pid, v in self.visitors.items():
            if v.phase in (Phase.OUTSIDE, Phase.GONE):
                continue
            x, y = v.position
            va = (affect or {}).get(pid, (0.0, 0.0))
            people.append(
                PersonPose(pid, x, y, self.heading(pid), self.perceives(pid), va[0], va[1])
            )
        return WorldSnapshot(
            t=t,
            robot_x=ROBOT_XY[0],
            robot_y=ROBOT_XY[1],
            robot_heading=ROBOT_HEADING,
            people=tuple(people),
            walls=tuple(self.walls),
        )
