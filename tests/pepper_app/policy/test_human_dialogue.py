"""Held-out human dialogue: detokenised pairs, a fixed seeded sample, bad files refused, skips."""

from __future__ import annotations

from pathlib import Path

import pytest

from pepper_app.core.errors import DataError
from pepper_app.policy import human_dialogue as hd

MELD_HEADER = (
    "Sr No.,Utterance,Speaker,Emotion,Sentiment,Dialogue_ID,Utterance_ID,Season,Episode,"
    "StartTime,EndTime\n"
)


def _dailydialog(root: Path, dialogues: str, emotions: str) -> Path:
    (root / "dailydialog").mkdir(parents=True, exist_ok=True)
    (root / hd.DAILYDIALOG_DIALOGUES).write_text(dialogues, encoding="utf-8")
    (root / hd.DAILYDIALOG_EMOTIONS).write_text(emotions, encoding="utf-8")
    return root


def _meld(root: Path, rows: list[str]) -> Path:
    (root / "meld").mkdir(parents=True, exist_ok=True)
    (root / hd.MELD_DEV).write_text(MELD_HEADER + "\n".join(rows) + "\n", encoding="utf-8")
    return root


@pytest.mark.parametrize(
    ("raw", "text"),
    [
        (
            "Good morning , sir . Is there a bank near here ?",
            "Good morning, sir. Is there a bank near here?",
        ),
        ("I ’ m sorry , Mr . Kurt .", "I'm sorry, Mr. Kurt."),
        ("Yes , I ’ Ve looked everywhere !", "Yes, I've looked everywhere!"),
        ("Let me see.It ' s 57 dollars .", "Let me see. It's 57 dollars."),
        ('Say " ah " , please .', 'Say "ah", please.'),
        ("It costs $ 5 , or 10 % off .", "It costs $5, or 10% off."),
        ("Well ... maybe .", "Well... maybe."),
    ],
)
def test_detokenize_joins_punctuation_back(raw: str, text: str) -> None:
    assert hd.detokenize(raw) == text


def test_dailydialog_pairs_each_utterance_with_the_next(tmp_path: Path) -> None:
    root = _dailydialog(
        tmp_path,
        "Hi , Tom ! __eou__ Hello , Ann . __eou__ My cat died . __eou__\n"
        "Is it raining ? __eou__ Yes . __eou__\n",
        "4 0 5 \n0 0 \n",
    )
    pairs = hd.load_dailydialog(root)
    assert [(p.utterance, p.reply, p.emotion) for p in pairs] == [
        ("Hi, Tom!", "Hello, Ann.", "joy"),
        ("Hello, Ann.", "My cat died.", "neutral"),
        ("Is it raining?", "Yes.", "neutral"),
    ]
    assert (pairs[1].dialogue, pairs[1].turn, pairs[2].dialogue) == (1, 1, 2)


@pytest.mark.parametrize(
    ("dialogues", "emotions", "problem"),
    [
        ("A b . __eou__ C d . __eou__\n", "0 0 0\n", "line 1: 3 labels for the 2 utterances"),
        ("A b . __eou__ C d . __eou__\n", "0 9\n", "label 2 is '9'"),
        ("A b . __eou__ C d . __eou__\nE f . __eou__\n", "0 0\n", "1 lines for the 2 dialogues"),
        ("A b . __eou__\n", "0\n", "no utterance pairs"),
    ],
)
def test_bad_dailydialog_files_name_the_line_and_problem(
    tmp_path: Path, dialogues: str, emotions: str, problem: str
) -> None:
    with pytest.raises(DataError, match=problem):
        hd.load_dailydialog(_dailydialog(tmp_path, dialogues, emotions))


def test_a_dailydialog_file_that_is_not_utf8_is_refused(tmp_path: Path) -> None:
    root = _dailydialog(tmp_path, "x", "0 0\n")
    (root / hd.DAILYDIALOG_DIALOGUES).write_bytes(b"Fine . __eou__\nCaf\xe9 . __eou__\n")
    with pytest.raises(DataError, match="line 2: byte 0xe9 is not UTF-8"):
        hd.load_dailydialog(root)


def test_meld_pairs_are_consecutive_turns_of_different_speakers(tmp_path: Path) -> None:
    root = _meld(
        tmp_path,
        [
            '1,"Oh my God, he’s lost it.",Phoebe,sadness,negative,0,0,4,7,a,b',
            "2,What?,Monica,surprise,negative,0,1,4,7,a,b",
            "3,And again.,Monica,neutral,neutral,0,2,4,7,a,b",
            "4,New scene.,Ross,neutral,neutral,1,0,4,4,a,b",
            "5,You're a genius!,Chandler,joy,positive,1,1,4,4,a,b",
        ],
    )
    pairs = hd.load_meld_pairs(root)
    assert [(p.utterance, p.reply, p.emotion) for p in pairs] == [
        ("Oh my God, he's lost it.", "What?", "sadness"),
        ("New scene.", "You're a genius!", "neutral"),
    ]
    with pytest.raises(DataError, match="unknown emotion"):
        hd.load_meld_pairs(_meld(tmp_path, ["1,Hi.,Ross,happy,positive,0,0,1,1,a,b"]))


def test_missing_files_say_where_to_point_and_are_a_skip_not_a_failure(tmp_path: Path) -> None:
    for load in (hd.load_dailydialog, hd.load_meld_pairs):
        with pytest.raises(hd.HumanDialogueMissing, match=hd.ENV_VAR):
            load(tmp_path)
    with pytest.raises(DataError, match="expected one of dailydialog, meld"):
        hd.load_pairs("switchboard", tmp_path)


def test_the_data_directory_comes_from_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(hd.ENV_VAR, str(tmp_path))
    assert hd.default_data_dir() == tmp_path
    monkeypatch.delenv(hd.ENV_VAR)
    assert hd.default_data_dir().parts[-2:] == ("shared", "data")


def test_the_sample_is_seeded_nested_and_fit_to_score() -> None:
    pairs = [
        hd.Pair("meld", i, 0, f"utterance number {i} here", f"reply number {i}", "neutral")
        for i in range(50)
    ]
    pairs.append(hd.Pair("meld", 99, 0, "Hi.", "Hello there.", "joy"))  # one word: not fit
    small, large = hd.sample_pairs(pairs, 10, seed=1), hd.sample_pairs(pairs, 30, seed=1)
    assert small == hd.sample_pairs(pairs, 10, seed=1) != hd.sample_pairs(pairs, 10, seed=2)
    assert set(small) <= set(large) and len(set(large)) == 30
    assert [p.dialogue for p in large] == sorted(p.dialogue for p in large)
    assert all(p.dialogue != 99 for p in hd.sample_pairs(pairs, 50, seed=0))
    with pytest.raises(ValueError, match="only 50 fit"):
        hd.sample_pairs(pairs, 51, seed=0)
    with pytest.raises(ValueError, match=">= 2"):
        hd.sample_pairs(pairs, 1, seed=0)


def _shared() -> Path | None:
    root = hd.default_data_dir()
    have = all((root / p).is_file() for p in (hd.DAILYDIALOG_DIALOGUES, hd.MELD_DEV))
    return root if have else None


@pytest.mark.skipif(
    _shared() is None,
    reason=f"no held-out human dialogue at {hd.default_data_dir()} (set ${hd.ENV_VAR})",
)
def test_the_shared_datasets_give_the_benchmark_its_fixed_sample() -> None:
    sample = hd.held_out_pairs(150, seed=0)
    assert [p.source for p in sample] == ["dailydialog"] * 150 + ["meld"] * 150
    assert sample == hd.held_out_pairs(150, seed=0)
    assert all(hd.fit_to_score(p) and " ," not in p.utterance + p.reply for p in sample)
    counts = hd.emotion_counts(sample)
    assert counts["neutral"] < 250 and sum(counts.values()) == 300
