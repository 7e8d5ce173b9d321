"""The bank of things simulated people say, labelled by topic and emotion.

Lines live in `sim/data/utterances.jsonl`, one JSON object per line:
{"topic": one of TOPICS, "emotion": one of EMOTIONS, "text": "..."}. A person
picks a line on the topic they want to talk about, worded in the emotion nearest
their inner affect.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pepper_app.core.affect_types import EMOTIONS
from pepper_app.core.errors import DataError
from pepper_app.policy.vocabulary import TOPICS

DEFAULT_BANK = Path(__file__).parent / "data" / "utterances.jsonl"


@dataclass(frozen=True)
class Line:
    """One line of the utterance bank: what a person may say on a topic in an emotion."""

    topic: str
    emotion: str
    text: str


class UtteranceBank:
    """Lines indexed by (topic, emotion); every cell is non-empty once loaded."""

    def __init__(self, lines: Iterable[Line]) -> None:
        self.lines: tuple[Line, ...] = tuple(lines)
        self._cells: dict[tuple[str, str], list[Line]] = {}
        for line in self.lines:
            self._cells.setdefault((line.topic, line.emotion), []).append(line)

    @classmethod
    def load(cls, path: Path = DEFAULT_BANK) -> UtteranceBank:
        """Read and check a bank file; `DataError` names the file, line and problem."""
        try:
            raw = path.read_text(encoding="utf-8").splitlines()
        except OSError as exc:
            raise DataError(f"{path}: cannot read the utterance bank ({exc})") from exc
        lines = [_parse(path, number, text) for number, text in enumerate(raw, 1) if text.strip()]
        bank = cls(lines)
        missing = [f"{t}/{e}" for t in TOPICS for e in EMOTIONS if (t, e) not in bank._cells]
        if missing:
            raise DataError(
                f"{path}: every topic/emotion pair needs a line; missing: {', '.join(missing)}"
            )
        return bank

    def cell(self, topic: str, emotion: str) -> list[Line]:
        return self._cells.get((topic, emotion), [])

    def choose(
        self,
        topic: str,
        emotion: str,
        rng: np.random.Generator,
        avoid: Iterable[str] = (),
    ) -> Line:
        """A random line for (topic, emotion), preferring ones not in `avoid`.

        Raises:
            KeyError: the bank has no line for (topic, emotion).
        """
        candidates = self.cell(topic, emotion)
        if not candidates:
            raise KeyError(f"no line for topic {topic!r} and emotion {emotion!r}")
        avoided = set(avoid)
        fresh = [c for c in candidates if c.text not in avoided] or candidates
        return fresh[int(rng.integers(len(fresh)))]


def _parse(path: Path, number: int, text: str) -> Line:
    where = f"{path}:{number}"
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(f"{where}: not valid JSON ({exc.msg})") from exc
    if not isinstance(obj, dict) or set(obj) != {"topic", "emotion", "text"}:
        raise DataError(f"{where}: expected an object with exactly topic, emotion, text")
    topic, emotion, line = obj["topic"], obj["emotion"], obj["text"]
    if topic not in TOPICS:
        raise DataError(f"{where}: unknown topic {topic!r}; expected one of {', '.join(TOPICS)}")
    if emotion not in EMOTIONS:
        raise DataError(
            f"{where}: unknown emotion {emotion!r}; expected one of {', '.join(EMOTIONS)}"
        )
    if not isinstance(line, str) or not line.strip():
        raise DataError(f"{where}: text must be a non-empty string")
    return Line(topic, emotion, line.strip())
