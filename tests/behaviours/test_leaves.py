"""Greet, PromptTopic, Speak, Express, SelfReport, Farewell, the guards and WaitForPerson."""

from __future__ import annotations

from py_trees.common import Status

from behaviours.express import colour_of
from behaviours.services import LeafSettings
from pepper_app.core.affect_types import Affect
from pepper_app.core.conversation import ANONYMOUS, PersonAbsence
from pepper_app.policy.topic_choice import mentioned_topics

from .conftest import ScriptedRobot


def test_wait_for_person_then_greet(harness, clock) -> None:
    body = (
        '<Sequence name="s" memory="true"><WaitForPerson name="wait" person_id="{who}"/>'
        '<Greet name="greet"/></Sequence>'
    )
    robot = ScriptedRobot(clock)
    h = harness(body, robot=robot)
    h.services.conversation.user_id = ANONYMOUS
    for _ in range(10):
        assert h.tick() == Status.RUNNING
    assert "waiting" in h.node("wait").feedback_message
    robot.arrive("bob")
    assert h.run() == Status.SUCCESS
    assert h.node("wait").get_last_output("person_id") == "bob"
    assert h.services.conversation.user_id == "bob"
    assert robot.said == ["Hello! I am Pepper. It is nice to meet you."]
    assert "gesture:hey" in robot.calls


def test_a_configured_user_id_is_kept(harness, clock) -> None:
    robot = ScriptedRobot(clock)
    robot.arrive("7")
    h = harness('<WaitForPerson name="wait" person_id="{who}"/>', robot=robot)
    assert h.run() == Status.SUCCESS
    assert h.services.conversation.user_id == "ann"


def test_nobody_comes(harness, clock) -> None:
    h = harness(
        '<WaitForPerson name="wait" person_id="{who}"/>',
        settings=LeafSettings(wait_for_person_s=2.0),
    )
    assert h.run() == Status.FAILURE
    assert h.services.conversation.end_reason == "nobody came"


def test_speak_runs_until_done_and_stops_when_preempted(harness, clock) -> None:
    body = (
        '<Sequence name="s" memory="true"><Greet name="greet" '
        'text="one two three four five six seven eight nine ten"/></Sequence>'
    )
    robot = ScriptedRobot(clock, words_per_s=2.0)
    h = harness(body, robot=robot)
    for _ in range(20):
        assert h.tick() == Status.RUNNING
    assert "saying" in h.node("greet").feedback_message
    h.root.stop(Status.INVALID)
    assert robot.calls[-1] == "stop"


def test_guards_preempt_and_record_why(harness, clock) -> None:
    body = (
        '<Sequence name="s" memory="false"><PersonPresent name="present"/>'
        '<RobotConnected name="connected"/>'
        '<Greet name="greet" text="a b c d e f g h i j k l m n o p"/></Sequence>'
    )
    robot = ScriptedRobot(clock, words_per_s=1.0)
    robot.arrive()
    h = harness(body, robot=robot, settings=LeafSettings(person_lost_grace_s=0.0))
    for _ in range(5):
        assert h.tick() == Status.RUNNING
    robot.leave()
    assert h.tick() == Status.FAILURE
    assert h.node("greet").status == Status.INVALID
    assert robot.calls[-1] == "stop"
    assert h.services.conversation.end_reason == "person left"


def test_person_present_pauses_within_the_grace_then_gives_up(harness, clock) -> None:
    body = (
        '<Sequence name="s" memory="false"><PersonPresent name="present"/>'
        '<Greet name="greet" text="a b c d e f g h i j k l m n o p q r s t"/></Sequence>'
    )
    robot = ScriptedRobot(clock, words_per_s=1.0)
    robot.arrive()
    h = harness(body, robot=robot, settings=LeafSettings(person_lost_grace_s=1.0))
    assert h.tick() == Status.RUNNING
    robot.leave()
    assert h.tick() == Status.RUNNING  # paused: the greeting is stopped, nobody is prompted
    assert h.node("greet").status == Status.INVALID and robot.calls[-1] == "stop"
    assert "unseen" in h.node("present").feedback_message
    robot.arrive()
    assert h.tick() == Status.RUNNING and h.node("greet").status == Status.RUNNING
    assert h.services.conversation.end_reason is None
    robot.leave()
    assert h.run() == Status.FAILURE
    assert 10 <= h.ticks <= 15
    assert h.services.conversation.end_reason == "person left"
    phases = [n.phase for n in h.notes if isinstance(n, PersonAbsence)]
    assert phases == ["lost", "back", "lost", "gone"]


WINDOW = LeafSettings(listen_timeout_s=3.0, reconnect_wait_s=1.0)
GUARDED_GREETING = (
    '<Sequence name="g" memory="false"><RobotConnected name="connected"/>'
    '<Greet name="greet"/></Sequence>'
)


def test_robot_connected_waits_for_the_link_then_gives_up(harness, clock) -> None:
    robot = ScriptedRobot(clock)
    h = harness('<RobotConnected name="connected"/>', robot=robot, settings=WINDOW)
    assert h.tick() == Status.SUCCESS
    robot.lose_link()
    assert h.tick() == Status.RUNNING
    assert h.run() == Status.FAILURE
    assert 11 <= h.ticks <= 13
    assert h.services.conversation.end_reason == "robot disconnected"


def test_robot_connected_with_no_window_fails_at_once(harness, clock) -> None:
    robot = ScriptedRobot(clock)
    h = harness('<RobotConnected name="connected" wait_s="0"/>', robot=robot, settings=WINDOW)
    robot.lose_link()
    assert h.tick() == Status.FAILURE
    assert h.services.conversation.end_reason == "robot disconnected"


def test_a_lost_link_stops_the_guarded_leaf_and_resumes_it(harness, clock) -> None:
    robot = ScriptedRobot(clock, words_per_s=1.0)
    h = harness(GUARDED_GREETING, robot=robot, settings=WINDOW)
    assert h.tick() == Status.RUNNING and robot.is_speaking()
    robot.lose_link()
    for _ in range(5):
        assert h.tick() == Status.RUNNING
        assert h.node("greet").status == Status.INVALID
    assert "waiting up to 1 s" in h.node("connected").feedback_message
    robot.connect()
    assert h.tick() == Status.RUNNING
    assert "link back after" in h.node("connected").feedback_message
    assert h.run() == Status.SUCCESS
    assert len(robot.said) == 2 and robot.said[0] == robot.said[1]
    assert h.services.conversation.end_reason is None


def test_a_drop_and_return_between_ticks_still_restarts_the_leaf(harness, clock) -> None:
    """The cut speech never reports SpeechDone: the guard must not let the leaf wait for it."""
    robot = ScriptedRobot(clock, words_per_s=1.0)
    h = harness(GUARDED_GREETING, robot=robot, settings=WINDOW)
    assert h.tick() == Status.RUNNING
    robot.lose_link()
    robot.connect()
    assert h.tick() == Status.RUNNING and h.node("greet").status == Status.INVALID
    assert h.run() == Status.SUCCESS
    assert len(robot.said) == 2


def test_an_unguarded_leaf_waits_for_the_link_and_starts_over(harness, clock) -> None:
    robot = ScriptedRobot(clock)
    h = harness('<Greet name="greet"/>', robot=robot, settings=WINDOW)
    robot.disconnect()
    for _ in range(5):
        assert h.tick() == Status.RUNNING
    assert "robot link lost" in h.node("greet").feedback_message
    robot.connect()
    assert h.run() == Status.SUCCESS
    assert robot.said and h.services.conversation.end_reason is None


def test_a_link_down_past_the_window_fails_an_unguarded_leaf(harness, clock) -> None:
    robot = ScriptedRobot(clock)
    h = harness('<Greet name="greet"/>', robot=robot, settings=WINDOW)
    robot.disconnect()
    assert h.run() == Status.FAILURE
    assert 10 <= h.ticks <= 12
    assert h.services.conversation.end_reason == "robot disconnected"


def test_turn_budget(harness, clock) -> None:
    h = harness(
        '<Sequence name="s" memory="true"><TurnBudget name="b"/><EndTurn name="e"/></Sequence>',
        budget=1,
    )
    h.services.conversation.begin_turn(0.0)
    assert h.tick() == Status.SUCCESS
    assert h.tick() == Status.FAILURE
    assert h.services.conversation.end_reason == "turn budget reached"


def test_prompt_topic_sequential_schedule(harness, clock) -> None:
    body = (
        '<Repeat name="r" num_success="4"><Sequence name="s" memory="true">'
        '<PromptTopic name="p" strategy="sequential" turns_per_topic="2" topic="{t}"/>'
        '<EndTurn name="e"/></Sequence></Repeat>'
    )
    robot = ScriptedRobot(clock)
    h = harness(body, robot=robot, budget=10)
    topics: list[str] = []
    h.run(until=lambda h: _collect(h, topics))
    assert len(topics) == 4
    assert topics[0] == topics[1] != topics[2] == topics[3]
    assert [s.startswith("Let's talk about") for s in robot.said] == [True, True]


def _collect(h, topics: list[str]) -> bool:
    draft_done = [n for n in h.notes if type(n).__name__ == "TurnCompleted"]
    topics[:] = [n.turn.topic for n in draft_done]
    return len(topics) >= 4


def test_prompt_topic_adaptive_leaves_a_disliked_topic(harness, clock) -> None:
    body = (
        '<Repeat name="r" num_success="2"><Sequence name="s" memory="true">'
        '<PromptTopic name="p" strategy="adaptive" turns_per_topic="3" topic="{t}"/>'
        '<EndTurn name="e"/></Sequence></Repeat>'
    )
    h = harness(body, budget=10)
    conversation = h.services.conversation
    original_end = conversation.end_turn

    def end_with_bad_mood(t: float):
        draft = conversation.draft
        conversation.topic_rewards.setdefault(draft.topic, []).append(-0.8)
        return original_end(t)

    conversation.end_turn = end_with_bad_mood  # type: ignore[method-assign]
    assert h.run() == Status.SUCCESS
    topics = [n.turn.topic for n in h.notes if type(n).__name__ == "TurnCompleted"]
    assert topics[0] != topics[1]


def test_prompt_topic_goes_where_the_person_asks(harness, clock) -> None:
    body = (
        '<Repeat name="r" num_success="2"><Sequence name="s" memory="true">'
        '<PromptTopic name="p" strategy="adaptive" topic="{t}"/>'
        '<Listen name="listen" user_text="{said}"/>'
        '<EstimateAffect name="affect" user_text="{said}" affect="{a}"/>'
        '<EndTurn name="e"/></Sequence></Repeat>'
    )
    grumpy = Affect((0, 0, 0, 1, 0, 0, 0), -0.7, 0.7, 0.9, "pepper")
    robot = ScriptedRobot(
        clock, answers=["Boring. Can we talk about movies instead?", "ok"], affect=grumpy
    )
    h = harness(body, robot=robot, budget=10)
    assert h.run() == Status.SUCCESS
    topics = [n.turn.topic for n in h.notes if type(n).__name__ == "TurnCompleted"]
    assert topics[1] == "movies" != topics[0]
    assert robot.said[-1].startswith("Sure, let's talk about movies.")


def test_mentioned_topics() -> None:
    assert mentioned_topics("Can we talk about sports instead? I cycle to work.") == [
        "sports",
        "work",
    ]
    assert mentioned_topics("I love travelling with my pet") == ["travel", "pets"]
    assert mentioned_topics("petrol prices, booking hotels") == ["books"]
    assert mentioned_topics("hello there") == []


def test_express_colours_and_gestures(harness, clock) -> None:
    happy = Affect((0, 1, 0, 0, 0, 0, 0), 0.9, 0.6, 1.0, "text")
    sad = Affect((0, 0, 0, 0, 1, 0, 0), -0.9, -0.4, 1.0, "text")
    warm, cold = colour_of(happy), colour_of(sad)
    assert warm[0] > warm[2] and cold[2] > cold[0]
    assert all(0 <= c <= 1 for c in (*warm, *cold))
    body = (
        '<Sequence name="s" memory="true"><PromptTopic name="p" topic="{t}"/>'
        '<Respond name="r" topic="{t}" user_text="" response="{resp}" context="{ctx}"/>'
        '<Express name="x" mode="neutral" response="{resp}"/></Sequence>'
    )
    robot = ScriptedRobot(clock)
    h = harness(body, robot=robot)
    assert h.run() == Status.SUCCESS
    assert robot.calls[-1] == "gesture:explain"
    assert robot.leds["FaceLeds"] == colour_of(Affect.neutral("text", 1.0))


def test_self_report_without_tablet_is_skipped(harness, clock) -> None:
    robot = ScriptedRobot(clock, tablet=False)
    h = harness('<SelfReport name="sam" sam="{sam}"/>', robot=robot)
    assert h.run() == Status.SUCCESS
    assert "no tablet" in h.node("sam").feedback_message and robot.said == []


def test_self_report_times_out(harness, clock) -> None:
    robot = ScriptedRobot(clock)
    h = harness(
        '<SelfReport name="sam" sam="{sam}"/>',
        robot=robot,
        settings=LeafSettings(self_report_timeout_s=5.0),
    )
    assert h.run() == Status.SUCCESS
    assert "no self-report" in h.node("sam").feedback_message
    assert robot.calls[-1] == "hide"


def test_farewell_fails_without_a_link(harness, clock) -> None:
    robot = ScriptedRobot(clock)
    h = harness('<Farewell name="bye"/>', robot=robot)
    robot.lose_link()
    assert h.run() == Status.FAILURE
    assert robot.said == []
