"""PromptTopic: open the turn, pick its topic, and introduce the topic when it changes.

Topics come from `pepper_app.policy.vocabulary.TOPICS`. With `strategy="adaptive"` (the
emotion-aware condition) the robot stays longer on a topic the person reacts to
well (mean reward above `stay_above`) and leaves one they react to badly at once;
`strategy="sequential"` (the control) changes topic every `turns_per_topic`
turns in a seeded order. When the adaptive robot changes topic and the
person's last answer named another topic ("can we talk about sports
instead?"), it goes there. When the topic stays, nothing is said: the robot's
previous response already ended with a question.
"""

import random
import re
from statistics import fmean
from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import ports
from behaviours.speech import SpeakingLeaf
from pepper_app.policy.rules import FOLLOW_UPS
from pepper_app.policy.vocabulary import TOPICS

STRATEGIES = ("adaptive", "sequential")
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


class PromptTopic(SpeakingLeaf, register=False):
    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports(topic=PortInformation(str, description="the topic of this turn"))

    def __init__(
        self,
        name: str,
        strategy: str = "adaptive",
        turns_per_topic: int = 2,
        stay_above: float = 0.3,
        seed: int = 0,
        **kwargs: Any,
    ) -> None:
        super().__init__(name=name, **kwargs)
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy={strategy!r}: expected one of {', '.join(STRATEGIES)}")
        if turns_per_topic < 1:
            raise ValueError(f"turns_per_topic={turns_per_topic}: expected an integer >= 1")
        self.strategy = strategy
        self.turns_per_topic = turns_per_topic
        self.stay_above = stay_above
        self._order = list(TOPICS)
        random.Random(seed).shuffle(self._order)
        self._topic: str | None = None
        self._turns_on_topic = 0

    def begin(self) -> Status | None:
        conversation = self.services.conversation
        draft = conversation.begin_turn(self.now())
        topic = self._next_topic()
        draft.topic = topic
        self._set_output("topic", topic)
        if topic == self._topic:
            self._turns_on_topic += 1
            self.feedback_message = f"turn {draft.index + 1}: staying on {topic}"
            return Status.SUCCESS
        requested = topic in self._requested()
        self._topic = topic
        self._turns_on_topic = 1
        conversation.topics_used.append(topic)
        said = {t.text for t in conversation.history if t.speaker == "robot"}
        question = next(
            (q for q in FOLLOW_UPS[topic] if not any(q in s for s in said)), FOLLOW_UPS[topic][0]
        )
        opening = f"Sure, let's talk about {topic}." if requested else f"Let's talk about {topic}."
        self.start_speech(f"{opening} {question}")
        self.feedback_message = f"turn {draft.index + 1}: introducing {topic}" + (
            " (asked for)" if requested else ""
        )
        return None

    def step(self) -> Status:
        return self.speech_step()

    def _requested(self) -> list[str]:
        """Topics the person named in their last answer (adaptive strategy only)."""
        if self.strategy != "adaptive":
            return []
        history = self.services.conversation.history
        last = next((t.text for t in reversed(history) if t.speaker == "user"), "")
        return [t for t in mentioned_topics(last) if t != self._topic]

    def _next_topic(self) -> str:
        current = self._topic
        if current is not None and not self._should_change(current):
            return current
        requested = self._requested()
        if requested:
            return requested[0]
        used = set(self.services.conversation.topics_used)
        fresh = [t for t in self._order if t not in used]
        return fresh[0] if fresh else self._order[len(used) % len(self._order)]

    def _should_change(self, topic: str) -> bool:
        if self.strategy == "sequential":
            return self._turns_on_topic >= self.turns_per_topic
        rewards = self.services.conversation.topic_rewards.get(topic, [])
        mood = fmean(rewards[-self.turns_per_topic :]) if rewards else 0.0
        if mood < 0.0:
            return True
        limit = 2 * self.turns_per_topic if mood > self.stay_above else self.turns_per_topic
        return self._turns_on_topic >= limit
