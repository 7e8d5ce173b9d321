"""The dialogue corpus the project ships: chit-chat exchanges over TOPICS in every STYLE.

The exchanges are generated from the hand-written phrase banks in
`data/templates.json` (user lines per topic and emotion; robot reactions,
questions, facts, cheers and comfort per style) and shipped as
`data/dialogue.jsonl`, one exchange per line::

    {"topic": "pets", "style": "question", "user_emotion": "joy", "split": "train",
     "history": [["robot", "Do you have a pet?"]], "user": "...", "robot": "..."}

It is the pretraining text of the embedded model (`pepper-app policy pretrain`)
and, through its held-out split, a source of contexts for PPO. Regenerate it with
`python -m pepper_app.policy.corpus --out pepper_app/policy/data/dialogue.jsonl`.

The split is by user line, not by generated exchange: a filled user line (before
its "Honestly, "-style prefix) is held out or not as a whole (`is_held_out_line`,
a seeded hash), an exchange is held out exactly when its user line is, and the
earlier user turns in any history are training lines. So no held-out user line,
with or without a prefix, and no held-out prompt occurs verbatim in the training
split; `split_overlap` checks a corpus for it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import random
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pepper_app.affect.circumplex import CIRCUMPLEX
from pepper_app.core.affect_types import EMOTIONS, Affect, FusedAffect
from pepper_app.core.dialogue import DialogueTurn, PolicyContext
from pepper_app.core.errors import DataError
from pepper_app.policy.prompting import format_prompt
from pepper_app.policy.vocabulary import STYLES, TOPICS

DATA_DIR = Path(__file__).parent / "data"
SPLITS: tuple[str, ...] = ("train", "held_out")
HELD_OUT_FRACTION = 0.1
DEFAULT_SIZE = 6000
# How often each emotion appears among the user lines: chit-chat is mostly light.
EMOTION_WEIGHTS: dict[str, float] = {
    "neutral": 0.24,
    "joy": 0.24,
    "surprise": 0.1,
    "anger": 0.11,
    "sadness": 0.12,
    "disgust": 0.07,
    "fear": 0.12,
}
_POSITIVE = frozenset({"joy", "surprise"})
_NEGATIVE = frozenset({"anger", "sadness", "disgust", "fear"})
_FIRST_PERSON = ("I ", "I'm ", "I've ", "I'd ", "I'll ")
_CHOICE = re.compile(r"\{([^{}]*\|[^{}]*)\}")


def default_corpus_path() -> Path:
    """The shipped corpus."""
    return DATA_DIR / "dialogue.jsonl"


def templates_path() -> Path:
    """The shipped templates the corpus is generated from."""
    return DATA_DIR / "templates.json"


@dataclass(frozen=True)
class Exchange:
    """One user line and the robot's answer in one style."""

    topic: str
    style: str
    user_emotion: str
    user: str
    robot: str
    history: tuple[DialogueTurn, ...] = ()
    split: str = "train"

    def prompt(self) -> str:
        return format_prompt(self.topic, self.user, self.user_emotion, self.history)

    def context(self, user_id: str = "corpus") -> PolicyContext:
        """The exchange as the policy sees it live, its emotion label as a sure fused affect."""
        probs = tuple(1.0 if e == self.user_emotion else 0.0 for e in EMOTIONS)
        valence, arousal = CIRCUMPLEX[self.user_emotion]
        return PolicyContext(
            user_id=user_id,
            topic=self.topic,
            user_text=self.user,
            history=self.history,
            affect=FusedAffect(fused=Affect(probs, valence, arousal, 1.0, "label")),
            turn_index=len(self.history) // 2,
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "topic": self.topic,
            "style": self.style,
            "user_emotion": self.user_emotion,
            "split": self.split,
            "history": [[t.speaker, t.text] for t in self.history],
            "user": self.user,
            "robot": self.robot,
        }


def _bad(path: Path, line: int, problem: str) -> DataError:
    return DataError(f"{path}: line {line}: {problem}")


def _parse(record: Any, path: Path, line: int) -> Exchange:
    if not isinstance(record, dict):
        raise _bad(path, line, "expected a JSON object")
    for key in ("topic", "style", "user_emotion", "user", "robot"):
        if not isinstance(record.get(key), str) or not record[key].strip():
            raise _bad(path, line, f"field '{key}' must be a non-empty string")
    if record["topic"] not in TOPICS:
        raise _bad(path, line, f"topic {record['topic']!r} is not one of {', '.join(TOPICS)}")
    if record["style"] not in STYLES:
        raise _bad(path, line, f"style {record['style']!r} is not one of {', '.join(STYLES)}")
    if record["user_emotion"] not in EMOTIONS:
        raise _bad(
            path,
            line,
            f"user_emotion {record['user_emotion']!r} is not one of {', '.join(EMOTIONS)}",
        )
    split = record.get("split", "train")
    if split not in SPLITS:
        raise _bad(path, line, f"split {split!r} is not one of {', '.join(SPLITS)}")
    history: list[DialogueTurn] = []
    turns = record.get("history", [])
    if not isinstance(turns, list):
        raise _bad(path, line, 'history must be a list of ["user"|"robot", text] pairs')
    for i, turn in enumerate(turns):
        ok = (
            isinstance(turn, list)
            and len(turn) == 2
            and turn[0] in ("user", "robot")
            and isinstance(turn[1], str)
        )
        if not ok:
            raise _bad(path, line, f'history[{i}] must be ["user"|"robot", text]')
        history.append(DialogueTurn(speaker=turn[0], text=turn[1]))
    return Exchange(
        topic=record["topic"],
        style=record["style"],
        user_emotion=record["user_emotion"],
        user=record["user"],
        robot=record["robot"],
        history=tuple(history),
        split=split,
    )


def load_corpus(path: Path | None = None, *, split: str | None = None) -> list[Exchange]:
    """Read a corpus JSONL file (the shipped one by default), optionally one split only.

    Raises:
        DataError: an unknown split, an unreadable file, a byte that is not UTF-8 or
            a malformed line (each named by its line number), or no exchanges at all.
    """
    path = default_corpus_path() if path is None else Path(path)
    if split is not None and split not in SPLITS:
        raise DataError(f"corpus split {split!r}: expected one of {', '.join(SPLITS)}")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: cannot read the dialogue corpus ({exc})") from exc
    try:
        lines = data.decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise _bad(
            path,
            data.count(b"\n", 0, exc.start) + 1,
            f"byte {data[exc.start]:#04x} is not UTF-8: expected UTF-8 JSON lines",
        ) from None
    exchanges: list[Exchange] = []
    for number, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            record = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise _bad(path, number, f"not valid JSON ({exc.msg})") from exc
        except (ValueError, RecursionError):  # an int past the digit limit; nesting too deep
            raise _bad(
                path,
                number,
                "not a JSON line this reader takes (a number too long or "
                "arrays/objects nested too deep): expected one exchange object",
            ) from None
        exchange = _parse(record, path, number)
        if split is None or exchange.split == split:
            exchanges.append(exchange)
    if not exchanges:
        which = f" in split {split!r}" if split else ""
        raise DataError(f"{path}: no exchanges{which}; expected JSONL lines of exchanges")
    return exchanges


def write_corpus(path: Path, exchanges: Iterable[Exchange]) -> int:
    """Write `exchanges` to `path` as JSONL (parents created); how many were written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    count = 0
    with path.open("w", encoding="utf-8") as out:
        for exchange in exchanges:
            out.write(json.dumps(exchange.to_json(), ensure_ascii=False) + "\n")
            count += 1
    return count


def is_held_out_line(core: str, seed: int = 0) -> bool:
    """Whether the user line `core` (before any prefix) belongs to the held-out split.

    A seeded hash of the line, so every exchange and history that uses the line
    agrees, whatever the order of generation; about `HELD_OUT_FRACTION` of the
    distinct lines are held out.
    """
    digest = hashlib.sha256(f"{seed}\n{core}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2**64 < HELD_OUT_FRACTION


@dataclass(frozen=True)
class SplitOverlap:
    """Held-out user lines and prompts that also occur verbatim in the training split."""

    user_lines: tuple[str, ...]
    prompts: tuple[str, ...]

    def __bool__(self) -> bool:
        return bool(self.user_lines or self.prompts)


def split_overlap(exchanges: Iterable[Exchange]) -> SplitOverlap:
    """What of the held-out split occurs verbatim in the training split.

    A held-out user line counts when a training exchange has it as its user line
    or as a user turn of its history; a held-out prompt when it is a training
    exchange's prompt.
    """
    items = list(exchanges)
    train = [e for e in items if e.split == "train"]
    held = [e for e in items if e.split == "held_out"]
    train_lines = {e.user for e in train} | {
        t.text for e in train for t in e.history if t.speaker == "user"
    }
    train_prompts = {e.prompt() for e in train}
    lines = sorted({e.user for e in held} & train_lines)
    prompts = sorted({e.prompt() for e in held} & train_prompts)
    return SplitOverlap(user_lines=tuple(lines), prompts=tuple(prompts))


class _Generator:
    """Fills the phrase banks; every choice goes through one seeded RNG."""

    def __init__(self, templates: dict[str, Any], seed: int) -> None:
        self.t = templates
        self.seed = seed
        self.rng = random.Random(seed)

    def pick(self, options: Sequence[str]) -> str:
        return options[self.rng.randrange(len(options))]

    def user_line(self, topic: str, emotion: str) -> tuple[str, str | None, str]:
        """(the line, the thing it names or None, its core: the line before the prefix)."""
        bank = self.t["topics"][topic]
        template = self.pick(bank["user"][emotion])
        thing = self.pick(bank["things"]) if "{thing}" in template else None
        text = _CHOICE.sub(lambda m: self.pick(m.group(1).split("|")), template)
        text = text.replace("{thing}", thing or "")
        core = text[:1].upper() + text[1:]
        prefix = self.pick(self.t["user_prefixes"])
        proper = thing is not None and template.startswith("{thing}") and thing[:1].isupper()
        if prefix and not text.startswith(_FIRST_PERSON) and not proper:
            text = text[:1].lower() + text[1:]
        text = prefix + text
        return text[:1].upper() + text[1:], thing, core

    def fill(self, template: str, topic: str, thing: str | None) -> str:
        """Fill a robot line; the user's "my dog" becomes the robot's "your dog"."""
        if thing is not None and thing.startswith(("my ", "our ")):
            thing = "your " + thing.split(" ", 1)[1]
        name = self.t["topics"][topic]["name"]
        text = template.replace("{topic}", name).replace("{topic_cap}", name[:1].upper() + name[1:])
        return text.replace("{thing}", thing or "")

    def topical(self, topic: str, bank: str, thing: str | None) -> str:
        """A line from a topic bank; lines naming {thing} only when the user named one."""
        options = self.t["topics"][topic][bank]
        if thing is None:
            options = [o for o in options if "{thing}" not in o] or options
        return self.fill(
            self.pick(options), topic, thing or self.pick(self.t["topics"][topic]["things"])
        )

    def robot_line(self, topic: str, style: str, emotion: str, thing: str | None) -> str:
        reaction = self.pick(self.t["reactions"][emotion])
        if style == "brief":
            return self.pick(self.t["brief"][emotion])
        if style == "question":
            return f"{reaction} {self.topical(topic, 'questions', thing)}"
        if style == "enthusiastic":
            if emotion in _NEGATIVE:
                return f"{reaction} {self.pick(self.t['enthusiastic']['negative'])}"
            mood = "positive" if emotion in _POSITIVE else "neutral"
            opener = self.fill(self.pick(self.t["enthusiastic"][mood]), topic, thing)
            return f"{opener} {self.topical(topic, 'cheers', thing)}"
        if style == "empathetic":
            empathy = self.pick(self.t["empathy"][emotion])
            if emotion in _NEGATIVE:
                return f"{empathy} {self.topical(topic, 'comfort', thing)}"
            return f"{reaction} {empathy}"
        if style == "informative":
            return f"{reaction} {self.topical(topic, 'facts', thing)}"
        raise ValueError(f"unknown style {style!r}")

    def history(self, topic: str) -> tuple[DialogueTurn, ...]:
        """No history, the robot's topic opener, or an earlier exchange on the topic."""
        roll = self.rng.random()
        if roll < 0.4:
            return ()
        opener = DialogueTurn("robot", self.pick(self.t["topics"][topic]["openers"]))
        if roll < 0.7:
            return (opener,)
        emotion = self.emotion()
        user, thing, core = self.user_line(topic, emotion)
        robot = self.robot_line(topic, self.pick(STYLES), emotion, thing)
        if is_held_out_line(core, self.seed):
            return (opener,)  # a held-out line is never an earlier turn
        return (opener, DialogueTurn("user", user), DialogueTurn("robot", robot))

    def emotion(self) -> str:
        names = list(EMOTION_WEIGHTS)
        return self.rng.choices(names, weights=[EMOTION_WEIGHTS[n] for n in names])[0]

    def exchange(self, index: int) -> Exchange:
        topic = TOPICS[index % len(TOPICS)]
        style = STYLES[(index // len(TOPICS)) % len(STYLES)]
        emotion = self.emotion()
        history = self.history(topic)
        user, thing, core = self.user_line(topic, emotion)
        robot = self.robot_line(topic, style, emotion, thing)
        self.rng.random()  # the per-exchange split roll of earlier versions: same stream
        split = "held_out" if is_held_out_line(core, self.seed) else "train"
        return Exchange(topic, style, emotion, user, robot, history, split)


def generate_corpus(n: int = DEFAULT_SIZE, seed: int = 0) -> list[Exchange]:
    """`n` distinct exchanges, balanced over topics and styles, reproducible for `seed`.

    Raises:
        DataError: the templates' phrase banks cannot make `n` distinct exchanges.
    """
    templates = json.loads(templates_path().read_text(encoding="utf-8"))
    gen = _Generator(templates, seed)
    seen: set[tuple[str, str, str]] = set()
    exchanges: list[Exchange] = []
    index = 0
    while len(exchanges) < n:
        if index > 50 * n:
            raise DataError(
                f"{templates_path()}: phrase banks too small for {n} distinct exchanges"
            )
        exchange = gen.exchange(index)
        index += 1
        key = (exchange.prompt(), exchange.style, exchange.robot)
        if key in seen:
            continue
        seen.add(key)
        exchanges.append(exchange)
    return exchanges


def main(argv: Sequence[str] | None = None) -> int:
    """Regenerate the shipped corpus (`python -m pepper_app.policy.corpus`); exit code."""
    parser = argparse.ArgumentParser(description="Regenerate the shipped dialogue corpus.")
    parser.add_argument("--out", type=Path, default=default_corpus_path())
    parser.add_argument("-n", type=int, default=DEFAULT_SIZE)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    count = write_corpus(args.out, generate_corpus(args.n, args.seed))
    print(f"wrote {count} exchanges to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
