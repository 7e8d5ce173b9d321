"""Respond: ask the policy for a response within the deadline; keep it safe.

The policy runs on the policy worker. Past `deadline_ms` (`[policy]`, measured
in real seconds: it bounds computing time), or when the policy fails, the
rule-based fallback answers instead. Every answer then goes through
`pepper_app.policy.safety.choose_safe` (the policy's next candidate the filter
accepts, else the fallback's, else a fixed safe line). `policy="rules"` (the
control condition) always uses the rule-based policy and never sees the person's
affect.
"""

import logging
import time
from concurrent.futures import Future
from dataclasses import replace
from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import PepperLeaf, ports
from behaviours.worker import wait_briefly
from pepper_app.core.affect_types import FusedAffect
from pepper_app.core.conversation import ResponseChosen
from pepper_app.core.dialogue import PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.safety import choose_safe

log = logging.getLogger(__name__)

POLICIES = ("configured", "rules")
HISTORY_TURNS = 8


class Respond(PepperLeaf, register=False):
    """Ask the policy for a response; RUNNING until it answers or the deadline passes.

    Always SUCCESS with a safe response (module docstring: fallback, then
    `choose_safe`).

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
        self._future: Future[PolicyResponse] | None = None
        self._context: PolicyContext | None = None
        self._started = 0.0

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
        if self._policy is self.services.fallback:
            return self._finish(self.services.fallback.respond(self._context), [])
        if self.services.worker.busy:
            return self._fall_back("policy still busy with an earlier call")
        self._future = self.services.worker.submit(self._policy.respond, self._context)
        self.feedback_message = f"asking {self._policy.name}"
        return None

    def step(self) -> Status:
        future = self._future
        assert future is not None and self._context is not None
        deadline = self.services.settings.deadline_s
        remaining = deadline - (time.perf_counter() - self._started)
        if not wait_briefly(future, max(0.0, min(remaining, self.services.settings.wait_slice_s))):
            if time.perf_counter() - self._started >= deadline:
                self._future = None
                return self._fall_back(f"deadline {deadline * 1000:.0f} ms passed")
            self.feedback_message = f"waiting for {self._policy.name}"
            return Status.RUNNING
        self._future = None
        error = future.exception()
        if error is not None:
            log.warning("%s: %s.respond failed: %s", self.name, self._policy.name, error)
            return self._fall_back(f"policy failed: {error}")
        return self._finish(future.result(), [])

    def _fall_back(self, why: str) -> Status:
        assert self._context is not None
        response = self.services.fallback.respond(self._context)
        source = f"fallback({why})"
        return self._finish(replace(response, source=source), [why], fell_back=True)

    def _finish(
        self, response: PolicyResponse, rejected: list[str], *, fell_back: bool = False
    ) -> Status:
        context = self._context
        assert context is not None
        choice = choose_safe(
            response,
            self.services.safety,
            lambda: self.services.fallback.respond(context),
            rejected=rejected,
            fell_back=fell_back,
        )
        latency = time.perf_counter() - self._started
        response = replace(choice.response, latency_s=latency)
        self._set_output("response", response)
        self._set_output("context", self._context)
        conversation = self.services.conversation
        draft = conversation.draft
        if draft is not None:
            draft.response_source = response.source
            draft.respond_latency_s = latency
        conversation.note(ResponseChosen(self.now(), response, choice.rejected, choice.fell_back))
        self.feedback_message = f"{response.source} answered in {latency * 1000:.0f} ms"
        return Status.SUCCESS

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self._future = None
