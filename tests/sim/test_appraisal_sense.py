"""Simulated people notice nonsense: the appraisal's relevance and congruence terms,
read by the simulator's own rules (no sentence encoder, no policy code)."""

from __future__ import annotations

import numpy as np
import pytest

from pepper_app.affect.circumplex import CIRCUMPLEX
from sim import appraisal
from sim.human import SimHuman
from sim.personas import PERSONAS
from sim.utterances import UtteranceBank

PERSON = PERSONAS["enthusiast"]


def test_sympathy_to_joy_displeases_and_the_same_words_to_sadness_do_not() -> None:
    line = "I can see why that annoys you."
    to_joy, _ = appraisal.appraise(line, PERSON, "weather", emotion="joy")
    to_anger, _ = appraisal.appraise(line, PERSON, "weather", emotion="anger")
    unknown, _ = appraisal.appraise(line, PERSON, "weather")
    assert to_anger - to_joy == pytest.approx(appraisal.CONGRUENCE_GAIN)
    assert to_anger == pytest.approx(unknown)


def test_cheering_at_sadness_displeases() -> None:
    line = "How lovely! That's great to hear!"
    to_sad, _ = appraisal.appraise(line, PERSON, "pets", emotion="sadness")
    to_joy, _ = appraisal.appraise(line, PERSON, "pets", emotion="joy")
    assert to_joy - to_sad == pytest.approx(appraisal.CONGRUENCE_GAIN)


def test_the_stance_rule() -> None:
    read = appraisal.taste_model.read
    assert appraisal.stance(read("I'm sorry, that sounds hard.")) == "sympathy"
    assert appraisal.stance(read("How wonderful!")) == "cheer"
    assert appraisal.stance(read("I'm sorry, but how wonderful!")) == "mixed"
    assert appraisal.stance(read("The station is on the left.")) == "neutral"
    assert not appraisal.congruent("joy", "mixed") and not appraisal.congruent("sadness", "mixed")
    assert appraisal.congruent("neutral", "cheer") and not appraisal.congruent("fear", "cheer")


def test_an_answer_about_what_they_said_pleases_more_than_one_about_anything_else() -> None:
    def relate(said: str, utterance: str) -> float:
        return 0.6 if "snow" in utterance.lower() else 0.0

    said = "Fresh snow makes me so happy."
    on, _ = appraisal.appraise("Snow days!", PERSON, "weather", said=said, relate=relate)
    off, _ = appraisal.appraise("Careers!", PERSON, "weather", said=said, relate=relate)
    f = appraisal.features("Careers!", "weather", said=said, relate=relate)
    assert f.relevance == 0.0
    base = appraisal.appraise_features(appraisal.features("Careers!", "weather"), PERSON)[0]
    assert off - base == pytest.approx(-appraisal.RELEVANCE_GAIN * appraisal.RELEVANCE_PIVOT)
    on_base = appraisal.appraise_features(appraisal.features("Snow days!", "weather"), PERSON)[0]
    assert on - on_base == pytest.approx(
        appraisal.RELEVANCE_GAIN * (0.6 - appraisal.RELEVANCE_PIVOT)
    )
    assert appraisal.features("Careers!", "weather", relate=relate).relevance is None


def test_lexical_relate_ranks_the_on_topic_reply_higher() -> None:
    said = "Fresh snow makes me so happy."
    on = appraisal.lexical_relate(said, "Snow days are the best, did you build a snowman?")
    off = appraisal.lexical_relate(said, "Many people change careers three times.")
    assert on > appraisal.RELEVANCE_PIVOT > off == 0.0
    assert 0.0 <= appraisal.lexical_relate(said, said) <= 1.0


def test_a_simulated_person_relates_the_robot_to_their_own_last_line() -> None:
    heard: list[tuple[str, str]] = []

    def relate(said: str, utterance: str) -> float:
        heard.append((said, utterance))
        return 0.5

    human = SimHuman("p", PERSON, UtteranceBank.load(), np.random.default_rng(0), relate=relate)
    human.hear("Hello there!", 1.0)
    assert heard == []  # they have said nothing yet
    reply = human.reply(2.0)
    human.set_affect(*CIRCUMPLEX["joy"])
    human.hear("That sounds wonderful!", 3.0)
    assert heard == [(reply.text, "That sounds wonderful!")]
