"""Respond: ask the policy for a response; fill a long wait; keep the answer safe.

The policy runs on the policy worker, against two budgets:

- once the person has waited `[policy] filler_ms` for an answer (since their
  words arrived, on the session clock: whatever came before Respond in the
  turn counts) the robot says a short filler or backchannel ("Oh no.",
  "Hmm.") in the key of the person's emotion, with a gesture to match, and
  goes on waiting: a filled pause is easier to bear than a silent one;
- past `[policy] deadline_ms` of real time from the request (it bounds
  computing time, whatever clock the session runs on) the rule-based fallback
  answers instead (also at once when the policy fails, or is still busy with
  an earlier call).

An answer that arrives while the filler is being said waits for it to end, so
the reply follows the filler rather than cutting it off. Every answer then goes
through `pepper_app.policy.safety.choose_safe` (the policy's next candidate the
filter accepts, else the fallback's, else a fixed safe line). `policy="rules"`
(the control condition) always uses the rule-based policy, at once, and never
sees the person's affect.

The turn's record (`TurnDraft.extras`) keeps what studies measure: `asked_s`
(how long the person had waited when the policy was asked), `policy_s` (the
policy's own computing time, when it answered), `filler_s` (how long they had
waited when a filler began) and, written by `SpeakingLeaf`,
`first_word_s` (how long they waited for the robot's first word, filler or
reply). The filler is in the transcript as the robot's line but not in the
dialogue history the policy reads.
"""

import logging
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import replace
from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import ports
from behaviours.speech import SpeakingLeaf
from behaviours.worker import wait_briefly
from pepper_app.core.affect_types import FusedAffect
from pepper_app.core.conversation import ResponseChosen
from pepper_app.core.dialogue import PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.rules import filler, reply_kind
from pepper_app.policy.safety import choose_safe

log = logging.getLogger(__name__)

POLICIES = ("configured", "rules")
HISTORY_TURNS = 8
FILLER_GESTURE: dict[str, str] = {
    "sadness": "calm",
    "fear": "calm",
    "anger": "calm",
    "disgust": "calm",
    "joy": "yes",
    "surprise": "think",
}
"""The gesture with a filler, by the person's emotion (else "think": the robot ponders)."""

Outcome = tuple[PolicyResponse, list[str], bool]
"""An answer waiting to be finished: the response, rejections so far, whether it fell back."""


class Respond(SpeakingLeaf, register=False):
    """Ask the policy for a response; RUNNING until it answers or the deadline passes.

    Always SUCCESS with a safe response (module docstring: the filler, the
    fallback, then `choose_safe`). Stopped (INVALID) mid-wait it stops a filler
    being said and drops the policy's answer: a call still queued is cancelled,
    one already running finishes on the worker unheard.

    Args:
        name: the node's name in the tree.
        policy: "configured" (the session's policy, sees the affect) or "rules"
            (the rule-based control policy, never sees it).

    Raises:
        ValueError: `policy` is not one of `POLICIES` (the tree fails to load).
    """

    INPUT_PORTS = ports(
        topic=PortInformation(str, description="the topic of this turn"),
        user_text=PortInformation(str, description="what the person said"),
        affect=PortInformation(FusedAffect, required=False, description="their affect"),
    )
    OUTPUT_PORTS = ports(
        response=PortInformation(PolicyResponse, description="what the robot will say"),
        context=PortInformation(PolicyContext, description="what the policy was asked"),
    )

    def __init__(self, name: str, policy: str = "configured", **kwargs: Any) -> None:
        super().__init__(name=name, **kwargs)
        if policy not in POLICIES:
            raise ValueError(f"policy={policy!r}: expected one of {', '.join(POLICIES)}")
        self.policy_choice = policy
        self._future: Future[tuple[PolicyResponse, float]] | None = None
        self._context: PolicyContext | None = None
        self._started = 0.0
        self._outcome: Outcome | None = None
        self._answered_after = 0.0
        self._policy_s: float | None = None
        self._filler_waited: float | None = None

    @property
    def _policy(self) -> Policy:
        s = self.services
        return s.fallback if self.policy_choice == "rules" else s.policy

    def begin(self) -> Status | None:
        conversation = self.services.conversation
        affect = self.optional_input("affect") if self.policy_choice == "configured" else None
        draft = conversation.draft
        self._context = PolicyContext(
            user_id=conversation.user_id,
            topic=str(self.get_input("topic")),
            user_text=str(self.get_input("user_text")),
            history=tuple(conversation.history[-HISTORY_TURNS:]),
            affect=affect,
            turn_index=draft.index if draft is not None else conversation.completed,
        )
        self._started = time.perf_counter()
        self._outcome = None
        self._policy_s = None
        self._filler_waited = None
        self.forget_speech()  # a filler cut off by a lost link sends no SpeechDone
        if self._policy is self.services.fallback:
            response = self.services.fallback.respond(self._context)
            self._answered_after = time.perf_counter() - self._started
            return self._finish((response, [], False))
        if self.services.worker.busy:
            return self._finish(self._fall_back("policy still busy with an earlier call"))
        self._future = self.services.worker.submit(_timed, self._policy.respond, self._context)
        if draft is not None:
            draft.extras["asked_s"] = self._waited()
        self.feedback_message = f"asking {self._policy.name}"
        return None

    def step(self) -> Status:
        if self._outcome is None:
            self._outcome = self._poll()
        if self.speaking and self.speech_step() == Status.RUNNING:
            if self._outcome is not None:
                self.feedback_message = "answer ready; finishing the filler"
            return Status.RUNNING
        if self._outcome is None:
            return Status.RUNNING
        return self._finish(self._outcome)

    def _poll(self) -> Outcome | None:
        """Wait up to one slice for the policy; say the filler or fall back when due.

        Returns the outcome once there is one (the policy's answer, or the
        fallback's after a failure or the deadline), else None. The filler waits
        at least one slice of the request, so a policy that answers within a
        tick is never preceded by one, however long the turn took before.
        """
        future = self._future
        assert future is not None and self._context is not None
        settings = self.services.settings
        fills = 0.0 < settings.filler_s < settings.deadline_s and self._filler_waited is None
        asked = time.perf_counter() - self._started
        wait = settings.deadline_s - asked
        if fills:
            wait = min(wait, max(settings.filler_s - self._waited(), settings.wait_slice_s - asked))
        if wait_briefly(future, max(0.0, min(wait, settings.wait_slice_s))):
            self._future = None
            self._answered_after = time.perf_counter() - self._started
            error = future.exception()
            if error is not None:
                log.warning("%s: %s.respond failed: %s", self.name, self._policy.name, error)
                return self._fall_back(f"policy failed: {error}")
            response, self._policy_s = future.result()
            return (response, [], False)
        asked = time.perf_counter() - self._started
        if asked >= settings.deadline_s:
            future.cancel()  # still queued: never run; running: finishes unheard
            self._future = None
            return self._fall_back(f"deadline {settings.deadline_s * 1000:.0f} ms passed")
        waited = self._waited()
        if fills and asked >= settings.wait_slice_s and waited >= settings.filler_s:
            self._say_filler(self._context, waited)
        else:
            self.feedback_message = f"waiting for {self._policy.name} ({asked * 1000:.0f} ms)"
        return None

    def _waited(self) -> float:
        """How long the person has waited for an answer, in seconds.

        Since their words arrived (`heard_at_s`, on the session clock: the
        clock the person lives on), else, in a turn without a Listen, since the
        request (real time).
        """
        draft = self.services.conversation.draft
        heard_at = draft.extras.get("heard_at_s") if draft is not None else None
        if heard_at is None:
            return time.perf_counter() - self._started
        return self.now() - heard_at

    def _say_filler(self, context: PolicyContext, waited: float) -> None:
        """Say a backchannel in the key of the person's emotion, with a gesture to match."""
        kind = reply_kind(context)
        text = filler(kind, context.turn_index)
        gesture = (
            FILLER_GESTURE.get(kind, "think") if self.services.robot.capabilities.motion else None
        )
        self.start_speech(text, gesture=gesture, animated=False, history=False)
        self._filler_waited = waited
        self.feedback_message = f"filler {text!r} after {waited * 1000:.0f} ms; still waiting"

    def _fall_back(self, why: str) -> Outcome:
        assert self._context is not None
        self._answered_after = time.perf_counter() - self._started
        response = self.services.fallback.respond(self._context)
        return (replace(response, source=f"fallback({why})"), [why], True)

    def _finish(self, outcome: Outcome) -> Status:
        response, rejected, fell_back = outcome
        context = self._context
        assert context is not None
        choice = choose_safe(
            response,
            self.services.safety,
            lambda: self.services.fallback.respond(context),
            rejected=rejected,
            fell_back=fell_back,
        )
        latency = self._answered_after
        response = replace(choice.response, latency_s=latency)
        self._outcome = None
        self._set_output("response", response)
        self._set_output("context", context)
        conversation = self.services.conversation
        draft = conversation.draft
        if draft is not None:
            draft.response_source = response.source
            draft.respond_latency_s = latency
            if self._policy_s is not None:
                draft.extras["policy_s"] = self._policy_s
            if self._filler_waited is not None:
                draft.extras["filler_s"] = self._filler_waited
        conversation.note(ResponseChosen(self.now(), response, choice.rejected, choice.fell_back))
        self.feedback_message = f"{response.source} answered in {latency * 1000:.0f} ms"
        return Status.SUCCESS

    def terminate(self, new_status: Status) -> None:
        super().terminate(new_status)
        if new_status == Status.INVALID:
            if self._future is not None:
                self._future.cancel()
            self._future = None
            self._outcome = None


def _timed(
    respond: Callable[[PolicyContext], PolicyResponse], ctx: PolicyContext
) -> tuple[PolicyResponse, float]:
    """`respond(ctx)` and the seconds it took (on the worker: the policy's own time)."""
    started = time.perf_counter()
    response = respond(ctx)
    return response, time.perf_counter() - started
