"""The interface between the Respond/Learn leaves and whatever picks the response."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Literal

from pepper_app.affect.types import FusedAffect


@dataclass(frozen=True)
class DialogueTurn:
    speaker: Literal["user", "robot"]
    text: str


@dataclass(frozen=True)
class PolicyContext:
    """What the policy knows when it must answer."""

    user_id: str
    topic: str
    user_text: str
    history: tuple[DialogueTurn, ...] = ()
    affect: FusedAffect | None = None
    turn_index: int = 0


@dataclass(frozen=True)
class PolicyResponse:
    """A response, where it came from, and what the policy expects it to earn.

    `alternatives` are the other candidates, best first, as (text, predicted
    reward): when the safety filter rejects `text`, Respond speaks the first one
    it accepts before falling back to the rules.
    """

    text: str
    source: str
    predicted_reward: float | None = None
    latency_s: float = 0.0
    query: str = ""
    extras: dict[str, float] = field(default_factory=dict)
    alternatives: tuple[tuple[str, float | None], ...] = ()


@dataclass(frozen=True)
class LearnStats:
    """What an online update did (logged to rerun and the store)."""

    updated: bool
    score: float
    kl: float = 0.0
    beta: float = 0.0
    loss: float = 0.0
    buffer_size: int = 0


class Policy(ABC):
    name: str = "policy"

    @abstractmethod
    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        """Pick a response; must return quickly (the Respond leaf enforces a deadline)."""

    def learn(self, ctx: PolicyContext, response: PolicyResponse, score: float) -> LearnStats:
        """Take the user's reaction (a score) to `response`; non-learning policies ignore it."""
        return LearnStats(updated=False, score=score)

    def save_user(self, user_id: str) -> None:  # noqa: B027 - optional hook
        """Persist what was learnt about `user_id` (no-op for non-learning policies)."""

    def load_user(self, user_id: str) -> None:  # noqa: B027 - optional hook
        """Restore what was learnt about `user_id` (no-op for non-learning policies)."""
