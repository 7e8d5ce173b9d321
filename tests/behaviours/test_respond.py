"""Respond: deadline fallback, policy failure fallback, safety filter, affect only when wired."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from py_trees.common import Status

from behaviours.services import LeafSettings
from pepper_app.core.dialogue import PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy

from .conftest import Harness, ScriptedRobot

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
