"""Answer typed utterances with a policy, outside the behaviour tree (`policy respond`, `chat`).

`Responder` builds the policy's context the way a live turn does (topic, recent
turns, the person's affect as the text model reads it), asks the policy, and
passes the answer through the Respond leaf's own safety cascade
(`pepper_app.policy.safety.choose_safe`: the chosen candidate, else the policy's
next candidate the `SafetyFilter` accepts, else the rule-based fallback, else a
safe line). There is no deadline here: the latency is measured, not
enforced. Not thread-safe: one Responder per conversation.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from pepper_app.core.affect_types import FusedAffect
from pepper_app.core.dialogue import DialogueTurn, PolicyContext
from pepper_app.policy.base import Policy
from pepper_app.policy.prompting import emotion_tag
from pepper_app.policy.quality import percentile
from pepper_app.policy.rules import RulePolicy
from pepper_app.policy.safety import SafetyFilter, choose_safe
from pepper_app.policy.vocabulary import TOPICS

if TYPE_CHECKING:
    from pepper_app.affect.text import TextAffectModel
    from pepper_app.policy.config import PolicyConfig

AffectReader = Callable[[str, Sequence[str]], FusedAffect | None]
TopicGuesser = Callable[[str], str]
HISTORY_TURNS = 8


@dataclass(frozen=True)
class Reply:
    """One answered utterance: what was said, what the policy weighed, and how long it took."""

    user: str
    topic: str
    emotion: str
    response: str
    candidates: tuple[tuple[str, float | None], ...]
    source: str
    latency_ms: float
    rejected: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "user": self.user,
            "topic": self.topic,
            "emotion": self.emotion,
            "response": self.response,
            "candidates": [{"text": t, "score": s} for t, s in self.candidates],
            "source": self.source,
            "latency_ms": round(self.latency_ms, 2),
            "rejected": list(self.rejected),
        }


def text_affect_reader(model: TextAffectModel) -> AffectReader:
    """The person's affect from their words alone, the earlier user turns as context."""

    def read(text: str, context: Sequence[str]) -> FusedAffect | None:
        if not text.strip():
            return None
        affect = model.predict([text], [list(context)])[0]
        return FusedAffect(fused=affect, per_modality={"text": affect})

    return read


def topic_guesser(encode: Callable[[Sequence[str]], np.ndarray]) -> TopicGuesser:
    """A guesser of an utterance's topic: the topic with the phrase nearest it under `encode`.

    `encode` gives L2-normalised sentence embeddings (e.g.
    `pepper_app.policy.coherence.embed`); the guess is one of `TOPICS`.

    A topic's phrases are its name and its things in the corpus's phrase banks
    (`data/templates.json`: "the snow", "my dog" ...).
    """
    from pepper_app.policy.corpus import templates_path

    banks = json.loads(templates_path().read_text(encoding="utf-8"))["topics"]
    owners: list[int] = []
    phrases: list[str] = []
    for index, topic in enumerate(TOPICS):
        for phrase in [banks[topic]["name"], *banks[topic]["things"]]:
            owners.append(index)
            phrases.append(phrase)
    table = np.asarray(encode(phrases))
    topic_of = np.asarray(owners)

    def guess(text: str) -> str:
        if not text.strip():
            return TOPICS[0]
        scores = table @ np.asarray(encode([text]))[0]
        return TOPICS[int(topic_of[int(np.argmax(scores))])]

    return guess


class Responder:
    """A policy answering one utterance at a time, safety-checked like a live turn.

    Args:
        policy: what answers.
        fallback: what answers when every candidate is rejected (a `RulePolicy`
            by default).
        read_affect: the person's affect from their words (None: unknown).
        guess_topic: a topic for utterances given without one (None: `TOPICS[0]`).
        keep_history: carry the conversation (chat) rather than answer each
            utterance afresh (a file of unrelated lines); with it the safety
            filter also rejects repeating a recent answer.
        user_id: the id the policy sees.
    """

    def __init__(
        self,
        policy: Policy,
        *,
        fallback: Policy | None = None,
        read_affect: AffectReader | None = None,
        guess_topic: TopicGuesser | None = None,
        keep_history: bool = False,
        user_id: str = "cli",
    ) -> None:
        self.policy = policy
        self.fallback = fallback if fallback is not None else RulePolicy(seed=0)
        self.read_affect = read_affect
        self.guess_topic = guess_topic
        self.keep_history = keep_history
        self.user_id = user_id
        self.safety = SafetyFilter(recent=6 if keep_history else 1)
        self.history: list[DialogueTurn] = []
        self.turns = 0

    def context(self, user_text: str, topic: str | None) -> PolicyContext:
        """What the policy is asked for `user_text` (the topic guessed when None)."""
        if topic is None:
            topic = self.guess_topic(user_text) if self.guess_topic else TOPICS[0]
        earlier = [t.text for t in self.history if t.speaker == "user"]
        affect = self.read_affect(user_text, earlier) if self.read_affect else None
        return PolicyContext(
            user_id=self.user_id,
            topic=topic,
            user_text=user_text,
            history=tuple(self.history[-HISTORY_TURNS:]),
            affect=affect,
            turn_index=self.turns,
        )

    def answer(self, user_text: str, topic: str | None = None) -> Reply:
        """The safety-checked answer to `user_text`; the conversation moves on if kept."""
        return self.answer_context(self.context(user_text, topic))

    def answer_context(self, ctx: PolicyContext) -> Reply:
        """The safety-checked answer for a ready context (e.g. a corpus exchange's)."""
        user_text = ctx.user_text
        start = time.perf_counter()
        response = self.policy.respond(ctx)
        candidates = ((response.text, response.predicted_reward), *response.alternatives)
        choice = choose_safe(response, self.safety, lambda: self.fallback.respond(ctx))
        text, source = choice.response.text, choice.response.source
        latency_ms = (time.perf_counter() - start) * 1000.0
        if self.keep_history:
            self.safety.remember(text)
            self.history += [DialogueTurn("user", user_text), DialogueTurn("robot", text)]
        self.turns += 1
        return Reply(
            user=user_text,
            topic=ctx.topic,
            emotion=emotion_tag(ctx.affect),
            response=text,
            candidates=tuple(candidates),
            source=source,
            latency_ms=latency_ms,
            rejected=choice.rejected,
        )


def make_responder(config: PolicyConfig, *, seed: int, keep_history: bool) -> Responder:
    """The policy `config` names, answering as a `Responder` for the user "cli".

    The default text model reads the person's affect from their words (for the GPT
    policy; the rules ignore it) and MiniLM similarity guesses a missing topic.

    Raises:
        PepperAppError: the policy or the text model cannot load.
    """
    from pepper_app.affect.text import TextAffectModel
    from pepper_app.policy.coherence import embed
    from pepper_app.policy.factory import build_policy

    text_model = TextAffectModel.load_default()
    policy = build_policy(config, seed=seed, user_id="cli", text_model=text_model)
    return Responder(
        policy,
        read_affect=text_affect_reader(text_model) if config.kind == "gpt" else None,
        guess_topic=topic_guesser(embed),
        keep_history=keep_history,
    )


@dataclass
class ReplyTally:
    """What a run of replies came to: latencies, safety rejections, answers by source."""

    latencies: list[float] = field(default_factory=list)
    rejected: int = 0
    sources: dict[str, int] = field(default_factory=dict)

    def add(self, reply: Reply) -> None:
        """Count one reply (its source without the parenthesised detail)."""
        self.latencies.append(reply.latency_ms)
        self.rejected += len(reply.rejected)
        kind = reply.source.split("(", 1)[0]
        self.sources[kind] = self.sources.get(kind, 0) + 1

    def to_dict(self) -> dict[str, Any]:
        """Replies answered, latency p50/p95 in ms, safety rejections, sources."""
        return {
            "answered": len(self.latencies),
            "latency_p50_ms": round(percentile(self.latencies, 50), 2),
            "latency_p95_ms": round(percentile(self.latencies, 95), 2),
            "safety_rejections": self.rejected,
            "sources": self.sources,
        }
