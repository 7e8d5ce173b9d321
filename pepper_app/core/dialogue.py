"""What a policy reads and returns: the dialogue's data types, shared by every layer.

They live in the core so that the conversation model, the store and the bus can
carry a policy's answer without importing the policy package.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from pepper_app.core.affect_types import FusedAffect


@dataclass(frozen=True)
class DialogueTurn:
    """One line of the dialogue history: who said it and what."""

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
