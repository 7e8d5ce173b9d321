"""Learn: score the person's reaction to the robot's previous response; update the policy.

The score combines the reward sources with the `[reward]` weights: the
circumplex reward of the fused affect that followed the response (weighted by
the estimate's confidence) and, when the person gave one since, their SAM
self-report mapped onto the same circumplex reward (valence 1..9 and arousal
1..9 rescaled to [-1, 1]; r = sign(V) * min(1, sqrt(V^2 + A^2))). The update
runs on the policy worker; the leaf is RUNNING until it is done.

With `[reward] reaction = "change"` (the default) the affect part is the change
in that reward since the affect the response answered: a person's mood carries
over from turn to turn, so its level mostly credits a response for what came
before it (on the simulator the level correlated 0.72 with the person's mood and
~0.3 with the response's own effect). `"level"` scores the reward itself.
`"valence-change"` scores the change in the fused valence alone: the circumplex
reward counts arousal as reward too, which misreads a person who is pleased by
calm (on the simulator's introvert the valence change correlated 0.25 with the
response's own effect, the reward change 0.19, yet personalisation learnt no faster
with it: bench_personalisation, 20 seeds, +0.298 +- 0.113 against +0.291 +- 0.115).
"""

import logging
import math
from concurrent.futures import Future
from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import PepperLeaf, ports
from behaviours.worker import wait_briefly
from pepper_app.affect.circumplex import affect_reward
from pepper_app.affect_types import FusedAffect
from pepper_app.conversation import Learned
from pepper_app.dialogue import LearnStats, PolicyContext, PolicyResponse
from pepper_app.events import SelfReport as SelfReportEvent

log = logging.getLogger(__name__)


def sam_reward(valence: int, arousal: int) -> float:
    """The circumplex reward of a SAM report (both scales 1..9, 5 is neutral)."""
    v = (valence - 5) / 4.0
    a = (arousal - 5) / 4.0
    if v == 0:
        return 0.0
    return math.copysign(min(1.0, math.hypot(v, a)), v)


class Learn(PepperLeaf, register=False):
    INPUT_PORTS = ports(
        affect=PortInformation(FusedAffect, required=False, description="the reaction"),
        response=PortInformation(PolicyResponse, required=False, description="what was said"),
        context=PortInformation(PolicyContext, required=False, description="what it answered"),
        sam=PortInformation(SelfReportEvent, required=False, description="a SAM report"),
    )
    OUTPUT_PORTS = ports(score=PortInformation(float, description="the score given to the policy"))

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name=name, **kwargs)
        self._future: Future[LearnStats] | None = None
        self._score = 0.0
        self._used_sam: SelfReportEvent | None = None

    def begin(self) -> Status | None:
        self._future = None
        conversation = self.services.conversation
        affect = self.optional_input("affect")
        before = conversation.reaction_value
        if affect is conversation.reaction_affect:
            affect = None  # no new estimate since the last score: not a reaction to this response
        elif affect is not None and affect.fused.confidence > 0:
            conversation.reaction_affect = affect
            conversation.reaction_value = self._reaction_value(affect)
        response = self.optional_input("response")
        context = self.optional_input("context")
        if response is None or context is None:
            self.feedback_message = "nothing to learn from yet"
            return Status.SUCCESS
        if response is conversation.learnt:
            self.feedback_message = "already learnt from the last response"
            return Status.SUCCESS
        score = self._score_of(affect, before, self.optional_input("sam"))
        if score is None:
            self.feedback_message = "no reaction to learn from"
            return Status.SUCCESS
        conversation.learnt = response
        self._score = score
        self._set_output("score", score)
        draft = conversation.draft
        if draft is not None:
            draft.extras["learn_score"] = score
        self._future = self.services.worker.submit(
            self.services.policy.learn, context, response, score
        )
        self.feedback_message = f"learning from score {score:+.2f}"
        return None

    def _reaction_value(self, affect: FusedAffect) -> float:
        """What a reaction is measured on: the fused valence, or its circumplex reward."""
        if self.services.settings.reaction == "valence-change":
            return affect.fused.valence
        return affect_reward(affect.fused)

    def _score_of(
        self, affect: FusedAffect | None, before: float | None, sam: SelfReportEvent | None
    ) -> float | None:
        settings = self.services.settings
        total = 0.0
        weight = 0.0
        if affect is not None and affect.fused.confidence > 0:
            reward = self._reaction_value(affect)
            if settings.reaction != "level":
                reward -= before if before is not None else 0.0
            w = settings.affect_weight * affect.fused.confidence
            total += w * reward
            weight += w
        if sam is not None and sam is not self._used_sam and settings.self_report_weight > 0:
            self._used_sam = sam
            total += settings.self_report_weight * sam_reward(sam.valence, sam.arousal)
            weight += settings.self_report_weight
        return total / weight if weight > 0 else None

    def step(self) -> Status:
        future = self._future
        if future is None:
            return Status.SUCCESS
        if not wait_briefly(future, self.services.settings.wait_slice_s):
            self.feedback_message = f"learning from score {self._score:+.2f} (policy busy)"
            return Status.RUNNING
        self._future = None
        error = future.exception()
        if error is not None:
            log.warning("%s: policy.learn failed: %s", self.name, error)
            self.feedback_message = f"policy.learn failed ({error}); conversation goes on"
            return Status.SUCCESS
        stats = future.result()
        self.services.conversation.note(Learned(self.now(), self._score, stats))
        draft = self.services.conversation.draft
        if draft is not None and stats.updated:
            draft.extras.update({"kl": stats.kl, "beta": stats.beta, "loss": stats.loss})
        state = "updated" if stats.updated else f"buffered ({stats.buffer_size})"
        self.feedback_message = f"learnt from score {self._score:+.2f}: {state}"
        return Status.SUCCESS

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self._future = None
