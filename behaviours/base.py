"""The base of every conversation leaf: injected services, perception, robot-error handling.

Lifecycle, as py_trees intends it: `__init__` takes the XML attributes,
`setup(services=...)` receives the robot, estimator, policy and conversation,
`initialise` only marks the leaf fresh, the first `update` calls `begin()` (so
a robot call that fails there becomes FAILURE, not an exception escaping the
tick), later updates call `step()`, and `terminate` cleans up. A `RobotError`
anywhere in `begin`/`step` turns into FAILURE with the reason as feedback, and
becomes the conversation's end reason (unless a guard gave one first). A lost
link (`RobotNotConnected`) is not an error: the leaf stays RUNNING and starts
over once the robot is back; only a link down for `reconnect_wait_s` fails it
("robot disconnected"). Under a RobotConnected guard the guard stops the leaf
first, so this matters for the leaves outside one (greeting, farewell).
"""

from __future__ import annotations

from typing import Any

import py_trees
from py_trees.common import Access, Status
from py_trees.ports import BehaviourWithPorts, NoDataAvailable, PortInformation

from behaviours.services import Services
from hardware.errors import RobotError, RobotNotConnected
from pepper_app.core.conversation import EndReason
from pepper_app.core.perception import PERCEPTION_KEY, Perception


class PepperLeaf(BehaviourWithPorts):
    """Abstract: concrete leaves declare INPUT_PORTS/OUTPUT_PORTS and `step()`."""

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name=name, **kwargs)
        self._services: Services | None = None
        self._runtime_bb: py_trees.blackboard.Client | None = None
        self._fresh = True
        self._link_lost_at: float | None = None

    def setup(self, **kwargs: Any) -> None:
        services = kwargs.get("services")
        if not isinstance(services, Services):
            raise TypeError(f"{self.name}: setup() needs services=Services(...), got {services!r}")
        self._services = services
        self._runtime_bb = self.attach_blackboard_client(name=f"{self.name}/runtime")
        self._runtime_bb.register_key(key=PERCEPTION_KEY, access=Access.READ)

    @property
    def services(self) -> Services:
        if self._services is None:
            raise RuntimeError(f"{self.name}: setup(services=...) was not called")
        return self._services

    @property
    def perception(self) -> Perception:
        """The runtime's Perception, read straight from the blackboard's storage.

        Leaves read it on almost every tick, and the client's checked `get` costs
        far more than the dict lookup. The key stays registered (READ), so the
        tree's declared wiring is unchanged.
        """
        assert self._runtime_bb is not None, "setup() was not called"
        perception = py_trees.blackboard.Blackboard.storage.get(PERCEPTION_KEY)
        if perception is None:
            return self._runtime_bb.get(PERCEPTION_KEY)  # type: ignore[no-any-return]
        return perception  # type: ignore[no-any-return]

    def now(self) -> float:
        return self.services.clock.now()

    def optional_input(self, port: str) -> Any | None:
        """The port's value, or None while nothing has written it (yet)."""
        try:
            return self.get_input(port)
        except NoDataAvailable:
            return None

    def initialise(self) -> None:
        self._fresh = True
        self._link_lost_at = None

    def begin(self) -> Status | None:
        """Start the leaf's work on its first tick; a status ends it at once."""
        return None

    def step(self) -> Status:
        """One tick of work after `begin`; RUNNING until done."""
        return Status.SUCCESS

    def update(self) -> Status:
        if self._link_lost_at is not None and not self.services.robot.is_connected:
            return self._wait_for_link()
        try:
            if self._fresh:
                self._fresh = False
                status = self.begin()
                if status is not None:
                    self._link_lost_at = None
                    return status
            status = self.step()
        except RobotNotConnected:
            if self._link_lost_at is None:
                self._link_lost_at = self.now()
            return self._wait_for_link()
        except RobotError as exc:
            self.feedback_message = f"robot error: {exc}"
            self.services.conversation.end(EndReason.ROBOT_ERROR, str(exc))
            return Status.FAILURE
        self._link_lost_at = None
        return status

    def _wait_for_link(self) -> Status:
        """RUNNING (to start over when the link is back) until the reconnect window ends."""
        assert self._link_lost_at is not None
        down = self.now() - self._link_lost_at
        conversation = self.services.conversation
        if down >= self.services.settings.reconnect_wait_s or (
            conversation.end_reason == EndReason.ROBOT_DISCONNECTED
        ):
            self.feedback_message = f"robot disconnected for {down:.1f} s"
            conversation.end(EndReason.ROBOT_DISCONNECTED)
            return Status.FAILURE
        self._fresh = True
        self.feedback_message = f"robot link lost {down:.1f} s ago; waiting to start over"
        return Status.RUNNING


def ports(**declared: PortInformation) -> dict[str, PortInformation]:
    """Build a port table from keyword arguments: one port per name.

    Example: `INPUT_PORTS = ports(topic=PortInformation(str))`.
    """
    return dict(declared)
