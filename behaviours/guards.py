"""Guards: conditions re-checked every tick above the conversation (memory=False).

Placed first in a `memory=False` sequence (the eternal-guard idiom), each one
pre-empts whatever turn is running the tick it fails (RobotConnected: also
while it waits for a lost link), and records why.
"""

from typing import Any

from py_trees.common import Status

from behaviours.base import PepperLeaf, ports
from pepper_app.core.conversation import EndReason, PersonAbsence


class PersonPresent(PepperLeaf, register=False):
    """SUCCESS while the engaged person is perceived; RUNNING while they are briefly unseen.

    A person who looks away, is occluded or is re-detected after a robot restart
    has not left: while nobody is perceived for less than `grace_s` (default:
    `[runtime] person_lost_grace_s`) the guard returns RUNNING, which in its
    `memory="false"` sequence stops the running turn (no prompting an empty
    room) and holds the tree. When someone is perceived again (the perception
    engages whoever arrives) the guard succeeds and the conversation resumes
    with the same user, in a fresh turn. The unseen time counts from the latest
    of the tick the person was first missed, the last reconnection of the robot
    link and the last time the robot's people perception started reporting
    (`PerceptionChanged`); while the backend says that perception is still
    starting (a restarted robot), the guard holds without counting, so the
    grace after a robot restart starts when the robot can see people again (the
    backend bounds that wait). Past the grace the conversation ends as "person
    left"; once it has, no guard waits again. A grace of 0 ends it the first
    tick nobody is seen, start-up or not. Each absence is noted
    (`PersonAbsence`: lost, then back or gone) for the store and the recording.
    """

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports()

    def __init__(self, name: str, grace_s: float | None = None, **kwargs: Any) -> None:
        super().__init__(name=name, **kwargs)
        if grace_s is not None and grace_s < 0:
            raise ValueError(f"grace_s={grace_s}: expected a number >= 0")
        self.grace_s = grace_s
        self._missed_at: float | None = None
        self._missed: str = ""
        self._gone = False

    @property
    def window_s(self) -> float:
        return self.services.settings.person_lost_grace_s if self.grace_s is None else self.grace_s

    def update(self) -> Status:
        perception = self.perception
        conversation = self.services.conversation
        if self._gone or conversation.end_reason == EndReason.PERSON_LEFT:
            self.feedback_message = "the person left"
            return Status.FAILURE
        now = self.now()
        if perception.person_present:
            engaged = perception.engaged or ""
            if self._missed_at is not None:
                unseen = now - self._missed_at
                conversation.note(PersonAbsence(now, "back", engaged, unseen))
                self.feedback_message = f"{engaged} back after {unseen:.1f} s unseen"
                self._missed_at = None
            else:
                self.feedback_message = f"{engaged} is here"
            return Status.SUCCESS
        grace = self.window_s
        if self._missed_at is None:
            self._missed_at = now
            self._missed = perception.engaged or ""
            if grace > 0:
                conversation.note(PersonAbsence(now, "lost", self._missed, 0.0))
        who = self._missed or "the person"
        if grace > 0 and not perception.perceiving:
            self.feedback_message = f"{who} unseen; waiting for the robot's people perception"
            return Status.RUNNING
        starts = (perception.connected_at, perception.perceiving_at)
        since = max([self._missed_at, *(t for t in starts if t is not None)])
        unseen = now - since
        if unseen >= grace:
            if grace > 0:
                conversation.note(PersonAbsence(now, "gone", self._missed, now - self._missed_at))
            conversation.end(EndReason.PERSON_LEFT)
            self._gone = True
            self.feedback_message = "the person left"
            return Status.FAILURE
        self.feedback_message = f"{who} unseen {unseen:.1f} s; waiting up to {grace:g} s"
        return Status.RUNNING


class RobotConnected(PepperLeaf, register=False):
    """SUCCESS while the link to the robot is up; RUNNING while it is being waited for.

    On a lost link (or a drop and reconnection between two ticks) the guard
    returns RUNNING, which in its `memory="false"` sequence stops the running
    turn (speech and listening are stopped, the unfinished draft is dropped,
    completed turns stay committed) and holds the tree there. When the backend
    reconnects the guard succeeds again and the conversation resumes with a
    fresh turn. Only a link down for `wait_s` (default: `[runtime]
    reconnect_wait_s`) ends the conversation, as "robot disconnected"; after
    that no guard waits again.
    A link that keeps dropping ends it the same way: `MAX_LOSSES` losses without a
    turn completed between them.
    """

    MAX_LOSSES = 5

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports()

    def __init__(self, name: str, wait_s: float | None = None, **kwargs: Any) -> None:
        super().__init__(name=name, **kwargs)
        if wait_s is not None and wait_s < 0:
            raise ValueError(f"wait_s={wait_s}: expected a number >= 0")
        self.wait_s = wait_s
        self._lost_at: float | None = None
        self._losses_seen: int | None = None
        self._progress: tuple[int, int] = (0, 0)  # (turns completed, losses since then)

    @property
    def window_s(self) -> float:
        return self.services.settings.reconnect_wait_s if self.wait_s is None else self.wait_s

    def update(self) -> Status:
        perception = self.perception
        losses = perception.link_losses
        if self._losses_seen is None:
            self._losses_seen = losses
        up = perception.connected and self.services.robot.is_connected
        if up and losses == self._losses_seen:
            if self._lost_at is not None:
                self.feedback_message = f"link back after {self.now() - self._lost_at:.1f} s"
                self._lost_at = None
            else:
                self.feedback_message = "connected"
            return Status.SUCCESS
        new_losses = losses - self._losses_seen
        self._losses_seen = losses
        now = self.now()
        if self._lost_at is None:
            self._lost_at = now
        down = now - self._lost_at
        conversation = self.services.conversation
        completed, since = self._progress
        since = since + new_losses if completed == conversation.completed else new_losses
        self._progress = (conversation.completed, since)
        if since >= self.MAX_LOSSES:
            # A link that keeps dropping cuts every turn: the conversation would never move on.
            conversation.end(EndReason.ROBOT_DISCONNECTED)
            self.feedback_message = f"link lost {since} times without a turn completing"
            return Status.FAILURE
        if down >= self.window_s or conversation.end_reason == EndReason.ROBOT_DISCONNECTED:
            conversation.end(EndReason.ROBOT_DISCONNECTED)
            self.feedback_message = f"robot disconnected for {down:.1f} s"
            return Status.FAILURE
        self.feedback_message = f"link lost {down:.1f} s ago; waiting up to {self.window_s:g} s"
        return Status.RUNNING


class LinksUp(PepperLeaf, register=False):
    """SUCCESS while the links the conversation pauses for are up; RUNNING while one is away.

    The runtime watches the links a session needs beside the robot's
    (`pepper_app.session.linkwatch`). While one whose loss pauses the conversation (a
    required bus peer: `[bus] require_peers`) is away, the runtime lists it in
    `Perception.paused_by`, and this guard returns RUNNING, which in its
    `memory="false"` sequence stops the running turn and holds the tree, as
    RobotConnected does for the robot link. When the link is back the guard
    succeeds and the conversation resumes with a fresh turn. The bounded wait
    is the runtime's, not this guard's: past it the runtime ends the
    conversation and names the link in `Perception.link_gone`, and this guard
    fails, so the tree skips to its farewell (a tree without this guard is
    stopped by the runtime shortly after).
    """

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports()

    def update(self) -> Status:
        perception = self.perception
        if perception.link_gone is not None:
            self.feedback_message = f"{perception.link_gone} lost: ending the conversation"
            return Status.FAILURE
        paused = perception.paused_by
        if not paused:
            self.feedback_message = "links up"
            return Status.SUCCESS
        now = self.now()
        self.feedback_message = (
            "; ".join(f"{link} away {now - lost:.1f} s" for link, lost in paused.items())
            + ": pausing"
        )
        return Status.RUNNING


class TurnBudget(PepperLeaf, register=False):
    """SUCCESS while turns remain in the session's budget (`--turns`)."""

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports()

    def update(self) -> Status:
        conversation = self.services.conversation
        if conversation.turns_left > 0:
            self.feedback_message = f"{conversation.turns_left} of {conversation.budget} turns left"
            return Status.SUCCESS
        conversation.end(EndReason.TURN_BUDGET)
        self.feedback_message = f"all {conversation.budget} turns done"
        return Status.FAILURE
