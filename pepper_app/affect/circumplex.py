"""Russell's circumplex for MELD's seven emotions and the psychological reward.

Valence/arousal are NRC-VAD v1.0 (Mohammad 2018) rescaled 2x-1 to [-1, 1];
neutral sits at the origin by convention. The reward of an emotion is its
distance from the origin, signed by whether the emotion is pleasant:
r = sign * sqrt(A^2 + V^2). Surprise is either: MELD's Sentiment column (or the
caller's `surprise_sign`) decides, and its valence takes that sign too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from pepper_app.core.affect_types import EMOTIONS, Affect

CIRCUMPLEX: dict[str, tuple[float, float]] = {
    "neutral": (0.0, 0.0),
    "joy": (0.96, 0.65),
    "surprise": (0.75, 0.75),
    "anger": (-0.67, 0.73),
    "sadness": (-0.90, -0.42),
    "disgust": (-0.90, 0.55),
    "fear": (-0.85, 0.68),
}

SIGN: dict[str, float] = {
    "neutral": 0.0,
    "joy": 1.0,
    "surprise": 1.0,
    "anger": -1.0,
    "sadness": -1.0,
    "disgust": -1.0,
    "fear": -1.0,
}

SENTIMENT_SIGN: dict[str, float] = {"positive": 1.0, "negative": -1.0, "neutral": 0.0}


def _check_emotion(emotion: str) -> None:
    if emotion not in CIRCUMPLEX:
        raise ValueError(f"unknown emotion {emotion!r}: expected one of {', '.join(EMOTIONS)}")


def surprise_sign_of(sentiment: str | None) -> float:
    """The sign surprise takes under a MELD sentiment; no sentiment (None) counts as positive.

    Raises:
        ValueError: a sentiment that is not one of `SENTIMENT_SIGN`.
    """
    if sentiment is None:
        return 1.0
    if sentiment not in SENTIMENT_SIGN:
        raise ValueError(
            f"unknown sentiment {sentiment!r}: expected one of {', '.join(SENTIMENT_SIGN)}"
        )
    return SENTIMENT_SIGN[sentiment]


def va(emotion: str, sentiment: str | None = None) -> tuple[float, float]:
    """(valence, arousal) of an emotion; negative surprise mirrors its valence."""
    _check_emotion(emotion)
    valence, arousal = CIRCUMPLEX[emotion]
    if emotion == "surprise":
        valence = abs(valence) * surprise_sign_of(sentiment)
    return valence, arousal


def reward(emotion: str, sentiment: str | None = None) -> float:
    """The circumplex reward of one emotion: sign * sqrt(A^2 + V^2).

    Surprise takes its sign from `sentiment`.
    """
    _check_emotion(emotion)
    valence, arousal = CIRCUMPLEX[emotion]
    sign = surprise_sign_of(sentiment) if emotion == "surprise" else SIGN[emotion]
    return sign * math.hypot(valence, arousal)


def _check_probs(probs: Sequence[float]) -> None:
    if len(probs) != len(EMOTIONS):
        raise ValueError(f"need {len(EMOTIONS)} probabilities in EMOTIONS order, got {len(probs)}")


def expected_reward(probs: Sequence[float], surprise_sign: float = 1.0) -> float:
    """The reward's expectation under class probabilities in `EMOTIONS` order."""
    _check_probs(probs)
    total = 0.0
    for emotion, p in zip(EMOTIONS, probs, strict=True):
        valence, arousal = CIRCUMPLEX[emotion]
        sign = surprise_sign if emotion == "surprise" else SIGN[emotion]
        total += float(p) * sign * math.hypot(valence, arousal)
    return total


def expected_va(probs: Sequence[float], surprise_sign: float = 1.0) -> tuple[float, float]:
    """Expected (valence, arousal) under class probabilities in `EMOTIONS` order."""
    _check_probs(probs)
    valence_sum = 0.0
    arousal_sum = 0.0
    for emotion, p in zip(EMOTIONS, probs, strict=True):
        valence, arousal = CIRCUMPLEX[emotion]
        if emotion == "surprise":
            valence = abs(valence) * surprise_sign
        valence_sum += float(p) * valence
        arousal_sum += float(p) * arousal
    return valence_sum, arousal_sum


def affect_reward(a: Affect) -> float:
    """Psychological reward of an estimate: the expectation under its probabilities.

    Surprise takes the sign of the estimate's own valence, the best evidence of
    whether it was a pleasant or an unpleasant surprise.
    """
    return expected_reward(a.probs, surprise_sign=-1.0 if a.valence < 0 else 1.0)
