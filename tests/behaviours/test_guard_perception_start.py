"""PersonPresent after a robot restart: the grace waits for the robot's people perception."""

from __future__ import annotations

from py_trees.common import Status

from behaviours.services import LeafSettings
from pepper_app.core.conversation import PersonAbsence
from pepper_app.core.events import ConnectionChanged, PerceptionChanged

from .conftest import Harness, ScriptedRobot

GUARDED = (
    '<Sequence name="s" memory="false"><RobotConnected name="connected"/>'
    '<PersonPresent name="present"/>'
    '<Greet name="greet" text="a b c d e f g h i j k l m n o p q r s t"/></Sequence>'
)


def _restarted(harness, clock, grace_s: float) -> tuple[Harness, ScriptedRobot]:
    """A person engaged, then the robot restarted: link back, perception still starting."""
    robot = ScriptedRobot(clock, words_per_s=1.0)
    robot.arrive()
    h = harness(GUARDED, robot=robot, settings=LeafSettings(person_lost_grace_s=grace_s))
    assert h.tick() == Status.RUNNING and h.node("greet").status == Status.RUNNING
    robot.lose_link()
    robot._events.append(PerceptionChanged(clock.now(), False, "robot link lost"))
    assert h.tick() == Status.RUNNING
    robot.leave()  # the new robot sees nobody yet
    robot._connected = True
    robot._events.append(ConnectionChanged(clock.now(), True, "reconnected"))
    return h, robot


def test_the_grace_does_not_run_while_the_perception_starts(harness, clock) -> None:
    h, robot = _restarted(harness, clock, grace_s=1.0)
    for _ in range(50):  # five times the grace
        assert h.tick() == Status.RUNNING
    assert h.node("greet").status == Status.INVALID  # nobody was prompted meanwhile
    assert "waiting for the robot's people perception" in h.node("present").feedback_message
    assert h.services.conversation.end_reason is None
    robot.arrive()  # the restarted robot's perception reports the person
    robot._events.append(PerceptionChanged(clock.now(), True, "the robot reports people again"))
    assert h.tick() == Status.RUNNING and h.node("greet").status == Status.RUNNING
    phases = [n.phase for n in h.notes if isinstance(n, PersonAbsence)]
    assert phases == ["lost", "back"]


def test_the_grace_counts_from_when_the_perception_runs(harness, clock) -> None:
    h, robot = _restarted(harness, clock, grace_s=1.0)
    for _ in range(30):
        assert h.tick() == Status.RUNNING
    robot._events.append(PerceptionChanged(clock.now(), True, "no people report within 3 s"))
    started = h.ticks
    assert h.run() == Status.FAILURE
    assert 10 <= h.ticks - started <= 12  # the 1 s grace at 10 ticks a second, from the start
    assert h.services.conversation.end_reason == "person left"
    phases = [n.phase for n in h.notes if isinstance(n, PersonAbsence)]
    assert phases == ["lost", "gone"]


def test_no_grace_ends_it_at_once_even_while_the_perception_starts(harness, clock) -> None:
    h, _robot = _restarted(harness, clock, grace_s=0.0)
    assert h.tick() == Status.FAILURE
    assert h.services.conversation.end_reason == "person left"
