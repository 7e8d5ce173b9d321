"""The interface between the Respond/Learn leaves and whatever picks the response."""

from __future__ import annotations

from abc import ABC, abstractmethod

from pepper_app.core.dialogue import LearnStats, PolicyContext, PolicyResponse


class Policy(ABC):
    """Picks the robot's response and may learn from the reaction to it.

    The runtime never calls a policy from two threads at once (the leaves go
    through the policy worker), so an implementation need not be thread-safe;
    `respond` should return within the Respond leaf's deadline (past it the
    rule-based fallback answers).
    """

    name: str = "policy"

    @abstractmethod
    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        """Pick a response; must return quickly (the Respond leaf enforces a deadline)."""

    def learn(self, ctx: PolicyContext, response: PolicyResponse, score: float) -> LearnStats:
        """Take the user's reaction (a score) to `response`; non-learning policies ignore it."""
        return LearnStats(updated=False, score=score)

    def reseed(self, seed: int) -> None:  # noqa: B027 - optional hook
        """Restart the policy's randomness from `seed` (no-op for policies without any)."""

    def save_user(self, user_id: str) -> None:  # noqa: B027 - optional hook
        """Persist what was learnt about `user_id` (no-op for non-learning policies)."""

    def load_user(self, user_id: str) -> None:  # noqa: B027 - optional hook
        """Restore what was learnt about `user_id` (no-op for non-learning policies)."""
