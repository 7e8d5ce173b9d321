"""Learn: score the person's reaction to the robot's previous response; update the policy.

The score is `pepper_app.policy.reaction.score_reaction` with the `[reward]`
settings; the leaf only finds the reaction (a new affect estimate, a SAM rating
not used before), keeps the value the next reaction is measured against on the
conversation, and runs the policy's update on the policy worker, RUNNING until
it is done. The turn's record keeps how long that took (`extras["learn_s"]`, real
seconds): the turn waits for it between the person's words and the answer.
"""

import logging
import time
from concurrent.futures import Future
from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import PepperLeaf, ports
from behaviours.worker import wait_briefly
from pepper_app.core.affect_types import FusedAffect
from pepper_app.core.conversation import Learned
from pepper_app.core.dialogue import LearnStats, PolicyContext, PolicyResponse
from pepper_app.core.events import SamRating
from pepper_app.policy.reaction import reaction_value, score_reaction

log = logging.getLogger(__name__)


class Learn(PepperLeaf, register=False):
    """Score the reaction to the previous response and run the policy's update on it.

    RUNNING while the update runs on the policy worker, then SUCCESS; SUCCESS at
    once when there is nothing new to learn from (no fresh estimate or SAM rating).
    A failed update is logged and the conversation goes on (SUCCESS).

    Ports:
        affect, response, context, sam (in, optional): the reaction, what was
            said, what it answered, and a SAM rating not used before.
        score (out): the score handed to the policy.
    """

    INPUT_PORTS = ports(
        affect=PortInformation(FusedAffect, required=False, description="the reaction"),
        response=PortInformation(PolicyResponse, required=False, description="what was said"),
        context=PortInformation(PolicyContext, required=False, description="what it answered"),
        sam=PortInformation(SamRating, required=False, description="a SAM report"),
    )
    OUTPUT_PORTS = ports(score=PortInformation(float, description="the score given to the policy"))

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name=name, **kwargs)
        self._future: Future[LearnStats] | None = None
        self._score = 0.0
        self._submitted = 0.0
        self._used_sam: SamRating | None = None

    def begin(self) -> Status | None:
        self._future = None
        conversation = self.services.conversation
        affect = self.optional_input("affect")
        before = conversation.reaction_value
        if affect is conversation.reaction_affect:
            affect = None  # no new estimate since the last score: not a reaction to this response
        elif affect is not None and affect.fused.confidence > 0:
            conversation.reaction_affect = affect
            reaction = self.services.settings.reward.reaction
            conversation.reaction_value = reaction_value(affect, reaction)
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
        self._submitted = time.perf_counter()
        self._future = self.services.worker.submit(
            self.services.policy.learn, context, response, score
        )
        self.feedback_message = f"learning from score {score:+.2f}"
        return None

    def _score_of(
        self, affect: FusedAffect | None, before: float | None, sam: SamRating | None
    ) -> float | None:
        if sam is self._used_sam:
            sam = None
        elif sam is not None and self.services.settings.reward.self_report_weight > 0:
            self._used_sam = sam
        return score_reaction(affect, before, sam, self.services.settings.reward)

    def step(self) -> Status:
        future = self._future
        if future is None:
            return Status.SUCCESS
        if not wait_briefly(future, self.services.settings.wait_slice_s):
            self.feedback_message = f"learning from score {self._score:+.2f} (policy busy)"
            return Status.RUNNING
        self._future = None
        draft = self.services.conversation.draft
        if draft is not None:
            draft.extras["learn_s"] = time.perf_counter() - self._submitted
        error = future.exception()
        if error is not None:
            log.warning("%s: policy.learn failed: %s", self.name, error)
            self.feedback_message = f"policy.learn failed ({error}); conversation goes on"
            return Status.SUCCESS
        stats = future.result()
        self.services.conversation.note(Learned(self.now(), self._score, stats))
        if draft is not None and stats.updated:
            draft.extras.update({"kl": stats.kl, "beta": stats.beta, "loss": stats.loss})
        state = "updated" if stats.updated else f"buffered ({stats.buffer_size})"
        self.feedback_message = f"learnt from score {self._score:+.2f}: {state}"
        return Status.SUCCESS

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self._future = None
