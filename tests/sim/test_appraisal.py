"""Each person reacts to the style and topic of what the robot says, in the
direction their taste implies, from the text alone."""

from __future__ import annotations

import pytest

from sim.appraisal import appraise, detect_topics, features, repetition
from sim.personas import PERSONAS
from sim.taste import DIMENSIONS, Taste

ENTHUSIASTIC_QUESTION = "Wow, that's amazing! What do you love most about it?"
BRIEF_CALM = "I see. Go on."
EMPATHIC = "That sounds hard. I understand, take your time and tell me more."
INFORMATIVE = (
    "In fact, the first public library opened in 1731, because readers pooled their money "
    "to share books."
)
GUSHING = "Wow! Amazing! That is so fantastic and wonderful, I love it, how exciting!"


def test_features_carry_the_taste_reading() -> None:
    f = features(ENTHUSIASTIC_QUESTION)
    assert set(f.reading) == set(DIMENSIONS)
    assert f.reading["asking"] == 1.0 and f.reading["cheer"] > 0.5
    assert features(BRIEF_CALM).reading["length"] < 0
    assert features(EMPATHIC).reading["sympathy"] >= 0.6
    assert features(INFORMATIVE).reading["facts"] >= 0.8


def test_topic_detection_and_carry_over() -> None:
    assert detect_topics(["do", "you", "have", "a", "dog", "or", "a", "cat"]) == ("pets",)
    assert detect_topics(["nothing", "in", "particular"]) == ()
    skeptic = PERSONAS["skeptic"]
    assert features("Tell me more.", current_topic="music").topic_for(skeptic) == "music"
    assert features("Which film did you watch?", "music").topic_for(skeptic) == "movies"


def test_offered_a_choice_each_persona_hears_its_favourite() -> None:
    f = features("Shall we talk about music, work or family?")
    assert f.topics == ("music", "family", "work")
    assert f.topic_for(PERSONAS["enthusiast"]) == "music"
    assert f.topic_for(PERSONAS["skeptic"]) == "work"
    assert f.topic_for(PERSONAS["empath"]) == "family"


@pytest.mark.parametrize(
    ("utterance", "likes", "dislikes"),
    [
        (ENTHUSIASTIC_QUESTION, "enthusiast", "introvert"),
        (GUSHING, "enthusiast", "skeptic"),
        (INFORMATIVE, "skeptic", "enthusiast"),
        (EMPATHIC, "empath", "skeptic"),
        (BRIEF_CALM, "introvert", "empath"),
    ],
)
def test_style_moves_valence_by_persona(utterance: str, likes: str, dislikes: str) -> None:
    dv_like, _ = appraise(utterance, PERSONAS[likes], None)
    dv_dislike, _ = appraise(utterance, PERSONAS[dislikes], None)
    assert dv_like > 0
    assert dv_dislike < 0


def test_the_opposite_taste_reverses_the_taste_term() -> None:
    taste = PERSONAS["enthusiast"].typical_taste()
    for line in (ENTHUSIASTIC_QUESTION, INFORMATIVE, BRIEF_CALM):
        liked = appraise(line, taste, None)[0]
        assert appraise(line, taste.opposite(), None)[0] == pytest.approx(-liked)


def test_a_persona_is_appraised_as_its_typical_member() -> None:
    persona = PERSONAS["grump"]
    assert appraise(GUSHING, persona, "food") == appraise(GUSHING, persona.typical_taste(), "food")
    neutral = Taste(dict.fromkeys(DIMENSIONS, 0.0))
    assert appraise(GUSHING, neutral, None)[0] == 0.0


def test_enthusiasm_arouses_and_calm_soothes() -> None:
    persona = PERSONAS["introvert"]
    _, da_gush = appraise(GUSHING, persona, None)
    _, da_calm = appraise(BRIEF_CALM, persona, None)
    assert da_gush > 0 > da_calm


def test_topic_preference_counts() -> None:
    skeptic = PERSONAS["skeptic"]
    liked = "Let us talk about your job and your office."
    disliked = "Let us talk about your dog and your cat."
    assert appraise(liked, skeptic, None)[0] > appraise(disliked, skeptic, None)[0]
    # no topic words: the current topic carries on
    assert (
        appraise("Tell me more.", skeptic, "work")[0]
        > appraise("Tell me more.", skeptic, "pets")[0]
    )


def test_repeating_the_previous_utterance_displeases_everyone() -> None:
    line = "What kind of music do you like to listen to these days?"
    assert repetition(line, line) == 1.0
    assert repetition(line, None) == 0.0
    for persona in PERSONAS.values():
        fresh = appraise(line, persona, "music", previous="Hello there, I am Pepper.")[0]
        repeated = appraise(line, persona, "music", previous=line)[0]
        assert repeated < fresh - 0.2


@pytest.mark.parametrize("odd", ["", "   ", "?!?!", "ça va? 日本語 🙂", "word " * 500])
def test_odd_text_gives_finite_bounded_deltas(odd: str) -> None:
    for persona in PERSONAS.values():
        dv, da = appraise(odd, persona, "music", previous=odd)
        assert abs(dv) < 1.0 and abs(da) < 1.0
