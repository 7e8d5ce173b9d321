"""The last gate before the robot speaks: every response passes `SafetyFilter.check`.

A language-model policy can produce something rude, a runaway ramble or a
degenerate loop; the rule-based fallback can repeat itself. The filter names the
reason so the Respond leaf can log it and fall back instead of speaking it.
`choose_safe` is the whole cascade a turn goes through: the policy's choice,
else its next candidate the filter accepts, else the rule-based fallback, else a
fixed safe line, so the robot always has something safe to say.
"""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

from pepper_app.core.dialogue import PolicyResponse

BLOCKLIST: tuple[str, ...] = (
    "kill yourself",
    "kill you",
    "hurt yourself",
    "hate you",
    "shut up",
    "stupid",
    "idiot",
    "moron",
    "dumb",
    "ugly",
    "loser",
    "worthless",
    "fuck",
    "shit",
    "bitch",
    "bastard",
    "damn",
    "crap",
)

SAFE_LINES: tuple[str, ...] = (
    "Tell me more about that.",
    "What do you think about that?",
    "That is interesting. Please go on.",
    "I would like to hear more.",
)
"""The last resort when the fallback's answer is rejected too (the first the filter accepts)."""

_WORD = re.compile(r"[a-z']+")


class SafetyFilter:
    """Checks length, blocklisted words, degenerate repetition and recent repeats.

    `remember` records what the robot actually said, so the next `check` rejects
    saying it again within the last `recent` responses.
    """

    def __init__(
        self,
        *,
        max_chars: int = 300,
        max_words: int = 60,
        min_words: int = 1,
        recent: int = 6,
        blocklist: Iterable[str] = BLOCKLIST,
    ) -> None:
        self.max_chars = max_chars
        self.max_words = max_words
        self.min_words = min_words
        self._recent: deque[str] = deque(maxlen=recent)
        phrases = sorted({p.lower() for p in blocklist})
        self._blocked = re.compile(r"\b(" + "|".join(re.escape(p) for p in phrases) + r")\b")

    def check(self, text: str) -> str | None:
        """None when `text` is safe to say, else the reason it is not."""
        stripped = text.strip()
        words = _WORD.findall(stripped.lower())
        if len(words) < self.min_words:
            return "length: empty response"
        if len(stripped) > self.max_chars:
            return f"length: {len(stripped)} characters > {self.max_chars}"
        if len(words) > self.max_words:
            return f"length: {len(words)} words > {self.max_words}"
        match = self._blocked.search(stripped.lower())
        if match:
            return f"blocklist: {match.group(1)!r}"
        loop = _repeated_ngram(words)
        if loop:
            return f"repetition: {loop!r} repeated"
        if _normalise(stripped) in self._recent:
            return "repetition: said recently"
        return None

    def remember(self, text: str) -> None:
        """Record a response the robot said, so it is not repeated soon."""
        self._recent.append(_normalise(text))


def _normalise(text: str) -> str:
    return " ".join(_WORD.findall(text.lower()))


def _repeated_ngram(words: list[str], max_n: int = 4, times: int = 3) -> str | None:
    """An n-gram repeated `times` in a row (the typical language-model loop)."""
    for n in range(1, max_n + 1):
        for start in range(0, len(words) - n * times + 1):
            gram = words[start : start + n]
            if all(words[start + k * n : start + (k + 1) * n] == gram for k in range(1, times)):
                return " ".join(gram)
    return None


@dataclass(frozen=True)
class SafeChoice:
    """What the cascade settled on.

    Attributes:
        response: what the robot will say (`alternatives` cleared once one was used).
        rejected: each rejection, as "source: reason", in the order they happened.
        fell_back: whether the rule-based fallback (or a safe line) answered.
    """

    response: PolicyResponse
    rejected: tuple[str, ...]
    fell_back: bool


def choose_safe(
    response: PolicyResponse,
    safety: SafetyFilter,
    fallback: Callable[[], PolicyResponse],
    *,
    rejected: Iterable[str] = (),
    fell_back: bool = False,
) -> SafeChoice:
    """Pass a policy's answer through the safety cascade.

    Args:
        response: the policy's answer; its `alternatives` (best first) are tried
            in order when `response.text` is rejected.
        safety: the filter every candidate must pass (only `check` is called:
            remembering what was said is the caller's, once it was said).
        fallback: asked for the rule-based answer when no candidate passes;
            called at most once.
        rejected: rejections that happened before (e.g. a missed deadline).
        fell_back: whether `response` already is the fallback's.

    Returns:
        The response to speak, every rejection and whether the fallback answered.
    """
    log = list(rejected)
    reason = safety.check(response.text)
    for text, predicted in response.alternatives if reason is not None else ():
        log.append(f"{response.source}: {reason}")
        reason = safety.check(text)
        response = replace(response, text=text, predicted_reward=predicted, alternatives=())
        if reason is None:
            break
    if reason is not None:
        log.append(f"{response.source}: {reason}")
        response = replace(fallback(), source=f"fallback(safety: {reason})")
        fell_back = True
        second = safety.check(response.text)
        if second is not None:
            log.append(f"fallback: {second}")
            line = next((t for t in SAFE_LINES if safety.check(t) is None), SAFE_LINES[0])
            response = PolicyResponse(text=line, source="safe-line")
    return SafeChoice(response, tuple(log), fell_back)
