"""Held-out human dialogue the project never trains on: utterance/reply pairs for scoring.

Two sources, read from a data directory outside the repository (by default
`../shared/data` beside the checkout, or `$PEPPER_HUMAN_DIALOGUE`); the datasets
are never copied into the repository:

- DailyDialog's validation dialogues (Li et al. 2017, CC BY-NC-SA 4.0):
  `dailydialog/dialogues_validation.txt`, one dialogue a line, utterances
  separated by `__eou__` and pre-tokenised ("I ’ m sorry , Mr . Kurt ."), which
  `detokenize` joins back ("I'm sorry, Mr. Kurt."); the emotion of each utterance
  in `dialogues_emotion_validation.txt` (0 none, 1 anger, 2 disgust, 3 fear,
  4 happiness, 5 sadness, 6 surprise). Speakers alternate, so every utterance and
  the next one make a pair.
- MELD's dev split (Poria et al. 2019): `meld/dev_sent_emo.csv`, read by
  `pepper_app.affect.meld.load_meld`; a pair is two consecutive utterances of one
  dialogue by different speakers.

A `Pair` is the utterance, the human reply that followed it, and the utterance's
labelled emotion (`EMOTIONS`). `sample_pairs` draws a fixed, seeded sample of the
pairs fit to score (a few words to `MAX_WORDS` on each side).
"""

from __future__ import annotations

import itertools
import os
import random
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pepper_app.core.affect_types import EMOTIONS
from pepper_app.core.errors import DataError

SOURCES: tuple[str, ...] = ("dailydialog", "meld")
ENV_VAR = "PEPPER_HUMAN_DIALOGUE"
DAILYDIALOG_DIALOGUES = Path("dailydialog") / "dialogues_validation.txt"
DAILYDIALOG_EMOTIONS = Path("dailydialog") / "dialogues_emotion_validation.txt"
MELD_DEV = Path("meld") / "dev_sent_emo.csv"
# DailyDialog's emotion codes, in EMOTIONS' names ("no emotion" is neutral).
DAILYDIALOG_LABELS: tuple[str, ...] = (
    "neutral",
    "anger",
    "disgust",
    "fear",
    "joy",
    "sadness",
    "surprise",
)
MIN_WORDS = 2
MAX_WORDS = 30
_EOU = "__eou__"
_WORDS = re.compile(r"[A-Za-z0-9']+")


class HumanDialogueMissing(DataError):
    """A dataset file is absent here (a checkout without `../shared`): skip, don't fail."""


@dataclass(frozen=True)
class Pair:
    """An utterance, the human reply to it, and where it came from.

    `dialogue` is the dialogue's number in its file (DailyDialog: the 1-based line;
    MELD: Dialogue_ID) and `turn` the utterance's position in it (0-based).
    """

    source: str
    dialogue: int
    turn: int
    utterance: str
    reply: str
    emotion: str


def default_data_dir() -> Path:
    """`$PEPPER_HUMAN_DIALOGUE` when set, else `shared/data` beside the repository."""
    env = os.environ.get(ENV_VAR, "").strip()
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3] / "shared" / "data"


def detokenize(text: str) -> str:
    """DailyDialog's tokenised text as written: "I ’ m here , Mr . Li ." -> "I'm here, Mr. Li."."""
    text = re.sub(r"\s+", " ", text.replace("’", "'").replace("‘", "'")).strip()
    text = re.sub(r"(\w) ' (\w)", r"\1'\2", text)
    text = re.sub(r"'(Ve|S|M|Ll|Re|D|T)\b", lambda m: "'" + m.group(1).lower(), text)
    text = re.sub(r'" ([^"]*?) "', r'"\1"', text)
    text = re.sub(r" ([,.?!;:%])", r"\1", text)
    text = re.sub(r"\$ (\d)", r"$\1", text)
    # "far.Can you" -> "far. Can you": sentences the tokeniser left glued
    text = re.sub(r"(?<=[a-z])([.?!])(?=[A-Z][a-z])", r"\1 ", text)
    return text.strip()


def _read_lines(path: Path) -> list[str]:
    if not path.is_file():
        raise HumanDialogueMissing(
            f"{path}: no such file (the held-out human dialogue lives outside the repository; "
            f"set ${ENV_VAR} to the directory holding dailydialog/ and meld/)"
        )
    data = path.read_bytes()
    try:
        return data.decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise DataError(
            f"{path}: line {line}: byte {data[exc.start]:#04x} is not UTF-8: expected UTF-8 text"
        ) from None


def load_dailydialog(directory: Path | None = None) -> list[Pair]:
    """Every consecutive utterance pair of DailyDialog's validation dialogues, in file order.

    Raises:
        HumanDialogueMissing: either file is absent.
        DataError: a file is not UTF-8, the two files differ in lines, a dialogue and
            its labels differ in length, a label is not 0-6, or there are no pairs
            (each named by file and line).
    """
    root = default_data_dir() if directory is None else Path(directory)
    dialogues_path, emotions_path = root / DAILYDIALOG_DIALOGUES, root / DAILYDIALOG_EMOTIONS
    dialogues, emotions = _read_lines(dialogues_path), _read_lines(emotions_path)
    if len(dialogues) != len(emotions):
        raise DataError(
            f"{emotions_path}: {len(emotions)} lines for the {len(dialogues)} dialogues of "
            f"{dialogues_path}: expected one line of labels per dialogue"
        )
    pairs: list[Pair] = []
    for number, (line, labels_line) in enumerate(zip(dialogues, emotions, strict=True), start=1):
        if not line.strip():
            continue
        turns = [detokenize(u) for u in line.split(_EOU)]
        if turns and not turns[-1]:
            turns.pop()
        labels = labels_line.split()
        if len(labels) != len(turns):
            raise DataError(
                f"{emotions_path}: line {number}: {len(labels)} labels for the {len(turns)} "
                f"utterances of that dialogue: expected one label per utterance"
            )
        for i, label in enumerate(labels):
            if label not in {str(k) for k in range(len(DAILYDIALOG_LABELS))}:
                raise DataError(
                    f"{emotions_path}: line {number}: label {i + 1} is {label!r}: "
                    f"expected 0-{len(DAILYDIALOG_LABELS) - 1}"
                )
        for i in range(len(turns) - 1):
            if turns[i] and turns[i + 1]:
                emotion = DAILYDIALOG_LABELS[int(labels[i])]
                pairs.append(Pair("dailydialog", number, i, turns[i], turns[i + 1], emotion))
    if not pairs:
        raise DataError(f"{dialogues_path}: no utterance pairs: expected dialogues of two turns")
    return pairs


def load_meld_pairs(directory: Path | None = None) -> list[Pair]:
    """Consecutive utterances of different speakers in one dialogue of MELD's dev split.

    Raises:
        HumanDialogueMissing: the file is absent.
        DataError: the file is malformed (see `load_meld`) or holds no such pair.
    """
    from pepper_app.affect.meld import load_meld

    path = (default_data_dir() if directory is None else Path(directory)) / MELD_DEV
    if not path.is_file():
        _read_lines(path)  # raises HumanDialogueMissing
    utterances = load_meld(path)
    pairs: list[Pair] = []
    for a, b in itertools.pairwise(utterances):
        consecutive = a.dialogue_id == b.dialogue_id and b.utterance_id == a.utterance_id + 1
        if consecutive and a.speaker != b.speaker:
            utterance, reply = (" ".join(u.text.replace("’", "'").split()) for u in (a, b))
            pairs.append(Pair("meld", a.dialogue_id, a.utterance_id, utterance, reply, a.emotion))
    if not pairs:
        raise DataError(f"{path}: no consecutive utterances of different speakers in a dialogue")
    return pairs


def load_pairs(source: str, directory: Path | None = None) -> list[Pair]:
    """All pairs of `source` ("dailydialog" or "meld").

    Raises:
        DataError: an unknown source, or see the loaders.
    """
    if source == "dailydialog":
        return load_dailydialog(directory)
    if source == "meld":
        return load_meld_pairs(directory)
    raise DataError(f"human dialogue source {source!r}: expected one of {', '.join(SOURCES)}")


def fit_to_score(pair: Pair) -> bool:
    """Both sides have `MIN_WORDS` to `MAX_WORDS` words, and the reply is not the utterance."""
    sizes = [len(_WORDS.findall(text)) for text in (pair.utterance, pair.reply)]
    within = all(MIN_WORDS <= size <= MAX_WORDS for size in sizes)
    return within and pair.utterance.lower() != pair.reply.lower()


def sample_pairs(pairs: Sequence[Pair], n: int, seed: int) -> list[Pair]:
    """`n` of the pairs fit to score, drawn with `seed`, in their file order.

    The draw is the first `n` of one seeded shuffle, so a smaller sample is part of
    a larger one of the same seed.

    Raises:
        ValueError: `n` < 2, or fewer than `n` pairs are fit to score.
    """
    if n < 2:
        raise ValueError(f"sample_pairs: n must be >= 2 (shuffled replies need two), got {n}")
    fit = [p for p in pairs if fit_to_score(p)]
    if len(fit) < n:
        raise ValueError(f"sample_pairs: {n} pairs asked for, only {len(fit)} fit to score")
    order = list(range(len(fit)))
    random.Random(seed).shuffle(order)
    return [fit[i] for i in sorted(order[:n])]


def held_out_pairs(n_each: int, seed: int = 0, directory: Path | None = None) -> list[Pair]:
    """`n_each` seeded pairs from each of `SOURCES` (DailyDialog first).

    Raises:
        HumanDialogueMissing: a dataset is absent here.
        DataError, ValueError: see `load_pairs` and `sample_pairs`.
    """
    out: list[Pair] = []
    for source in SOURCES:
        out += sample_pairs(load_pairs(source, directory), n_each, seed)
    return out


def emotion_counts(pairs: Sequence[Pair]) -> dict[str, int]:
    """How many pairs have each utterance emotion (every one of `EMOTIONS`, in order)."""
    return {e: sum(1 for p in pairs if p.emotion == e) for e in EMOTIONS}
