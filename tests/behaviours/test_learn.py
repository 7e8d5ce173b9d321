"""Learn: scores the reaction to the previous response and hands it to policy.learn."""

from __future__ import annotations

import pytest
from py_trees.common import Status
from py_trees.ports import NoDataAvailable

from behaviours.services import LeafSettings
from pepper_app.affect.circumplex import affect_reward
from pepper_app.core.affect_types import Affect
from pepper_app.core.dialogue import LearnStats, PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.reaction import RewardConfig

from .conftest import ScriptedRobot

# One turn's leaves up to Speak: the reaction measured, learnt from, then answered.
TURN_STEPS = (
    '<PromptTopic name="prompt" topic="{topic}"/>'
    '<Listen name="listen" user_text="{said}"/>'
    '<EstimateAffect name="affect" user_text="{said}" affect="{affect}"/>'
    '<Learn name="learn" affect="{affect}" response="{response}" context="{context}"/>'
    '<Respond name="respond" topic="{topic}" user_text="{said}" affect="{affect}" '
    'response="{response}" context="{context}"/>'
    '<Speak name="speak" response="{response}"/>'
)
TWO_TURNS = (
    '<Repeat name="turns" num_success="2"><Sequence name="s" memory="true">'
    + TURN_STEPS
    + '<EndTurn name="end"/></Sequence></Repeat>'
)


class RecordingPolicy(Policy):
    name = "recording"

    def __init__(self) -> None:
        self.learnt: list[tuple[PolicyContext, PolicyResponse, float]] = []
        self.count = 0

    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        self.count += 1
        return PolicyResponse(text=f"Answer number {self.count}. Why?", source=self.name)

    def learn(self, ctx: PolicyContext, response: PolicyResponse, score: float) -> LearnStats:
        self.learnt.append((ctx, response, score))
        return LearnStats(updated=True, score=score, kl=0.01, beta=0.1, loss=0.5, buffer_size=8)


PLEASED = Affect((0.1, 0.8, 0.1, 0, 0, 0, 0), 0.7, 0.5, 0.9, "pepper")
UPSET = Affect((0.1, 0, 0, 0.8, 0.1, 0, 0), -0.6, 0.6, 0.9, "pepper")


def test_learns_from_the_change_the_response_caused(harness, clock) -> None:
    """Default reaction = "change": the reward after the response minus the one before."""
    policy = RecordingPolicy()
    robot = ScriptedRobot(clock, answers=["yes", "no"], affect=[UPSET, PLEASED])
    h = harness(TWO_TURNS, robot=robot, policy=policy)
    fused: list[float] = []

    def watch(h) -> bool:
        reward = _fused_reward(h)
        if reward is not None and reward not in fused:
            fused.append(reward)
        return False

    assert h.run(until=watch) == Status.SUCCESS
    (ctx, response, score) = policy.learnt[0]
    assert response.text == "Answer number 1. Why?"
    assert ctx.user_text == "yes"
    before, after = fused
    assert before < 0 < after
    assert score == pytest.approx(after - before) and score > 0.6
    assert len(policy.learnt) == 1
    assert h.node("learn").get_last_output("score") == pytest.approx(score)


def _fused_reward(h) -> float | None:
    try:
        affect = h.node("affect").get_last_output("affect")
    except NoDataAvailable:
        return None
    return affect_reward(affect.fused)


def test_level_reaction_scores_the_reward_itself(harness, clock) -> None:
    """reaction = "level": an unchanged, pleased person still scores high."""
    policy = RecordingPolicy()
    robot = ScriptedRobot(clock, answers=["yes", "no"], affect=PLEASED)
    h = harness(
        TWO_TURNS,
        robot=robot,
        policy=policy,
        settings=LeafSettings(reward=RewardConfig(reaction="level")),
    )
    assert h.run() == Status.SUCCESS
    (_, _, score) = policy.learnt[0]
    affect = h.node("affect").get_last_output("affect")
    assert score == pytest.approx(affect_reward(affect.fused)) and score > 0.3


def test_valence_change_reaction_scores_the_valence_the_response_moved(harness, clock) -> None:
    """reaction = "valence-change": the fused valence after minus before, arousal ignored."""
    policy = RecordingPolicy()
    robot = ScriptedRobot(clock, answers=["yes", "no"], affect=[UPSET, PLEASED])
    h = harness(
        TWO_TURNS,
        robot=robot,
        policy=policy,
        settings=LeafSettings(reward=RewardConfig(reaction="valence-change")),
    )
    valences: list[float] = []

    def watch(h) -> bool:
        try:
            v = h.node("affect").get_last_output("affect").fused.valence
        except NoDataAvailable:
            return False
        if v not in valences:
            valences.append(v)
        return False

    assert h.run(until=watch) == Status.SUCCESS
    (_, _, score) = policy.learnt[0]
    before, after = valences
    assert before < 0 < after
    assert score == pytest.approx(after - before)


def test_change_of_an_unchanged_person_is_zero(harness, clock) -> None:
    policy = RecordingPolicy()
    robot = ScriptedRobot(clock, answers=["yes", "no"], affect=PLEASED)
    h = harness(TWO_TURNS, robot=robot, policy=policy)
    assert h.run() == Status.SUCCESS
    (_, _, score) = policy.learnt[0]
    assert score == pytest.approx(0.0, abs=1e-9)


def test_the_change_is_measured_across_learn_leaves(harness, clock) -> None:
    """A second Learn (as the session tree's final one) measures from the first's affect."""
    policy = RecordingPolicy()
    robot = ScriptedRobot(clock, answers=["yes", "no"], affect=[UPSET, PLEASED])
    body = (
        '<Sequence name="s" memory="true">'
        + TURN_STEPS
        + '<Listen name="listen2" user_text="{said2}"/>'
        '<EstimateAffect name="final_affect" user_text="{said2}" affect="{final}"/>'
        '<Learn name="final_learn" affect="{final}" response="{response}" context="{context}"/>'
        "</Sequence>"
    )
    h = harness(body, robot=robot, policy=policy)
    assert h.run() == Status.SUCCESS
    (_, _, score) = policy.learnt[0]
    first = affect_reward(h.node("s.affect").get_last_output("affect").fused)
    final = affect_reward(h.node("final_affect").get_last_output("affect").fused)
    assert first < 0 < final
    assert score == pytest.approx(final - first)


def test_sam_and_affect_are_weighted(harness, clock) -> None:
    policy = RecordingPolicy()
    body = (
        '<Sequence name="s" memory="true">'
        '<PromptTopic name="prompt" topic="{topic}"/>'
        '<Listen name="listen" user_text="{said}"/>'
        '<Respond name="respond" topic="{topic}" user_text="{said}" '
        'response="{response}" context="{context}"/>'
        '<Speak name="speak" response="{response}"/>'
        '<SelfReport name="sam" sam="{sam}"/>'
        '<EstimateAffect name="affect" affect="{affect}"/>'
        '<Learn name="learn" affect="{affect}" response="{response}" context="{context}" '
        'sam="{sam}"/></Sequence>'
    )
    robot = ScriptedRobot(clock, answers=["fine"], sam=(9, 5))
    settings = LeafSettings(reward=RewardConfig(affect_weight=0.0, self_report_weight=1.0))
    h = harness(body, robot=robot, policy=policy, settings=settings)
    assert h.run() == Status.SUCCESS
    (_, _, score) = policy.learnt[0]
    assert score == pytest.approx(1.0)
    assert h.node("sam").get_last_output("sam").valence == 9
    assert "hide" in robot.calls
