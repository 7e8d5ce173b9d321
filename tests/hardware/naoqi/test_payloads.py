"""Pepper's own affect readings, on payloads shaped exactly as NAOqi delivers them."""

from __future__ import annotations

import math

import pytest

from hardware.naoqi.payloads import (
    RobotAffectError,
    attention_of,
    from_expression_properties,
    from_person_state,
    from_voice_emotion,
)
from pepper_app.core.errors import DataError


def test_expression_properties_happy_face_is_joy() -> None:
    # PeoplePerception/Person/<id>/ExpressionProperties = [neutral, happy, surprised, angry, sad]
    a = from_expression_properties([0.05, 0.85, 0.05, 0.0, 0.05])
    assert a.source == "pepper"
    assert a.emotion == "joy" and a.valence > 0.6
    assert a.prob("disgust") == 0.0 and a.prob("fear") == 0.0
    assert sum(a.probs) == pytest.approx(1.0)


def test_expression_properties_sad_and_angry_faces_are_negative() -> None:
    sad = from_expression_properties([0.1, 0.0, 0.0, 0.1, 0.8])
    angry = from_expression_properties([0.1, 0.0, 0.0, 0.8, 0.1])
    assert sad.emotion == "sadness" and sad.valence < -0.5 and sad.arousal < 0
    assert angry.emotion == "anger" and angry.valence < -0.4 and angry.arousal > 0.4


def test_expression_properties_confidence_follows_how_decided_the_face_is() -> None:
    decided = from_expression_properties([0.0, 1.0, 0.0, 0.0, 0.0])
    torn = from_expression_properties([0.2, 0.2, 0.2, 0.2, 0.2])
    assert decided.confidence > torn.confidence > 0
    assert from_expression_properties([0, 0, 0, 0, 0]).confidence == 0.0


@pytest.mark.parametrize(
    "payload, match",
    [
        ([0.2, 0.8, 0.0, 0.0], "list of 5"),
        ([0.2, 1.8, 0.0, 0.0, 0.0], r"happy.*\[0.0, 1.0\]"),
        ([0.2, math.nan, 0.0, 0.0, 0.0], "happy"),
        ("neutral", "list of 5"),
        ([0.2, "x", 0.0, 0.0, 0.0], "happy"),
    ],
)
def test_malformed_expression_properties_raise(payload: object, match: str) -> None:
    with pytest.raises(RobotAffectError, match=match):
        from_expression_properties(payload)  # type: ignore[arg-type]


def test_voice_emotion_documented_example_on_the_0_to_5_scale() -> None:
    # NAOqi 2.4 docs: [[4,3],[0,2,1,3,0],1] -> sorrow at level 3, rather monotone.
    a = from_voice_emotion([[4, 3], [0, 2, 1, 3, 0], 1], scale=5)
    assert a.emotion == "sadness"
    assert a.arousal == pytest.approx(2 * 1 / 5 - 1)
    assert a.valence < 0
    assert a.confidence == pytest.approx(0.3 + 0.5 * 3 / 5)


def test_voice_emotion_on_the_0_to_10_scale_reads_joy_and_laughter_as_joy() -> None:
    a = from_voice_emotion([[3, 8], [1, 0, 8, 0, 6], 9])
    assert a.emotion == "joy" and a.prob("joy") == pytest.approx(14 / 15)
    assert a.arousal == pytest.approx(0.8)
    calm = from_voice_emotion([[1, 9], [9, 0, 1, 0, 0], 0])
    assert calm.emotion == "neutral" and calm.arousal == pytest.approx(-1.0)


def test_voice_emotion_unknown_match_has_no_confidence() -> None:
    assert from_voice_emotion([[0, 0], [0, 0, 0, 0, 0], 0]).confidence == 0.0


@pytest.mark.parametrize(
    "payload, scale, match",
    [
        ([[3, 8], [1, 0, 8, 0, 6], 9], 5, r"matched emotion level"),
        ([[3, 4], [1, 0, 8, 0, 6]], 10, "list of 3"),
        ([[7, 4], [1, 0, 8, 0, 6], 3], 10, "matched emotion index"),
        ([[2.5, 4], [1, 0, 8, 0, 6], 3], 10, "matched emotion index = 2.5"),
        ([[3, 4], [1, 0, 8, 0], 3], 10, "emotion levels"),
        ([[3, 4], [1, 0, 8, 0, 6], 11], 10, "excitement"),
        ([[3, 4], [1, 0, 8, 0, 6], 3], 7, "scale"),
    ],
)
def test_malformed_voice_emotion_raises(payload: object, scale: float, match: str) -> None:
    with pytest.raises(RobotAffectError, match=match):
        from_voice_emotion(payload, scale=scale)  # type: ignore[arg-type]


def person_state_tuple(valence: float, excitement: float, joy: float, sorrow: float) -> list:
    # ALMood PersonState: (valence, attention, bodyLanguageState(ease), smile, expressions)
    # expressions: (calm, anger, joy, sorrow, laughter, excitement, surprise), leaves (value, conf).
    return [
        [valence, 0.9],
        [0.7, 0.8],
        [[0.5, 0.6]],
        [joy, 0.7],
        [
            [0.2, 0.8],
            [0.0, 0.8],
            [joy, 0.8],
            [sorrow, 0.8],
            [0.0, 0.8],
            [excitement, 0.9],
            [0.0, 0.5],
        ],
    ]


def test_person_state_as_libqi_tuples() -> None:
    happy = from_person_state(person_state_tuple(0.8, 0.9, 0.9, 0.0))
    assert happy.emotion == "joy"
    assert happy.valence > 0.6 and happy.arousal > 0.6
    assert happy.confidence == pytest.approx(0.9)
    sad = from_person_state(person_state_tuple(-0.7, 0.1, 0.0, 0.9))
    assert sad.emotion == "sadness" and sad.valence < -0.5 and sad.arousal < -0.3
    assert attention_of(person_state_tuple(0.0, 0.5, 0.0, 0.0)) == (0.7, 0.8)


def test_person_state_as_a_dict_reads_the_same() -> None:
    names = ("calm", "anger", "joy", "sorrow", "laughter", "excitement", "surprise")
    raw = person_state_tuple(0.8, 0.9, 0.9, 0.0)
    as_dict = {
        "valence": {"value": raw[0][0], "confidence": raw[0][1]},
        "attention": {"value": raw[1][0], "confidence": raw[1][1]},
        "bodyLanguageState": {"ease": {"level": 0.5, "confidence": 0.6}},
        "smile": {"value": raw[3][0], "confidence": raw[3][1]},
        "expressions": {
            n: {"value": v, "confidence": c} for n, (v, c) in zip(names, raw[4], strict=True)
        },
    }
    assert from_person_state(as_dict) == from_person_state(raw)


def test_malformed_person_state_raises_a_data_error() -> None:
    raw = person_state_tuple(1.5, 0.5, 0.5, 0.0)
    with pytest.raises(DataError, match=r"valence.value = 1.5.*\[-1.0, 1.0\]"):
        from_person_state(raw)
    with pytest.raises(RobotAffectError, match="no 'expressions'"):
        from_person_state({"valence": {"value": 0.1, "confidence": 0.5}})
    with pytest.raises(RobotAffectError, match="list of 5"):
        from_person_state([[0.1, 0.5]])
