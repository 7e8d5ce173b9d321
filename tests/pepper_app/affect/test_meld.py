"""The MELD loader on small files written here (good, mojibake, broken) and the real splits."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest

from pepper_app.affect.meld import (
    COLUMNS,
    clean_text,
    dialogue_contexts,
    load_meld,
    split_path,
)
from pepper_app.core.errors import DataError

MELD_DIR = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "meld"

ROWS = [
    ["1", "Oh my God, you’re back!", "Rachel", "surprise", "positive", "0", "0", "3", "5"],
    ["2", "Yeah… I missed you.\nA lot.", "Ross", "sadness", "negative", "0", "1", "3", "5"],
    ["3", "That’s “great” — really.", "Rachel", "joy", "positive", "0", "2", "3", "5"],
    ["4", "Whatever.", "Joey", "neutral", "neutral", "1", "0", "3", "6"],
    ["5", "Get out!", "Monica", "anger", "negative", "1", "1", "3", "6"],
]


def csv_text(rows: list[list[str]], header: tuple[str, ...] = COLUMNS) -> str:
    buf = io.StringIO(newline="")
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([*row, "00:00:01,000", "00:00:02,000"][: len(header)])
    return buf.getvalue()


def write(tmp_path: Path, text: str, name: str = "train_sent_emo.csv", enc: str = "utf-8") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode(enc))
    return path


def to_c1_mojibake(text: str) -> str:
    """How older MELD releases stored cp1252 punctuation: as C1 control characters."""
    return "".join(chr(ch.encode("cp1252")[0]) if ch in "’‘“”…—–" else ch for ch in text).replace(
        "  ", "\u00a0 "
    )


def test_good_file_loads_every_field(tmp_path: Path) -> None:
    utterances = load_meld(write(tmp_path, csv_text(ROWS)))
    assert [u.emotion for u in utterances] == ["surprise", "sadness", "joy", "neutral", "anger"]
    first = utterances[0]
    assert first.text == "Oh my God, you’re back!"
    assert (first.speaker, first.sentiment, first.dialogue_id, first.utterance_id) == (
        "Rachel",
        "positive",
        0,
        0,
    )
    assert (first.season, first.episode, first.start_time) == (3, 5, "00:00:01,000")
    assert utterances[1].text == "Yeah… I missed you.\nA lot."
    assert [u.row for u in utterances] == [1, 2, 3, 4, 5]
    assert utterances[4].label == 3


@pytest.mark.parametrize("encoding", ["c1-in-utf8", "cp1252-bytes", "double-encoded"])
def test_mojibake_decodes_to_the_same_text(tmp_path: Path, encoding: str) -> None:
    rows = ROWS
    if encoding == "double-encoded":
        # ” is E2 80 9D in UTF-8 and cp1252 has no character for 9D.
        rows = [[f.replace("”", '"') for f in row] for row in ROWS]
    good = load_meld(write(tmp_path, csv_text(rows), "good.csv"))
    text = csv_text(rows)
    if encoding == "c1-in-utf8":
        path = write(tmp_path, to_c1_mojibake(text))
        assert "\u0092" in path.read_text(encoding="utf-8")
    elif encoding == "cp1252-bytes":
        path = write(tmp_path, text, enc="cp1252")
    else:
        path = write(tmp_path, text.encode("utf-8").decode("cp1252"))
    assert [u.text for u in load_meld(path)] == [u.text for u in good]


def test_clean_text_keeps_current_text_and_fixes_nbsp() -> None:
    assert clean_text("café… naïve — “x”  two spaces") == "café… naïve — “x”  two spaces"
    assert clean_text("I\u0092m\u00a0here\u0085") == "I’m here…"


def test_dialogue_context_is_previous_utterances_of_the_same_dialogue(tmp_path: Path) -> None:
    shuffled = [ROWS[2], ROWS[0], ROWS[3], ROWS[1], ROWS[4]]
    utterances = load_meld(write(tmp_path, csv_text(shuffled)))
    contexts = dialogue_contexts(utterances, 1)
    by_text = {u.text: c for u, c in zip(utterances, contexts, strict=True)}
    assert by_text["That’s “great” — really."] == ("Yeah… I missed you.\nA lot.",)
    assert by_text["Oh my God, you’re back!"] == ()
    assert by_text["Get out!"] == ("Whatever.",)
    two = dialogue_contexts(utterances, 2)
    assert two[0] == ("Oh my God, you’re back!", "Yeah… I missed you.\nA lot.")
    assert dialogue_contexts(utterances, 0) == [()] * 5


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (csv_text(ROWS, header=tuple(c for c in COLUMNS if c != "Emotion")), "missing column"),
        (csv_text([ROWS[0], [*ROWS[1][:3], "happy", *ROWS[1][4:]]]), "row 2: unknown emotion"),
        (csv_text([ROWS[0], [*ROWS[1][:4], "mixed", *ROWS[1][5:]]]), "row 2: unknown sentiment"),
        (csv_text([ROWS[0], [*ROWS[1][:5], "x", *ROWS[1][6:]]]), "row 2: column 'Dialogue_ID'"),
        (csv_text(ROWS) + '6,"never closed, Joey,neutral\n', "row 6 (line 8)"),
        (csv_text(ROWS) + "6,Short,Joey\n", "row 6 (line 8): 3 fields"),
        (csv_text([ROWS[0], ["2", "  ", *ROWS[1][2:]]]), "row 2: empty utterance"),
        ("", "empty file"),
        (csv_text([]), "no utterances"),
    ],
)
def test_broken_files_name_file_row_and_problem(tmp_path: Path, text: str, needle: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(DataError) as info:
        load_meld(path)
    assert str(path) in str(info.value)
    assert needle in str(info.value)


def test_truncated_quote_is_reported(tmp_path: Path) -> None:
    text = csv_text(ROWS)
    cut = text[: text.index("A lot.")]
    with pytest.raises(DataError, match=r"row 2 \(line \d+\): malformed CSV: truncated quoted"):
        load_meld(write(tmp_path, cut))


def test_missing_file_and_split_errors(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such MELD file"):
        load_meld(tmp_path / "nope.csv")
    with pytest.raises(DataError, match="no such MELD directory"):
        split_path(tmp_path / "absent", "dev")
    with pytest.raises(DataError, match=r"dev_sent_emo\.csv: missing"):
        split_path(tmp_path, "dev")
    with pytest.raises(DataError, match="unknown MELD split 'valid'"):
        split_path(tmp_path, "valid")
    write(tmp_path, csv_text(ROWS), "test_sent_emo.csv")
    assert split_path(tmp_path, "test") == tmp_path / "test_sent_emo.csv"


@pytest.mark.skipif(not MELD_DIR.is_dir(), reason=f"shared MELD data not found at {MELD_DIR}")
def test_real_meld_splits() -> None:
    train = load_meld(split_path(MELD_DIR, "train"))
    dev = load_meld(split_path(MELD_DIR, "dev"))
    assert (len(train), len(dev)) == (9989, 1109)
    assert {u.emotion for u in train} == {
        "neutral",
        "joy",
        "surprise",
        "anger",
        "sadness",
        "disgust",
        "fear",
    }
    assert not any("\u0080" <= ch <= "\u009f" for u in train for ch in u.text)
    assert train[0].text.startswith("also I was the point person on my company’s")
    contexts = dialogue_contexts(dev, 3)
    assert all(len(c) <= 3 for c in contexts)
    assert sum(1 for c in contexts if not c) == len({u.dialogue_id for u in dev})
