"""The coherence term of the PPO training score: answer what was said, in tune with the mood.

A separate, switchable term added beside the psychological reward (which stays the
paper's reward r, `pepper_app.policy.reward`) when `pepper-app policy train` scores
a sampled response. For a response c to the prompt's last user line u, said with
the prompt's mood tag e, PPO is given

    score = r(c) + weight * ( relevance * min(cos(u, c), RELEVANCE_CAP)
                              - congruence * [not congruent(e, stance(c))] )

with cos the plain all-MiniLM-L6-v2 sentence similarity of the ranking term
(`pepper_app.policy.coherence.embed`) and `stance` / `congruent` the documented
rules of `pepper_app.policy.quality` (the stance read from phrases, then from the
text emotion model's probabilities for the response). Why each part:

- congruence: r rewards a response for reading as positive, so without a check PPO
  learns to cheer at everyone, sadness and fear included; the penalty makes an
  incongruent stance cost more than the reward it earns (r spans [-1.2, 1.2]).
- relevance: a cheerful line that ignores what was said is the other half of that
  shortcut. The cosine is capped at `RELEVANCE_CAP` (about what a fitting human
  reply reaches) so that parroting the user's words earns no more than answering
  them.

There is no fluency part (the ranking term has one): rewarding the policy's own
log-probability would reward repeating its likeliest lines. Fluency is kept by the
KL penalty to the frozen reference LM and, where asked for, by mixing the
pre-training loss into each update (`pepper_app.policy.pretrain_mix`). `weight` 0
switches the term off and leaves the scores exactly the psychological reward.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pepper_app.core.affect_types import EMOTIONS
from pepper_app.core.errors import ConfigError
from pepper_app.policy.prompting import USER
from pepper_app.policy.quality import congruent, stance

RELEVANCE_CAP = 0.5
EmotionReader = Callable[[Sequence[str]], np.ndarray]
Encoder = Callable[[Sequence[str]], np.ndarray]

_MOOD = re.compile(r"\[mood:\s*([a-z]+)\s*\]")


@dataclass(frozen=True)
class CoherenceRewardConfig:
    """The term's weights (`policy train --coherence-weight/-relevance/-congruence`).

    Attributes:
        weight: the term's overall weight beside r; 0 switches it off.
        relevance: weight of the capped utterance/response cosine inside the term.
        congruence: the penalty of a stance that does not fit the mood, inside the term.
    """

    weight: float = 0.0
    relevance: float = 1.0
    congruence: float = 1.0

    @property
    def active(self) -> bool:
        return self.weight != 0.0 and (self.relevance != 0.0 or self.congruence != 0.0)

    def validate(self) -> None:
        """Raises ConfigError naming the field when a weight is negative or not finite."""
        for name in ("weight", "relevance", "congruence"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value <= 100.0):
                raise ConfigError("coherence reward", name, value, "a number in [0, 100]")

    def to_dict(self) -> dict[str, Any]:
        """What a checkpoint's metadata records (the cap included, so a run says it all)."""
        return {
            "weight": self.weight,
            "relevance": self.relevance,
            "congruence": self.congruence,
            "relevance_cap": RELEVANCE_CAP,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> CoherenceRewardConfig:
        """The inverse of `to_dict`; None (a checkpoint from before the term) is off."""
        if not data:
            return cls()
        return cls(
            weight=float(data["weight"]),
            relevance=float(data["relevance"]),
            congruence=float(data["congruence"]),
        )


def prompt_parts(prompt: str) -> tuple[str, str]:
    """The last user line and the mood tag of a corpus-format prompt.

    Returns:
        (user text, emotion); "" when the prompt has no `User:` line, and
        "neutral" when it has no mood tag or an unknown one.
    """
    user = ""
    for line in prompt.splitlines():
        stripped = line.strip()
        if stripped.startswith(USER):
            user = stripped[len(USER) :].strip()
    match = _MOOD.search(prompt)
    emotion = match.group(1) if match and match.group(1) in EMOTIONS else "neutral"
    return user, emotion


class CoherenceReward:
    """Computes the term for batches of (prompt, response); not thread-safe.

    Args:
        config: the weights.
        emotions: the text emotion model's (n, 7) probabilities for texts; None reads
            the stance from phrases only.
        encode: (n, 384) L2-normalised sentence embeddings (default: the plain
            MiniLM of `pepper_app.policy.coherence.embed`).
    """

    def __init__(
        self,
        config: CoherenceRewardConfig,
        *,
        emotions: EmotionReader | None = None,
        encode: Encoder | None = None,
    ) -> None:
        config.validate()
        self.config = config
        self.emotions = emotions
        if encode is None:
            from pepper_app.policy.coherence import embed

            encode = embed
        self.encode = encode

    def parts(
        self, prompts: Sequence[str], responses: Sequence[str]
    ) -> tuple[list[float], list[bool]]:
        """Each response's capped cosine to its user line, and whether its stance fits.

        A blank response or a prompt without a user line has cosine 0.

        Raises:
            ValueError: prompts and responses differ in number.
        """
        if len(prompts) != len(responses):
            raise ValueError(f"{len(prompts)} prompts but {len(responses)} responses")
        said = [prompt_parts(p) for p in prompts]
        cosines = [0.0] * len(responses)
        pairs = [i for i, r in enumerate(responses) if r.strip() and said[i][0]]
        if pairs and self.config.relevance != 0.0:
            rows = np.asarray(
                self.encode([said[i][0] for i in pairs] + [responses[i] for i in pairs]),
                dtype=np.float64,
            )
            n = len(pairs)
            for k, i in enumerate(pairs):
                cosines[i] = min(float(rows[k] @ rows[n + k]), RELEVANCE_CAP)
        probs: list[list[float] | None] = [None] * len(responses)
        readable = [i for i, r in enumerate(responses) if r.strip()]
        if readable and self.emotions is not None and self.config.congruence != 0.0:
            table = np.asarray(self.emotions([responses[i] for i in readable]))
            for k, i in enumerate(readable):
                probs[i] = table[k].tolist()
        fits = [
            congruent(emotion, stance(text, probs[i]))
            for i, ((_, emotion), text) in enumerate(zip(said, responses, strict=True))
        ]
        return cosines, fits

    def bonus(self, prompts: Sequence[str], responses: Sequence[str]) -> list[float]:
        """What to add to each response's psychological reward (all 0 when off)."""
        cfg = self.config
        if not cfg.active:
            return [0.0] * len(responses)
        cosines, fits = self.parts(prompts, responses)
        return [
            cfg.weight * (cfg.relevance * cos - cfg.congruence * (0.0 if fit else 1.0))
            for cos, fit in zip(cosines, fits, strict=True)
        ]
