"""The circumplex table and the psychological reward: sign and magnitude at each emotion."""

from __future__ import annotations

import math

import pytest

from pepper_app.affect.circumplex import (
    CIRCUMPLEX,
    affect_reward,
    expected_reward,
    expected_va,
    reward,
    va,
)
from pepper_app.core.affect_types import EMOTIONS, Affect


def one_hot(emotion: str) -> tuple[float, ...]:
    return tuple(1.0 if e == emotion else 0.0 for e in EMOTIONS)


def test_table_matches_nrc_vad_rescaled() -> None:
    assert set(CIRCUMPLEX) == set(EMOTIONS)
    assert CIRCUMPLEX["anger"] == (-0.67, 0.73)
    assert CIRCUMPLEX["disgust"] == (-0.90, 0.55)
    assert CIRCUMPLEX["fear"] == (-0.85, 0.68)
    assert CIRCUMPLEX["joy"] == (0.96, 0.65)
    assert CIRCUMPLEX["sadness"] == (-0.90, -0.42)
    assert CIRCUMPLEX["surprise"] == (0.75, 0.75)
    assert CIRCUMPLEX["neutral"] == (0.0, 0.0)


@pytest.mark.parametrize(
    ("emotion", "sentiment", "expected"),
    [
        ("neutral", None, 0.0),
        ("joy", None, math.sqrt(0.96**2 + 0.65**2)),
        ("surprise", "positive", math.sqrt(0.75**2 + 0.75**2)),
        ("surprise", "negative", -math.sqrt(0.75**2 + 0.75**2)),
        ("surprise", None, math.sqrt(0.75**2 + 0.75**2)),
        ("anger", None, -math.sqrt(0.67**2 + 0.73**2)),
        ("sadness", None, -math.sqrt(0.90**2 + 0.42**2)),
        ("disgust", None, -math.sqrt(0.90**2 + 0.55**2)),
        ("fear", None, -math.sqrt(0.85**2 + 0.68**2)),
    ],
)
def test_reward_sign_and_magnitude(emotion: str, sentiment: str | None, expected: float) -> None:
    assert reward(emotion, sentiment) == pytest.approx(expected, abs=1e-12)
    sign = -1.0 if sentiment == "negative" else 1.0
    assert expected_reward(one_hot(emotion), surprise_sign=sign) == pytest.approx(expected)


def test_reward_orders_emotions_sensibly() -> None:
    assert reward("joy") > reward("surprise", "positive") > reward("neutral") == 0.0
    assert reward("fear") < reward("disgust") < reward("sadness") < reward("anger") < 0.0


def test_expected_reward_is_linear_in_probs() -> None:
    probs = [0.5 if e in ("joy", "anger") else 0.0 for e in EMOTIONS]
    assert expected_reward(probs) == pytest.approx(0.5 * reward("joy") + 0.5 * reward("anger"))
    uniform = [1 / 7] * 7
    assert expected_reward(uniform, -1.0) < expected_reward(uniform, 1.0)


def test_expected_va_mirrors_negative_surprise() -> None:
    assert expected_va(one_hot("surprise"), 1.0) == pytest.approx((0.75, 0.75))
    assert expected_va(one_hot("surprise"), -1.0) == pytest.approx((-0.75, 0.75))
    assert va("surprise", "negative") == (-0.75, 0.75)
    assert expected_va(one_hot("sadness")) == pytest.approx((-0.90, -0.42))
    half = [0.5 if e in ("neutral", "joy") else 0.0 for e in EMOTIONS]
    assert expected_va(half) == pytest.approx((0.48, 0.325))


def test_affect_reward_signs_surprise_by_valence() -> None:
    pleasant = Affect(one_hot("surprise"), 0.6, 0.7, 1.0, "text")
    unpleasant = Affect(one_hot("surprise"), -0.6, 0.7, 1.0, "text")
    assert affect_reward(pleasant) == pytest.approx(reward("surprise", "positive"))
    assert affect_reward(unpleasant) == pytest.approx(reward("surprise", "negative"))
    assert affect_reward(Affect.neutral()) == 0.0


def test_bad_inputs_are_rejected() -> None:
    with pytest.raises(ValueError, match="unknown emotion 'happy'"):
        reward("happy")
    with pytest.raises(ValueError, match="unknown sentiment"):
        reward("surprise", "mixed")
    with pytest.raises(ValueError, match="need 7 probabilities"):
        expected_reward([1.0, 0.0])
    with pytest.raises(ValueError, match="need 7 probabilities"):
        expected_va([1.0])
