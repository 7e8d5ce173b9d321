"""LinksUp: the guard that holds the tree while a link the runtime watches is away.

The runtime (`pepper_app.session.linkwatch`) writes `Perception.paused_by` and
`Perception.link_gone`; here the harness writes them, as the runtime does
between two ticks, and the guard runs above a real Greet on a scripted robot.
"""

from __future__ import annotations

from py_trees.common import Status

from tests.behaviours.conftest import ScriptedRobot

GUARDED_GREETING = (
    '<Sequence name="g" memory="false"><LinksUp name="links"/><Greet name="greet"/></Sequence>'
)


def test_a_paused_link_stops_the_running_leaf_and_it_starts_over_when_back(harness, clock) -> None:
    robot = ScriptedRobot(clock, words_per_s=1.0)
    h = harness(GUARDED_GREETING, robot=robot)
    assert h.tick() == Status.RUNNING and robot.is_speaking()
    h.perception.paused_by["bus peer"] = clock.now()
    for _ in range(20):
        assert h.tick() == Status.RUNNING
    assert not robot.is_speaking(), "the greeting went on while the peer was away"
    assert "bus peer away" in h.node("links").feedback_message
    del h.perception.paused_by["bus peer"]
    assert h.tick() == Status.RUNNING and robot.is_speaking()
    assert h.run() == Status.SUCCESS
    assert h.services.conversation.end_reason is None


def test_a_link_gone_fails_the_guard_at_once(harness, clock) -> None:
    robot = ScriptedRobot(clock, words_per_s=1.0)
    h = harness(GUARDED_GREETING, robot=robot)
    assert h.tick() == Status.RUNNING
    h.perception.paused_by["bus peer"] = clock.now()
    assert h.tick() == Status.RUNNING
    h.perception.link_gone = "bus peer"
    assert h.tick() == Status.FAILURE
    assert not robot.is_speaking()
    assert "bus peer lost" in h.node("links").feedback_message
