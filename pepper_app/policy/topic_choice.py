"""Which topic the robot offers next: the PromptTopic leaf's decision, without a tree.

With `strategy="adaptive"` (the emotion-aware condition) the robot stays longer on
a topic the person reacts to well (mean reward above `stay_above`) and leaves one
they react to badly at once; `strategy="sequential"` (the control) changes topic
every `turns_per_topic` turns in a seeded order. When the adaptive robot changes
topic and the person's last answer named another topic ("can we talk about
sports instead?"), it goes there.

`TopicChooser` keeps the current topic and how long it has lasted; use one per
conversation, from one thread.
"""

from __future__ import annotations

import random
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from statistics import fmean
from typing import Literal, get_args

from pepper_app.policy.rules import FOLLOW_UPS
from pepper_app.policy.vocabulary import TOPICS

Strategy = Literal["adaptive", "sequential"]
STRATEGIES: tuple[str, ...] = get_args(Strategy)

_MENTION = {
    topic: re.compile(
        rf"\b{re.escape(topic[:-1] if topic.endswith('s') else topic)}(?:s|es|ling|ing)?\b"
    )
    for topic in TOPICS
}


def mentioned_topics(text: str) -> list[str]:
    """The topics a text names, in the order it names them ("sport", "movie" count)."""
    lowered = text.lower()
    found = [(m.start(), t) for t, rx in _MENTION.items() if (m := rx.search(lowered))]
    return [t for _, t in sorted(found)]


@dataclass(frozen=True)
class TopicChoice:
    """The topic of the next turn.

    Attributes:
        topic: one of `TOPICS`.
        changed: whether it differs from the previous turn's (then it is introduced).
        requested: whether the person asked for it in their last answer.
    """

    topic: str
    changed: bool
    requested: bool


class TopicChooser:
    """Decides each turn's topic from how the person reacted to the current one.

    Args:
        strategy: "adaptive" or "sequential".
        turns_per_topic: turns on a topic before a change (adaptive: doubled while
            the person is pleased); at least 1.
        stay_above: the mean reward above which the adaptive robot stays longer.
        seed: seeds the order in which fresh topics are offered.

    Raises:
        ValueError: an unknown strategy or `turns_per_topic` < 1.
    """

    def __init__(
        self,
        strategy: str = "adaptive",
        turns_per_topic: int = 2,
        stay_above: float = 0.3,
        seed: int = 0,
    ) -> None:
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy={strategy!r}: expected one of {', '.join(STRATEGIES)}")
        if turns_per_topic < 1:
            raise ValueError(f"turns_per_topic={turns_per_topic}: expected an integer >= 1")
        self.strategy = strategy
        self.turns_per_topic = turns_per_topic
        self.stay_above = stay_above
        self._order = list(TOPICS)
        random.Random(seed).shuffle(self._order)
        self.topic: str | None = None
        self._turns_on_topic = 0

    def next(
        self,
        last_user_text: str,
        topics_used: Sequence[str],
        topic_rewards: Mapping[str, Sequence[float]],
    ) -> TopicChoice:
        """Choose the next turn's topic and count it as chosen.

        Args:
            last_user_text: the person's last answer ("" before they said anything).
            topics_used: the topics introduced so far, oldest first.
            topic_rewards: the rewards each topic earned, oldest first.

        Returns:
            The topic, and whether it changed or was asked for.
        """
        current = self.topic
        if current is not None and not self._should_change(current, topic_rewards):
            self._turns_on_topic += 1
            return TopicChoice(current, changed=False, requested=False)
        requested = self._requested(last_user_text)
        if requested:
            topic = requested[0]
        else:
            used = set(topics_used)
            fresh = [t for t in self._order if t not in used]
            topic = fresh[0] if fresh else self._order[len(used) % len(self._order)]
        if topic == current:
            self._turns_on_topic += 1
            return TopicChoice(topic, changed=False, requested=False)
        self.topic = topic
        self._turns_on_topic = 1
        return TopicChoice(topic, changed=True, requested=bool(requested))

    def _requested(self, last_user_text: str) -> list[str]:
        if self.strategy != "adaptive":
            return []
        return [t for t in mentioned_topics(last_user_text) if t != self.topic]

    def _should_change(self, topic: str, topic_rewards: Mapping[str, Sequence[float]]) -> bool:
        if self.strategy == "sequential":
            return self._turns_on_topic >= self.turns_per_topic
        rewards = list(topic_rewards.get(topic, []))
        mood = fmean(rewards[-self.turns_per_topic :]) if rewards else 0.0
        if mood < 0.0:
            return True
        limit = 2 * self.turns_per_topic if mood > self.stay_above else self.turns_per_topic
        return self._turns_on_topic >= limit


def introduction(topic: str, requested: bool, said: Sequence[str]) -> str:
    """What the robot says to open a topic: an opening and a question not asked yet."""
    question = next(
        (q for q in FOLLOW_UPS[topic] if not any(q in s for s in said)), FOLLOW_UPS[topic][0]
    )
    opening = f"Sure, let's talk about {topic}." if requested else f"Let's talk about {topic}."
    return f"{opening} {question}"
