"""Listen: RUNNING until Heard or timeout; re-prompts up to the configured count; moves on."""

from __future__ import annotations

from collections.abc import Callable

from py_trees.common import Status

from behaviours.listen import REPROMPT
from behaviours.services import LeafSettings
from pepper_app.core.conversation import Said

from .conftest import Harness, ScriptedRobot

LISTEN = (
    '<Sequence name="s" memory="true">'
    '<Greet name="greet" text="Do you like music?"/>'
    '<Listen name="listen" user_text="{said}"/></Sequence>'
)


def test_returns_the_answer(harness: Callable[..., Harness], clock) -> None:
    h = harness(LISTEN, robot=ScriptedRobot(clock, answers=["I love jazz"]))
    assert h.run() == Status.SUCCESS
    listen = h.node("listen")
    assert listen.get_last_output("user_text") == "I love jazz"
    assert h.services.conversation.draft.user_text == "I love jazz"
    assert h.services.conversation.draft.listen_latency_s > 0.9
    assert [n.text for n in h.notes if isinstance(n, Said) and n.speaker == "user"] == [
        "I love jazz"
    ]
    assert h.robot.calls.count("stop_listening") == 1


def test_reprompts_then_takes_the_late_answer(harness: Callable[..., Harness], clock) -> None:
    robot = ScriptedRobot(clock, answers=[None, "Yes, rock"])
    h = harness(LISTEN, robot=robot, settings=LeafSettings(listen_timeout_s=2.0, reprompts=2))
    assert h.run() == Status.SUCCESS
    assert h.node("listen").get_last_output("user_text") == "Yes, rock"
    assert robot.said == ["Do you like music?", f"{REPROMPT} Do you like music?"]


def test_gives_up_after_the_reprompts(harness: Callable[..., Harness], clock) -> None:
    robot = ScriptedRobot(clock)
    h = harness(LISTEN, robot=robot, settings=LeafSettings(listen_timeout_s=2.0, reprompts=2))
    started = clock.now()
    assert h.run() == Status.SUCCESS
    assert h.node("listen").get_last_output("user_text") == ""
    assert sum(s.startswith(REPROMPT) for s in robot.said) == 2
    assert robot.calls.count("listen") == 3
    assert clock.now() - started >= 3 * 2.0
    assert "moving on" in h.node("listen").feedback_message


def test_node_attributes_override_the_config(harness: Callable[..., Harness], clock) -> None:
    body = LISTEN.replace('user_text="{said}"', 'user_text="{said}" timeout_s="1" reprompts="0"')
    robot = ScriptedRobot(clock)
    h = harness(body, robot=robot, settings=LeafSettings(listen_timeout_s=30.0, reprompts=5))
    started = clock.now()
    assert h.run() == Status.SUCCESS
    assert not any(s.startswith(REPROMPT) for s in robot.said)
    assert clock.now() - started < 3.0


def test_running_while_waiting_and_stops_listening_when_preempted(
    harness: Callable[..., Harness], clock
) -> None:
    robot = ScriptedRobot(clock)
    h = harness(LISTEN, robot=robot, settings=LeafSettings(listen_timeout_s=20.0))
    h.run(until=lambda h: h.node("listen").status == Status.RUNNING)
    for _ in range(5):
        assert h.tick() == Status.RUNNING
    assert "listening" in h.node("listen").feedback_message
    h.root.stop(Status.INVALID)
    assert robot.calls[-1] == "stop_listening"


def test_vocabulary_for_word_spotting(harness: Callable[..., Harness], clock) -> None:
    robot = ScriptedRobot(clock, answers=["yes"])
    body = LISTEN.replace('user_text="{said}"', 'user_text="{said}" vocabulary="yes;no"')
    assert harness(body, robot=robot).run() == Status.SUCCESS
    assert robot.vocabularies == [["yes", "no"]]
    free = ScriptedRobot(clock, answers=["hello"])
    assert harness(LISTEN, robot=free).run() == Status.SUCCESS
    assert free.vocabularies == [None]
