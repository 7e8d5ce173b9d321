"""Loader for MELD's `*_sent_emo.csv` files (Poria et al. 2019).

Current releases are UTF-8; older ones carry cp1252 punctuation as C1 control
characters (U+0092 for ’), raw cp1252 bytes or non-breaking spaces. All of them
decode to the same text here, so a model sees identical input whichever release
it was trained on. A malformed file fails loudly with the file, the row and the
problem rather than silently dropping utterances.
"""

from __future__ import annotations

import contextlib
import csv
import io
import re
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pepper_app.core.affect_types import EMOTIONS
from pepper_app.core.errors import DataError

COLUMNS: tuple[str, ...] = (
    "Sr No.",
    "Utterance",
    "Speaker",
    "Emotion",
    "Sentiment",
    "Dialogue_ID",
    "Utterance_ID",
    "Season",
    "Episode",
    "StartTime",
    "EndTime",
)
REQUIRED: tuple[str, ...] = (
    "Utterance",
    "Speaker",
    "Emotion",
    "Sentiment",
    "Dialogue_ID",
    "Utterance_ID",
)
SENTIMENTS: tuple[str, ...] = ("neutral", "positive", "negative")
SPLITS: tuple[str, ...] = ("train", "dev", "test")

# UTF-8 text that was once decoded as cp1252 ("â€™" for ’, "Ã©" for é).
_DOUBLE_ENCODED = re.compile("[\u00c2-\u00f4][\u0080-\u00bf\u0152-\u2122]+")


@dataclass(frozen=True)
class MeldUtterance:
    """One labelled MELD utterance; `row` is its 1-based data row in the file."""

    row: int
    text: str
    speaker: str
    emotion: str
    sentiment: str
    dialogue_id: int
    utterance_id: int
    season: int | None = None
    episode: int | None = None
    start_time: str = ""
    end_time: str = ""

    @property
    def label(self) -> int:
        """Index of the emotion in `EMOTIONS`."""
        return EMOTIONS.index(self.emotion)


def _c1_to_cp1252(match: re.Match[str]) -> str:
    byte = bytes([ord(match.group())])
    try:
        return byte.decode("cp1252")
    except UnicodeDecodeError:
        return ""


def _undouble(match: re.Match[str]) -> str:
    with contextlib.suppress(UnicodeError):
        return match.group().encode("cp1252").decode("utf-8")
    return match.group()


def clean_text(text: str) -> str:
    """Undo the mojibake of older MELD releases; current text passes unchanged."""
    text = _DOUBLE_ENCODED.sub(_undouble, text)
    text = re.sub("[\u0080-\u009f]", _c1_to_cp1252, text)
    return text.replace("\u00a0", " ")


def _decode(path: Path, data: bytes) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        pass
    # Raw cp1252 bytes; the five bytes cp1252 leaves undefined are control codes
    # that clean_text would drop anyway.
    return data.decode("cp1252", errors="ignore")


def _opt_int(path: Path, row: int, column: str, value: str) -> int | None:
    return None if value.strip() == "" else _int(path, row, column, value)


def _int(path: Path, row: int, column: str, value: str) -> int:
    value = value.strip()
    try:
        return int(value)
    except ValueError:
        raise DataError(
            f"{path}: row {row}: column {column!r} = {value!r}: expected an integer"
        ) from None


def load_meld(path: Path) -> list[MeldUtterance]:
    """Read every utterance of one MELD CSV, in file order.

    Raises:
        DataError: the file is missing, empty or malformed (a bad header, row,
            emotion or sentiment); the message names the row and line.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such MELD file (expected a *_sent_emo.csv file)")
    text = _decode(path, path.read_bytes())
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    try:
        header = next(reader)
    except StopIteration:
        raise DataError(f"{path}: empty file: expected a header ({', '.join(COLUMNS)})") from None
    except csv.Error as exc:
        raise DataError(f"{path}: header: malformed CSV ({exc})") from None
    header = [h.strip() for h in header]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise DataError(
            f"{path}: header: missing column(s) {', '.join(missing)}: "
            f"expected MELD columns {', '.join(COLUMNS)}"
        )
    index = {name: header.index(name) for name in COLUMNS if name in header}
    out: list[MeldUtterance] = []
    row = 0
    while True:
        row += 1
        try:
            fields = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            problem = "truncated quoted field" if "unexpected end" in str(exc) else str(exc)
            raise DataError(
                f"{path}: row {row} (line {reader.line_num}): malformed CSV: {problem}"
            ) from None
        if not fields or all(not f.strip() for f in fields):
            row -= 1
            continue
        if len(fields) != len(header):
            raise DataError(
                f"{path}: row {row} (line {reader.line_num}): {len(fields)} fields, "
                f"expected {len(header)} ({', '.join(header)}); truncated or damaged row"
            )

        def get(column: str, fields: list[str] = fields) -> str:
            return fields[index[column]] if column in index else ""

        emotion = get("Emotion").strip().lower()
        if emotion not in EMOTIONS:
            raise DataError(
                f"{path}: row {row}: unknown emotion {get('Emotion')!r}: "
                f"expected one of {', '.join(EMOTIONS)}"
            )
        sentiment = get("Sentiment").strip().lower()
        if sentiment not in SENTIMENTS:
            raise DataError(
                f"{path}: row {row}: unknown sentiment {get('Sentiment')!r}: "
                f"expected one of {', '.join(SENTIMENTS)}"
            )
        utterance = clean_text(get("Utterance")).strip()
        if not utterance:
            raise DataError(f"{path}: row {row}: empty utterance")
        out.append(
            MeldUtterance(
                row=row,
                text=utterance,
                speaker=clean_text(get("Speaker")).strip(),
                emotion=emotion,
                sentiment=sentiment,
                dialogue_id=_int(path, row, "Dialogue_ID", get("Dialogue_ID")),
                utterance_id=_int(path, row, "Utterance_ID", get("Utterance_ID")),
                season=_opt_int(path, row, "Season", get("Season")),
                episode=_opt_int(path, row, "Episode", get("Episode")),
                start_time=get("StartTime").strip(),
                end_time=get("EndTime").strip(),
            )
        )
    if not out:
        raise DataError(f"{path}: no utterances after the header")
    return out


def split_path(meld_dir: Path, split: str) -> Path:
    """The CSV of one MELD split: `meld_dir/{split}_sent_emo.csv`, checked to exist.

    Raises:
        DataError: an unknown split, or the directory or file is missing.
    """
    meld_dir = Path(meld_dir)
    if split not in SPLITS:
        raise DataError(f"unknown MELD split {split!r}: expected one of {', '.join(SPLITS)}")
    if not meld_dir.is_dir():
        raise DataError(f"{meld_dir}: no such MELD directory")
    path = meld_dir / f"{split}_sent_emo.csv"
    if not path.is_file():
        raise DataError(f"{path}: missing: the {split} split must be {split}_sent_emo.csv")
    return path


def dialogue_contexts(utterances: Sequence[MeldUtterance], n: int) -> list[tuple[str, ...]]:
    """For each utterance, the texts of up to `n` earlier ones of its dialogue, oldest first."""
    if n <= 0:
        return [() for _ in utterances]
    by_dialogue: dict[int, list[int]] = defaultdict(list)
    for i, u in enumerate(utterances):
        by_dialogue[u.dialogue_id].append(i)
    contexts: list[tuple[str, ...]] = [()] * len(utterances)
    for members in by_dialogue.values():
        ordered = sorted(members, key=lambda i: utterances[i].utterance_id)
        for pos, i in enumerate(ordered):
            contexts[i] = tuple(utterances[j].text for j in ordered[max(0, pos - n) : pos])
    return contexts
