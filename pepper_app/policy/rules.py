"""The rule-based chit-chat: the control condition of a study and the safe fallback.

It reads only the words of the user's answer (never their affect), so the
baseline condition differs from the emotion-aware one exactly by affect and
learning. Each topic has its own follow-up questions; a few keyword rules pick
an acknowledgement first. Choices are seeded and avoid the recent lines.
"""

from __future__ import annotations

import random
import re
import time
from collections import deque

from pepper_app.core.dialogue import PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.vocabulary import TOPICS

FOLLOW_UPS: dict[str, tuple[str, ...]] = {
    "travel": (
        "Where would you like to travel next?",
        "What is the best place you have ever visited?",
        "Do you prefer travel to the mountains or to the sea?",
        "What do you pack first when you travel?",
    ),
    "food": (
        "What is your favourite food?",
        "Do you like to cook, or do you prefer to eat out?",
        "What food reminds you of home?",
        "Which new food would you like to try?",
    ),
    "music": (
        "What music do you listen to most?",
        "Do you play an instrument, or would you like to learn one?",
        "Which song always puts you in a good mood?",
        "Have you been to a concert or a music festival lately?",
    ),
    "movies": (
        "What is the last movie you watched?",
        "Do you prefer comedies or dramas when you watch movies?",
        "Which movie could you watch again and again?",
        "Do you watch movies at home or at the cinema?",
    ),
    "sports": (
        "Do you play any sports yourself?",
        "Which sports team do you follow?",
        "Do you prefer watching sports or playing them?",
        "What sport would you like to try one day?",
    ),
    "family": (
        "Do you have a big family?",
        "What do you like to do with your family at the weekend?",
        "Who in your family do you talk to most?",
        "Is there a family tradition you enjoy?",
    ),
    "work": (
        "What do you do for work?",
        "What is the best part of your work?",
        "How do you relax after work?",
        "What would be your dream work?",
    ),
    "pets": (
        "Do you have any pets?",
        "Are you more of a cat person or a dog person when it comes to pets?",
        "What pets did you have as a child?",
        "Which animal would you love to have as one of your pets?",
    ),
    "weather": (
        "What kind of weather do you like best?",
        "How is the weather where you live these days?",
        "What do you like to do when the weather is rainy?",
        "Do you prefer hot weather or cold weather?",
    ),
    "books": (
        "What are you reading at the moment, any good books?",
        "Which books did you love as a child?",
        "Do you prefer paper books or e-books?",
        "Which author of books would you like to meet?",
    ),
}

GENERIC_FOLLOW_UPS: tuple[str, ...] = (
    "Tell me more about {topic}.",
    "What else do you think about {topic}?",
    "What do you enjoy most about {topic}?",
)

_NEGATIVE = frozenset(
    (
        "no",
        "not",
        "never",
        "bad",
        "sad",
        "hate",
        "awful",
        "terrible",
        "boring",
        "tired",
        "worried",
        "angry",
        "annoyed",
        "lonely",
        "sick",
        "afraid",
        "scared",
        "upset",
        "difficult",
        "hard",
        "miss",
        "lost",
    )
)
_POSITIVE = frozenset(
    (
        "yes",
        "love",
        "like",
        "great",
        "good",
        "fun",
        "nice",
        "awesome",
        "amazing",
        "wonderful",
        "happy",
        "enjoy",
        "favourite",
        "favorite",
        "best",
        "beautiful",
        "fantastic",
        "cool",
        "excited",
    )
)
_WORD = re.compile(r"[a-z']+")

ACKS: dict[str, tuple[str, ...]] = {
    "negative": ("I see, that sounds hard.", "I understand.", "Thank you for telling me."),
    "positive": ("That sounds great!", "How nice!", "I like that too."),
    "question": ("Good question.", "Let me think.", "Interesting question."),
    "short": ("I see.", "Okay.", "Alright."),
    "none": ("I didn't quite hear you.", "Let's keep talking."),
    "other": ("Interesting.", "Oh, really?", "I see what you mean."),
}


class RulePolicy(Policy):
    """Keyword acknowledgement + a topic follow-up question, never the same line twice running."""

    name = "rules"

    def __init__(self, *, seed: int = 0, memory: int = 6) -> None:
        self._rng = random.Random(seed)
        self._memory = max(1, memory)
        self._recent: deque[str] = deque(maxlen=self._memory)

    def reseed(self, seed: int) -> None:
        """Restart the choices from `seed` (a served request's own seed)."""
        self._rng.seed(seed)

    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        start = time.perf_counter()
        kind = classify(ctx.user_text)
        topic = ctx.topic if ctx.topic in TOPICS else self._rng.choice(TOPICS)
        said = [t.text for t in ctx.history if t.speaker == "robot"]
        ack = self._pick(ACKS[kind], said)
        follow_ups = FOLLOW_UPS[topic] + tuple(g.format(topic=topic) for g in GENERIC_FOLLOW_UPS)
        question = self._pick(follow_ups, said)
        text = f"{ack} {question}"
        self._recent.append(text)
        return PolicyResponse(
            text=text,
            source=self.name,
            latency_s=time.perf_counter() - start,
            query=ctx.user_text,
        )

    def _pick(self, options: tuple[str, ...], said: list[str]) -> str:
        """A seeded choice among the options not in the recent lines or in `said`."""
        recent = [*self._recent, *said[-self._memory :]]
        fresh = [o for o in options if not any(o in r for r in recent)]
        return self._rng.choice(fresh or list(options))


def classify(text: str) -> str:
    """The keyword class of an answer: none, question, negative, positive, short or other."""
    words = _WORD.findall(text.lower())
    if not words:
        return "none"
    if text.strip().endswith("?"):
        return "question"
    negative = sum(w in _NEGATIVE for w in words)
    positive = sum(w in _POSITIVE for w in words)
    if negative > positive:
        return "negative"
    if positive > negative:
        return "positive"
    if len(words) <= 3:
        return "short"
    return "other"
