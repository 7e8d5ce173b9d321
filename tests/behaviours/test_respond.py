"""Respond: filler, deadline fallback, policy failure, safety filter, affect only when wired."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import pytest
from py_trees.common import Status

from behaviours.services import LeafSettings
from pepper_app.core.affect_types import EMOTIONS, Affect
from pepper_app.core.conversation import ResponseChosen, Said
from pepper_app.core.dialogue import PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.rules import ECHO_ACKS, FILLERS, NEGATIVE_EMOTIONS

from .conftest import DelayedRules, Harness, ScriptedRobot

TURN = (
    '<Sequence name="s" memory="true">'
    '<PromptTopic name="prompt" topic="{topic}"/>'
    '<Listen name="listen" user_text="{said}"/>'
    '<EstimateAffect name="affect" user_text="{said}" affect="{affect}"/>'
    '<Respond name="respond" policy="POLICY" topic="{topic}" user_text="{said}" '
    'affect="{affect}" response="{response}" context="{context}"/>'
    '<Speak name="speak" response="{response}"/></Sequence>'
)


class SlowPolicy(Policy):
    """Answers well, but only after `delay_s` of real time."""

    name = "slow"

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self.released = threading.Event()

    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        self.released.wait(self.delay_s)
        return PolicyResponse(text="A considered answer.", source=self.name)


class FixedPolicy(Policy):
    name = "fixed"

    def __init__(self, text: str) -> None:
        self.text = text
        self.contexts: list[PolicyContext] = []

    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        self.contexts.append(ctx)
        return PolicyResponse(text=self.text, source=self.name)


class RankedPolicy(Policy):
    """A best candidate and ranked alternatives, as the GPT policy returns them."""

    name = "ranked"

    def __init__(self, best: str, alternatives: tuple[tuple[str, float | None], ...]) -> None:
        self.best = best
        self.alternatives = alternatives

    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        return PolicyResponse(
            text=self.best, source=self.name, predicted_reward=0.9, alternatives=self.alternatives
        )


class BrokenPolicy(Policy):
    name = "broken"

    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        raise RuntimeError("model exploded")


def run_turn(harness: Callable[..., Harness], clock, policy: Policy, choice: str = "configured"):
    robot = ScriptedRobot(clock, answers=["I like music a lot"])
    h = harness(
        TURN.replace("POLICY", choice),
        robot=robot,
        policy=policy,
        settings=LeafSettings(deadline_s=0.05, wait_slice_s=0.01),
    )
    assert h.run() == Status.SUCCESS
    response = h.node("respond").get_last_output("response")
    return h, robot, response


def test_configured_policy_answers_with_affect(harness, clock) -> None:
    policy = FixedPolicy("Jazz is wonderful. What do you play?")
    h, robot, response = run_turn(harness, clock, policy)
    assert response.source == "fixed"
    assert robot.said[-1] == "Jazz is wonderful. What do you play?"
    (ctx,) = policy.contexts
    assert ctx.user_text == "I like music a lot" and ctx.affect is not None
    assert ctx.topic == h.node("prompt").get_last_output("topic")
    assert ctx.history[-1].speaker == "user"


def test_deadline_passes_to_rule_fallback(harness, clock) -> None:
    policy = SlowPolicy(delay_s=5.0)
    started = time.perf_counter()
    try:
        h, robot, response = run_turn(harness, clock, policy)
    finally:
        policy.released.set()
    assert time.perf_counter() - started < 4.0
    assert response.source.startswith("fallback(deadline 50 ms passed")
    assert robot.said[-1] == response.text and response.text
    assert h.services.conversation.draft.response_source == response.source


def test_failing_policy_falls_back(harness, clock) -> None:
    _, _, response = run_turn(harness, clock, BrokenPolicy())
    assert response.source == "fallback(policy failed: model exploded)"


def test_unsafe_response_is_replaced(harness, clock) -> None:
    _, robot, response = run_turn(harness, clock, FixedPolicy("That is a stupid idea."))
    assert response.source.startswith("fallback(safety: blocklist")
    assert "stupid" not in robot.said[-1]


def test_an_unsafe_best_candidate_gives_way_to_the_next_safe_one(harness, clock) -> None:
    alternatives = (("You idiot.", 0.5), ("Music helps me relax.", 0.2), ("Also fine.", 0.1))
    h, robot, response = run_turn(
        harness, clock, RankedPolicy("Shut up about music.", alternatives)
    )
    assert response.text == "Music helps me relax." and response.source == "ranked"
    assert response.predicted_reward == 0.2
    assert robot.said[-1] == "Music helps me relax."
    (chosen,) = [n for n in h.notes if type(n).__name__ == "ResponseChosen"]
    assert len(chosen.rejected) == 2 and all("blocklist" in r for r in chosen.rejected)
    assert not chosen.fell_back  # the policy's own candidate spoke


def test_no_safe_alternative_falls_back_to_the_rules(harness, clock) -> None:
    policy = RankedPolicy("Shut up.", (("You idiot.", 0.5),))
    h, robot, response = run_turn(harness, clock, policy)
    assert response.source.startswith("fallback(safety: blocklist")
    assert "idiot" not in robot.said[-1]
    (chosen,) = [n for n in h.notes if type(n).__name__ == "ResponseChosen"]
    assert chosen.fell_back


def test_rules_choice_never_sees_affect_nor_the_configured_policy(harness, clock) -> None:
    policy = FixedPolicy("never used")
    _, _, response = run_turn(harness, clock, policy, choice="rules")
    assert policy.contexts == []
    assert response.source == "rules"


def timed_turn(
    harness: Callable[..., Harness],
    clock,
    policy: Policy,
    *,
    filler_s: float,
    deadline_s: float,
    answer: str = "I like music a lot",
    affect: Affect | None = None,
    words_per_s: float = 5.0,
):
    robot = ScriptedRobot(clock, answers=[answer], affect=affect, words_per_s=words_per_s)
    settings = LeafSettings(filler_s=filler_s, deadline_s=deadline_s, wait_slice_s=0.01)
    h = harness(TURN.replace("POLICY", "configured"), robot=robot, policy=policy, settings=settings)
    assert h.run() == Status.SUCCESS
    response = h.node("respond").get_last_output("response")
    return h, robot, response


CALM_ANSWER = "We walked along the canal to the old mill."


def robot_lines(h: Harness) -> list[Said]:
    return [n for n in h.notes if isinstance(n, Said) and n.speaker == "robot"]


def test_a_slow_policy_gets_a_filler_then_its_own_reply(harness, clock) -> None:
    policy = DelayedRules(delay_s=0.4)
    h, robot, response = timed_turn(
        harness, clock, policy, filler_s=0.05, deadline_s=3.0, answer=CALM_ANSWER
    )
    prompt, fill, reply = robot.said
    assert fill in FILLERS["neutral"]
    assert reply == response.text and response.source == "delayed"
    assert robot.calls.index("gesture:think") == robot.calls.index("say", 1) - 1
    extras = h.services.conversation.draft.extras
    assert 0.05 <= extras["filler_s"] < 0.4 <= extras["policy_s"] < 3.0
    assert extras["first_word_s"] >= 0.0
    assert response.latency_s >= extras["policy_s"]
    assert [line.text for line in robot_lines(h)] == [prompt, fill, reply]
    assert fill not in [t.text for t in h.services.conversation.history]
    (chosen,) = [n for n in h.notes if isinstance(n, ResponseChosen)]
    assert not chosen.fell_back and chosen.rejected == ()


def test_an_answer_during_the_filler_waits_for_it_to_end(harness, clock) -> None:
    # The filler lasts 1 s on the session clock (ten ticks, each blocking up to
    # 10 ms of real time while the policy thinks); the policy answers some 30 ms
    # of real time after the filler began.
    policy = DelayedRules(delay_s=0.08)
    h, robot, response = timed_turn(
        harness, clock, policy, filler_s=0.05, deadline_s=3.0, words_per_s=1.0
    )
    _, fill, reply = robot_lines(h)
    assert "stop" not in robot.calls
    assert reply.t - fill.t >= 1.0 - 1e-9
    assert response.source == "delayed"


def test_a_fast_policy_speaks_without_a_filler(harness, clock) -> None:
    policy = FixedPolicy("Jazz is wonderful. What do you play?")
    h, robot, _ = timed_turn(harness, clock, policy, filler_s=0.5, deadline_s=3.0)
    assert robot.said[1:] == ["Jazz is wonderful. What do you play?"]
    assert not any(c.startswith("gesture") for c in robot.calls)
    extras = h.services.conversation.draft.extras
    assert "filler_s" not in extras and 0.0 <= extras["policy_s"] < 0.5
    assert extras["first_word_s"] >= 0.0


def test_past_the_deadline_the_rules_follow_the_filler(harness, clock) -> None:
    policy = DelayedRules(delay_s=10.0)
    started = time.perf_counter()
    try:
        h, robot, response = timed_turn(
            harness, clock, policy, filler_s=0.05, deadline_s=0.3, answer="My dog died today."
        )
    finally:
        policy.released.set()
    assert time.perf_counter() - started < 5.0
    _, fill, reply = robot.said
    assert fill in FILLERS["sadness"]
    assert response.source == "fallback(deadline 300 ms passed)" and reply == response.text
    assert response.text.startswith(tuple(a.format(echo="your dog") for a in ECHO_ACKS["sadness"]))
    extras = h.services.conversation.draft.extras
    assert "policy_s" not in extras and extras["filler_s"] < 0.3


def test_no_filler_when_it_is_switched_off(harness, clock) -> None:
    policy = DelayedRules(delay_s=0.2)
    _, robot, response = timed_turn(harness, clock, policy, filler_s=0.0, deadline_s=3.0)
    assert robot.said[1:] == [response.text] and response.source == "delayed"


@pytest.mark.parametrize(
    ("answer", "affect", "emotion", "gesture"),
    [
        ("My grandmother's funeral was on Friday.", None, "sadness", "calm"),
        ("I'm dreading the dentist tomorrow.", None, "fear", "calm"),
        ("We won the pub quiz last night, I'm thrilled!", None, "joy", "yes"),
        (CALM_ANSWER, None, "neutral", "think"),
        (CALM_ANSWER, "sadness", "sadness", "calm"),
    ],
)
def test_the_filler_is_in_the_key_of_the_persons_emotion(
    harness, clock, answer: str, affect: str | None, emotion: str, gesture: str
) -> None:
    policy = DelayedRules(delay_s=0.2)
    detected = None
    if affect is not None:
        probs = tuple(0.94 if e == affect else 0.01 for e in EMOTIONS)
        detected = Affect(probs, -0.7, -0.2, 0.9, source="pepper")
    _, robot, _ = timed_turn(
        harness, clock, policy, filler_s=0.05, deadline_s=3.0, answer=answer, affect=detected
    )
    fill = robot.said[1]
    assert fill in FILLERS[emotion]
    assert f"gesture:{gesture}" in robot.calls
    if emotion in NEGATIVE_EMOTIONS:
        assert fill not in FILLERS["joy"] + FILLERS["surprise"]


def test_stopped_mid_wait_it_stops_the_filler_and_drops_the_answer(harness, clock) -> None:
    policy = DelayedRules(delay_s=10.0)
    robot = ScriptedRobot(clock, answers=["I like music a lot"])
    settings = LeafSettings(filler_s=0.05, deadline_s=5.0, wait_slice_s=0.01)
    h = harness(TURN.replace("POLICY", "configured"), robot=robot, policy=policy, settings=settings)
    respond = h.node("respond")
    try:
        h.run(until=lambda h: len(robot.said) == 2)
        assert respond.status == Status.RUNNING and respond.speaking
        h.root.stop(Status.INVALID)
        assert respond.status == Status.INVALID and robot.calls[-1] == "stop"
        assert not respond.speaking
    finally:
        policy.released.set()
    deadline = time.monotonic() + 5.0
    while h.services.worker.busy and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not h.services.worker.busy
    h.notes.extend(h.services.conversation.drain_notes())
    assert not [n for n in h.notes if isinstance(n, ResponseChosen)]
    assert h.services.conversation.draft.response_source == ""


def test_an_answer_within_the_first_slice_gets_no_filler_however_late(harness, clock) -> None:
    # The person has waited past the filler budget before Respond asks (the
    # budget counts from their words), but the policy answers within one slice.
    policy = FixedPolicy("Jazz is wonderful. What do you play?")
    robot = ScriptedRobot(clock, answers=["I like music a lot"])
    settings = LeafSettings(filler_s=0.001, deadline_s=3.0, wait_slice_s=0.5)
    h = harness(TURN.replace("POLICY", "configured"), robot=robot, policy=policy, settings=settings)
    assert h.run() == Status.SUCCESS
    assert robot.said[1:] == ["Jazz is wonderful. What do you play?"]
    assert "filler_s" not in h.services.conversation.draft.extras


def test_a_filler_the_lost_link_swallowed_is_not_waited_for_after_it(harness, clock) -> None:
    policy = DelayedRules(delay_s=0.3)
    robot = ScriptedRobot(clock, answers=[CALM_ANSWER])
    settings = LeafSettings(filler_s=0.05, deadline_s=5.0, wait_slice_s=0.01)
    h = harness(TURN.replace("POLICY", "configured"), robot=robot, policy=policy, settings=settings)
    respond = h.node("respond")
    h.run(until=lambda h: respond.status == Status.RUNNING)
    robot.lose_link()  # the filler's gesture raises RobotNotConnected: Respond waits for the link
    h.run(until=lambda h: "link lost" in respond.feedback_message)
    assert len(robot.said) == 1
    deadline = time.monotonic() + 5.0
    while h.services.worker.busy and time.monotonic() < deadline:
        time.sleep(0.01)
    policy.delay_s = 0.0  # asked again, it answers at once: no filler this time
    robot.connect()
    ticks = h.ticks
    h.run(until=lambda h: respond.status == Status.SUCCESS)
    assert h.ticks - ticks <= 2
    assert h.run() == Status.SUCCESS
    assert robot.said[1:] == [respond.get_last_output("response").text]
