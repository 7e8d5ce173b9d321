"""The shipped dialogue corpus: present, varied, valid, split, and read back strictly."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

import pytest

from pepper_app.core.dialogue import DialogueTurn
from pepper_app.core.errors import DataError
from pepper_app.policy.corpus import (
    default_corpus_path,
    generate_corpus,
    is_held_out_line,
    load_corpus,
    split_overlap,
    templates_path,
    write_corpus,
)
from pepper_app.policy.prompting import ROBOT, format_prompt, prompt_for_context
from pepper_app.policy.vocabulary import STYLES, TOPICS


def test_shipped_corpus_covers_every_topic_and_style() -> None:
    exchanges = load_corpus()
    assert len(exchanges) >= 5000
    assert set(Counter(e.topic for e in exchanges)) == set(TOPICS)
    styles = Counter(e.style for e in exchanges)
    assert set(styles) == set(STYLES)
    assert min(styles.values()) > 0.15 * len(exchanges)
    assert len({e.robot for e in exchanges}) > 1500
    assert len({e.user for e in exchanges}) > 2000


def test_shipped_corpus_is_what_the_generator_writes() -> None:
    shipped = default_corpus_path().read_text(encoding="utf-8").splitlines()
    fresh = generate_corpus(len(shipped), seed=0)
    assert [json.loads(line) for line in shipped[:50]] == [e.to_json() for e in fresh[:50]]


def test_held_out_split_is_disjoint_and_small() -> None:
    held = load_corpus(split="held_out")
    train = load_corpus(split="train")
    assert 0.05 < len(held) / (len(held) + len(train)) < 0.15
    assert {e.split for e in held} == {"held_out"}
    assert held[0].prompt().endswith(ROBOT)
    sad = next(e for e in held if e.user_emotion == "sadness")
    assert prompt_for_context(sad.context()) == sad.prompt()


def test_no_held_out_user_line_or_prompt_occurs_in_the_training_split() -> None:
    exchanges = load_corpus()
    overlap = split_overlap(exchanges)
    assert not overlap, (overlap.user_lines[:5], overlap.prompts[:3])
    held = [e for e in exchanges if e.split == "held_out"]
    # held out by line: several hundred distinct held-out lines, none trained on
    assert len({e.user for e in held}) > 200
    train_users = {e.user.lower() for e in exchanges if e.split == "train"}
    assert not {e.user.lower() for e in held} & train_users


def test_the_overlap_check_catches_a_planted_line_and_prompt() -> None:
    exchanges = load_corpus()
    held = next(e for e in exchanges if e.split == "held_out" and e.history)
    # the same user line in training, after another history: the line overlaps, not the prompt
    planted = replace(held, split="train", history=(DialogueTurn("robot", "A planted turn."),))
    overlap = split_overlap([*exchanges, planted])
    assert overlap.user_lines == (held.user,) and overlap.prompts == ()
    # the whole exchange in training: the prompt overlaps too
    overlap = split_overlap([*exchanges, replace(held, split="train")])
    assert overlap.user_lines == (held.user,) and overlap.prompts == (held.prompt(),)
    # a held-out line as an earlier user turn of a training exchange
    train = next(e for e in exchanges if e.split == "train")
    turns = (DialogueTurn("robot", "Hello."), DialogueTurn("user", held.user))
    assert split_overlap([*exchanges, replace(train, history=turns)]).user_lines == (held.user,)


def test_the_split_is_by_line_and_seeded() -> None:
    lines = [f"My cat number {i} sleeps all day." for i in range(2000)]
    share = sum(is_held_out_line(line) for line in lines) / len(lines)
    assert 0.07 < share < 0.13
    assert [is_held_out_line(x, 1) for x in lines] != [is_held_out_line(x, 0) for x in lines]
    assert not split_overlap(generate_corpus(1500, seed=2))


def test_robot_lines_address_the_user() -> None:
    banks = json.loads(templates_path().read_text(encoding="utf-8"))["topics"]
    owned = {t for bank in banks.values() for t in bank["things"] if t.startswith("my ")}
    for e in generate_corpus(800, seed=3):
        assert not any(t in e.robot for t in owned), e.robot
        assert "{" not in e.user + e.robot
        assert e.user[0].isupper() and e.robot[0].isupper()


def test_round_trip_and_generation_is_seeded(tmp_path: Path) -> None:
    a = generate_corpus(200, seed=5)
    assert a == generate_corpus(200, seed=5)
    assert a != generate_corpus(200, seed=6)
    path = tmp_path / "c.jsonl"
    assert write_corpus(path, a) == 200
    assert load_corpus(path) == a


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        ("not json", "not valid JSON"),
        (
            '{"topic": "cars", "style": "brief", "user_emotion": "joy", "user": "a", "robot": "b"}',
            "topic 'cars'",
        ),
        (
            '{"topic": "pets", "style": "rude", "user_emotion": "joy", "user": "a", "robot": "b"}',
            "style 'rude'",
        ),
        (
            '{"topic": "pets", "style": "brief", "user_emotion": "joy", "user": "", "robot": "b"}',
            "field 'user'",
        ),
        (
            '{"topic": "pets", "style": "brief", "user_emotion": "joy", "user": "a", "robot": "b",'
            ' "history": [["dog", "x"]]}',
            "history[0]",
        ),
    ],
)
def test_bad_lines_name_file_line_and_problem(tmp_path: Path, line: str, problem: str) -> None:
    path = tmp_path / "bad.jsonl"
    good = generate_corpus(1, seed=0)[0].to_json()
    path.write_text(json.dumps(good) + "\n" + line + "\n", encoding="utf-8")
    with pytest.raises(DataError) as err:
        load_corpus(path)
    assert f"{path}: line 2" in str(err.value)
    assert problem in str(err.value)


def test_missing_corpus_is_a_data_error(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="cannot read"):
        load_corpus(tmp_path / "absent.jsonl")


def test_prompt_format_keeps_recent_turns_and_the_mood_tag() -> None:
    history = tuple(DialogueTurn("user" if i % 2 else "robot", f"turn {i}.") for i in range(6))
    prompt = format_prompt("pets", "My  cat\nsleeps.", "joy", history, max_turns=2)
    assert prompt.splitlines() == [
        "[topic: pets] [mood: joy]",
        "Robot: turn 4.",
        "User: turn 5.",
        "User: My cat sleeps.",
        "Robot:",
    ]
    with pytest.raises(ValueError, match="emotion"):
        format_prompt("pets", "hi", "happy")
