"""The rule-based policy: answers in the key of the person's emotion, on what they said; seeded."""

from __future__ import annotations

from pathlib import Path

import pytest

from pepper_app.core.affect_types import EMOTIONS, Affect, FusedAffect
from pepper_app.core.dialogue import DialogueTurn, PolicyContext
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.factory import build_policy
from pepper_app.policy.rules import (
    ACKS,
    ECHO_ACKS,
    ECHO_FOLLOW_UPS,
    EMOTION_FOLLOW_UPS,
    FILLERS,
    FOLLOW_UPS,
    NEGATIVE_EMOTIONS,
    RulePolicy,
    classify,
    echo,
    filler,
    reply_kind,
)
from pepper_app.policy.vocabulary import TOPICS


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("", "none"),
        ("   ", "none"),
        ("Do you like it?", "question"),
        ("I hate rainy days, they are the worst", "anger"),
        ("I love it, it is great", "joy"),
        ("I am not happy about it", "sadness"),
        ("I'm not worried at all", "neutral"),
        ("hm okay", "short"),
        ("we went there last year with friends", "neutral"),
    ],
)
def test_classify(text: str, kind: str) -> None:
    assert classify(text) == kind


def test_every_topic_has_follow_ups_that_name_it() -> None:
    assert set(FOLLOW_UPS) == set(TOPICS)
    for topic, lines in FOLLOW_UPS.items():
        assert len(lines) >= 3
        assert any(topic in line.lower() for line in lines), topic


def test_answers_with_acknowledgement_and_a_topic_question() -> None:
    policy = RulePolicy(seed=3)
    ctx = PolicyContext(user_id="u", topic="music", user_text="I love jazz so much")
    response = policy.respond(ctx)
    assert any(response.text.startswith(a) for a in ACKS["joy"])
    assert response.text.endswith(("?", "."))
    assert response.source == "rules" and response.query == "I love jazz so much"
    assert response.latency_s >= 0


def test_seeded_and_not_repeating_itself() -> None:
    ctx = PolicyContext(user_id="u", topic="food", user_text="pasta")
    a = [RulePolicy(seed=5).respond(ctx).text for _ in range(1)]
    b = [RulePolicy(seed=5).respond(ctx).text for _ in range(1)]
    assert a == b
    policy = RulePolicy(seed=5)
    texts = [policy.respond(ctx).text for _ in range(6)]
    assert len(set(texts)) == 6


def test_avoids_what_was_already_said() -> None:
    opener = FOLLOW_UPS["pets"][0]
    history = (DialogueTurn("robot", f"Let's talk about pets. {opener}"),)
    for seed in range(20):
        ctx = PolicyContext(user_id="u", topic="pets", user_text="yes", history=history)
        assert opener not in RulePolicy(seed=seed).respond(ctx).text


def test_unknown_topic_still_answers() -> None:
    response = RulePolicy(seed=0).respond(PolicyContext("u", "quantum", "hello there"))
    assert response.text


def test_factory_builds_rules_and_reports_a_missing_gpt(monkeypatch: pytest.MonkeyPatch) -> None:
    assert isinstance(build_policy(PolicyConfig(kind="rules"), seed=1, user_id="u"), RulePolicy)
    import sys

    monkeypatch.setitem(sys.modules, "pepper_app.policy.gpt", None)
    from pepper_app.policy.factory import PolicyUnavailable

    with pytest.raises(PolicyUnavailable, match="kind = 'gpt' cannot be imported"):
        build_policy(PolicyConfig(kind="gpt"), seed=1, user_id="u")


# Lines written for this test: none occurs in any other file of the repository
# (test_lines_are_new checks it), so the lexicon was not fitted to them.
EMOTION_LINES: dict[str, tuple[str, ...]] = {
    "sadness": (
        "My uncle passed away on Sunday and I keep thinking about him.",
        "Since the divorce the flat feels so empty and I cry most evenings.",
        "I am not happy at all with how my exam went.",
    ),
    "fear": (
        "I am terrified of the surgery my mum is having next week.",
        "The noises in the attic at night make me so anxious.",
        "What if nobody comes to my first exhibition?",
    ),
    "anger": (
        "The landlord kept our deposit for no reason, it is so unfair.",
        "Someone stole the front wheel off my bicycle outside the library.",
        "I'm fed up with the neighbours hammering every single morning.",
    ),
    "disgust": (
        "There was a slimy hair in my soup at the canteen, disgusting.",
        "The bins behind the bakery smelled rotten in the heat.",
        "Ew, my flatmate left mouldy dishes in the sink for a week.",
    ),
    "joy": (
        "I finally got promoted to head nurse and I'm thrilled!",
        "We adopted a kitten yesterday and she is perfect.",
        "My brother got engaged on the beach, we are all so happy!",
    ),
    "surprise": (
        "Guess what, my grandad turned up at the wedding on a motorbike!",
        "I can't believe the old oak in the park fell over last night.",
        "Suddenly the whole orchestra started playing in the train station.",
    ),
}


def _acks_of(emotion: str, text: str, topic: str) -> tuple[str, ...]:
    found = echo(text)
    acks = ECHO_ACKS[emotion] if found is not None and emotion in ECHO_ACKS else ACKS[emotion]
    return tuple(a.format(echo=found, topic=topic) for a in acks)


def test_lines_are_new() -> None:
    root = Path(__file__).resolve().parents[3]
    here = Path(__file__).resolve()
    folders = ("pepper_app", "sim", "tests", "benchmarks", "docs", "examples", "behaviours")
    for path in (p for folder in folders for p in (root / folder).rglob("*")):
        if path.suffix not in (".py", ".json", ".jsonl", ".txt", ".md", ".csv") or path == here:
            continue
        text = path.read_text(encoding="utf-8", errors="ignore")
        for lines in EMOTION_LINES.values():
            assert not any(line in text for line in lines), path


@pytest.mark.parametrize(
    ("emotion", "text"), [(e, t) for e, lines in EMOTION_LINES.items() for t in lines]
)
def test_words_alone_give_an_answer_in_the_key_of_their_emotion(emotion: str, text: str) -> None:
    assert classify(text) == emotion
    response = RulePolicy(seed=2).respond(PolicyContext("u", "family", text))
    assert response.text.startswith(_acks_of(emotion, text, "family"))
    if emotion in EMOTION_FOLLOW_UPS:
        found = echo(text)
        echoed = [e.format(echo=found) for e in ECHO_FOLLOW_UPS.get(emotion, ()) if found]
        assert response.text.endswith((*EMOTION_FOLLOW_UPS[emotion], *echoed))
    cheer = [a for a in ACKS["joy"] + ACKS["surprise"] if a in response.text]
    assert emotion in ("joy", "surprise") or not cheer


def fused(emotion: str, confidence: float = 0.8) -> FusedAffect:
    probs = tuple(0.9 if e == emotion else 0.1 / (len(EMOTIONS) - 1) for e in EMOTIONS)
    return FusedAffect(fused=Affect(probs, 0.0, 0.0, confidence))


@pytest.mark.parametrize("emotion", ["sadness", "fear", "anger", "disgust", "joy", "surprise"])
def test_the_detected_emotion_sets_the_key_of_plain_words(emotion: str) -> None:
    text = "We went to the market near the station this morning."
    assert classify(text) == "neutral"
    ctx = PolicyContext("u", "food", text, affect=fused(emotion))
    assert reply_kind(ctx) == emotion
    assert RulePolicy(seed=0).respond(ctx).text.startswith(_acks_of(emotion, text, "food"))


def test_an_unsure_or_neutral_detection_leaves_the_words_to_decide() -> None:
    text = "My hamster died this morning."
    assert reply_kind(PolicyContext("u", "pets", text, affect=fused("joy", 0.05))) == "sadness"
    assert reply_kind(PolicyContext("u", "pets", text, affect=fused("neutral"))) == "sadness"


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("I just sold my grandfather's old piano.", "your grandfather's old piano"),
        ("My car broke down on the motorway.", "your car"),
        ("Our garden flooded again", "your garden"),
        ("My sister called yesterday", "your sister"),
        ("my cat died in her sleep", "your cat"),
        ("We went to the coast.", None),
        ("My stupid printer jammed.", None),
    ],
)
def test_echo_turns_what_they_named_round(text: str, expected: str | None) -> None:
    assert echo(text) == expected


def test_the_answer_names_what_they_spoke_of() -> None:
    text = "My daughter took her first bus ride alone"
    response = RulePolicy(seed=0).respond(PolicyContext("u", "family", text))
    assert "your daughter" in response.text


def test_a_question_to_the_robot_is_not_met_with_cheer() -> None:
    text = "Do you like board games? I love playing them with friends."
    assert classify(text) == "joy"  # the answer sentence, not the question, carries it
    assert classify("Do you like board games?") == "question"
    response = RulePolicy(seed=0).respond(PolicyContext("u", "family", "Do you like games?"))
    assert response.text.startswith(tuple(a.format(topic="family") for a in ACKS["question"]))


@pytest.mark.parametrize("emotion", EMOTIONS)
def test_fillers_suit_the_emotion(emotion: str) -> None:
    said = {filler(emotion, turn) for turn in range(6)}
    assert said == set(FILLERS[emotion]) and all(len(f.split()) <= 3 for f in said)
    if emotion in NEGATIVE_EMOTIONS:
        assert not said & {*FILLERS["joy"], *FILLERS["surprise"]}
    assert filler("bewildered", 0) == FILLERS["neutral"][0]
