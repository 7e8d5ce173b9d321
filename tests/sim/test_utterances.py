"""The shipped utterance bank covers every topic/emotion; bad bank files are named."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pepper_app.core.affect_types import EMOTIONS
from pepper_app.core.errors import DataError
from pepper_app.policy.vocabulary import TOPICS
from sim.utterances import UtteranceBank


def test_shipped_bank_is_large_and_covers_every_cell() -> None:
    bank = UtteranceBank.load()
    assert len(bank.lines) >= 500
    for topic in TOPICS:
        for emotion in EMOTIONS:
            assert len(bank.cell(topic, emotion)) >= 6, (topic, emotion)
    assert len({line.text for line in bank.lines}) == len(bank.lines)


def test_choose_avoids_recent_lines() -> None:
    bank = UtteranceBank.load()
    rng = np.random.default_rng(0)
    cell = bank.cell("books", "joy")
    avoid = [line.text for line in cell[:-1]]
    assert bank.choose("books", "joy", rng, avoid).text == cell[-1].text
    with pytest.raises(KeyError):
        bank.choose("astrology", "joy", rng)


def _write(tmp_path: Path, lines: list[str]) -> Path:
    path = tmp_path / "bank.jsonl"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _full() -> list[str]:
    return [
        json.dumps({"topic": t, "emotion": e, "text": f"{t} {e}"}) for t in TOPICS for e in EMOTIONS
    ]


@pytest.mark.parametrize(
    ("bad", "expected"),
    [
        ("{not json", "not valid JSON"),
        (json.dumps({"topic": "astrology", "emotion": "joy", "text": "x"}), "astrology"),
        (json.dumps({"topic": "food", "emotion": "bliss", "text": "x"}), "bliss"),
        (json.dumps({"topic": "food", "emotion": "joy", "text": "  "}), "non-empty"),
        (json.dumps({"topic": "food", "emotion": "joy"}), "exactly topic, emotion, text"),
    ],
)
def test_bad_lines_name_file_line_and_problem(tmp_path: Path, bad: str, expected: str) -> None:
    path = _write(tmp_path, [*_full(), bad])
    with pytest.raises(DataError) as err:
        UtteranceBank.load(path)
    assert f"{path}:{len(_full()) + 1}" in str(err.value)
    assert expected in str(err.value)


def test_missing_cells_and_missing_file_are_named(tmp_path: Path) -> None:
    path = _write(tmp_path, _full()[1:])
    with pytest.raises(DataError, match="travel/neutral"):
        UtteranceBank.load(path)
    with pytest.raises(DataError, match="cannot read"):
        UtteranceBank.load(tmp_path / "absent.jsonl")
