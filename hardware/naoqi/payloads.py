"""Pepper's own affect readings (NAOqi) converted into `Affect` (source "pepper").

The payloads are taken exactly as NAOqi delivers them, so the NAOqi backend only
wires services and events to these functions:

- ALFaceCharacteristics writes `PeoplePerception/Person/<id>/ExpressionProperties`
  to ALMemory: `[neutral, happy, surprised, angry, sad]`, each in [0, 1].
- ALVoiceEmotionAnalysis raises `ALVoiceEmotionAnalysis/EmotionRecognized` with
  `[[matched index, matched level], [calm, anger, joy, sorrow, laughter], excitement]`;
  index 0 = unknown, 1 calm, 2 anger, 3 joy, 4 sorrow. The levels are integers in
  0..10 on NAOqi 2.5 and later and 0..5 on NAOqi 2.1-2.4 (`scale`).
- ALMood `currentPersonState()` / `personStateFromUserSession(id)` return a
  PersonState struct `(valence, attention, bodyLanguageState(ease), smile,
  expressions(calm, anger, joy, sorrow, laughter, excitement, surprise))` whose
  leaves are `(value, confidence)` pairs (ease: `(level, confidence)`); valence is
  in [-1, 1], the rest in [0, 1]. libqi hands it over as nested tuples/lists or,
  from some bindings, as dicts keyed by the field names; both are accepted.

A malformed payload raises `RobotAffectError`, naming what was wrong and what was
expected: the caller (the NAOqi backend) logs it and drops the reading.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pepper_app.affect.circumplex import expected_va
from pepper_app.affect.modality import make_affect
from pepper_app.core.affect_types import EMOTIONS, Affect
from pepper_app.core.errors import DataError

SOURCE = "pepper"
EXPRESSION_PROPERTIES = ("neutral", "happy", "surprised", "angry", "sad")
VOICE_EMOTIONS = ("calm", "anger", "joy", "sorrow", "laughter")
MATCHED_EMOTIONS = ("unknown", "calm", "anger", "joy", "sorrow")
"""What EmotionRecognized's matched index names (laughter is never the dominant one)."""
MOOD_EXPRESSIONS = ("calm", "anger", "joy", "sorrow", "laughter", "excitement", "surprise")
PERSON_STATE_FIELDS = ("valence", "attention", "bodyLanguageState", "smile", "expressions")

# Which MELD emotion each NAOqi label feeds (laughter counts as joy; calm as neutral).
_TO_EMOTION = {
    "neutral": "neutral",
    "happy": "joy",
    "surprised": "surprise",
    "angry": "anger",
    "sad": "sadness",
    "calm": "neutral",
    "anger": "anger",
    "joy": "joy",
    "sorrow": "sadness",
    "laughter": "joy",
    "surprise": "surprise",
}


class RobotAffectError(DataError):
    """A NAOqi affect payload does not have the documented shape or ranges."""


def _number(value: Any, what: str, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise RobotAffectError(f"{what} = {value!r}: expected a number in [{lo}, {hi}]")
    x = float(value)
    if not math.isfinite(x) or not lo <= x <= hi:
        raise RobotAffectError(f"{what} = {value!r}: expected a number in [{lo}, {hi}]")
    return x


def _sequence(value: Any, what: str, length: int) -> Sequence[Any]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence) or len(value) != length:
        raise RobotAffectError(f"{what} = {value!r}: expected a list of {length} values")
    return value


def _probs(scores: Mapping[str, float]) -> np.ndarray:
    probs = np.zeros(len(EMOTIONS))
    for label, score in scores.items():
        probs[EMOTIONS.index(_TO_EMOTION[label])] += score
    return probs


def _affect(probs: np.ndarray, confidence: float, arousal: float | None = None) -> Affect:
    total = float(probs.sum())
    if total <= 0.0:
        return Affect.neutral(SOURCE, confidence=0.0)
    probs = probs / total
    positive = probs[EMOTIONS.index("joy")]
    negative = sum(probs[EMOTIONS.index(e)] for e in ("anger", "sadness", "disgust", "fear"))
    valence, circumplex_arousal = expected_va(probs.tolist(), 1.0 if positive >= negative else -1.0)
    return make_affect(
        probs, valence, circumplex_arousal if arousal is None else arousal, confidence, SOURCE
    )


def from_expression_properties(values: Sequence[float], *, confidence: float = 0.6) -> Affect:
    """ALFaceCharacteristics' `[neutral, happy, surprised, angry, sad]` (each 0..1).

    The service gives no confidence of its own; `confidence` is how far the
    fusion should trust it, scaled by how decided the expression is.
    """
    seq = _sequence(values, "ExpressionProperties", len(EXPRESSION_PROPERTIES))
    scores = {
        label: _number(v, f"ExpressionProperties[{label}]", 0.0, 1.0)
        for label, v in zip(EXPRESSION_PROPERTIES, seq, strict=True)
    }
    total = sum(scores.values())
    decided = max(scores.values()) / total if total > 0 else 0.0
    return _affect(_probs(scores), confidence * decided)


def from_voice_emotion(value: Sequence[Any], *, scale: float = 10.0) -> Affect:
    """ALVoiceEmotionAnalysis' EmotionRecognized value; `scale` 10 (NAOqi >= 2.5) or 5.

    Raises:
        RobotAffectError: an unknown `scale`, or a malformed value.
    """
    if scale not in (5.0, 10.0):
        raise RobotAffectError(f"voice emotion scale = {scale!r}: expected 5 (NAOqi <= 2.4) or 10")
    seq = _sequence(value, "EmotionRecognized", 3)
    matched = _sequence(seq[0], "EmotionRecognized[0] (matched emotion)", 2)
    index = _number(matched[0], "matched emotion index", 0, len(MATCHED_EMOTIONS) - 1)
    if not index.is_integer():
        raise RobotAffectError(f"matched emotion index = {matched[0]!r}: expected 0, 1, 2, 3 or 4")
    matched_level = _number(matched[1], "matched emotion level", 0.0, scale)
    levels = _sequence(seq[1], "EmotionRecognized[1] (emotion levels)", len(VOICE_EMOTIONS))
    scores = {
        label: _number(v, f"emotion level {label}", 0.0, scale)
        for label, v in zip(VOICE_EMOTIONS, levels, strict=True)
    }
    excitement = _number(seq[2], "excitement level", 0.0, scale)
    # Excitement 0 is a monotone voice (low arousal), `scale` a very excited one.
    arousal = 2.0 * excitement / scale - 1.0
    confidence = 0.0 if index == 0 else 0.3 + 0.5 * matched_level / scale
    return _affect(_probs(scores), confidence, arousal)


def _field(state: Any, index: int, name: str) -> Any:
    if isinstance(state, Mapping):
        if name not in state:
            raise RobotAffectError(
                f"ALMood person state has no {name!r}: expected the PersonState struct"
            )
        return state[name]
    return state[index]


def _value_confidence(pair: Any, what: str, lo: float, hi: float) -> tuple[float, float]:
    if isinstance(pair, Mapping):
        keys = ("level", "confidence") if "level" in pair else ("value", "confidence")
        if not all(k in pair for k in keys):
            raise RobotAffectError(f"{what} = {pair!r}: expected {{'value', 'confidence'}}")
        raw = (pair[keys[0]], pair[keys[1]])
    else:
        raw = tuple(_sequence(pair, what, 2))
    return _number(raw[0], f"{what}.value", lo, hi), _number(raw[1], f"{what}.confidence", 0, 1)


def from_person_state(state: Any) -> Affect:
    """ALMood's PersonState (currentPersonState / personStateFromUserSession) -> Affect.

    Valence comes from ALMood's own valence, arousal from its excitement
    expression (0..1 mapped to -1..1); the emotion probabilities from the
    expressions, each weighted by its confidence; the estimate's confidence is
    ALMood's valence confidence.
    """
    if not isinstance(state, Mapping):
        state = _sequence(state, "ALMood person state", len(PERSON_STATE_FIELDS))
    valence, valence_conf = _value_confidence(_field(state, 0, "valence"), "valence", -1.0, 1.0)
    expressions = _field(state, 4, "expressions")
    if not isinstance(expressions, Mapping):
        expressions = _sequence(expressions, "expressions", len(MOOD_EXPRESSIONS))
    readings = {
        name: _value_confidence(_field(expressions, i, name), f"expressions.{name}", 0.0, 1.0)
        for i, name in enumerate(MOOD_EXPRESSIONS)
    }
    excitement, excitement_conf = readings.pop("excitement")
    scores = {name: value * conf for name, (value, conf) in readings.items()}
    probs = _probs(scores)
    total = float(probs.sum())
    probs = np.eye(len(EMOTIONS))[0] if total <= 0.0 else probs / total
    circumplex_valence, circumplex_arousal = expected_va(
        probs.tolist(), 1.0 if valence >= 0 else -1.0
    )
    arousal = (
        excitement_conf * (2.0 * excitement - 1.0) + (1.0 - excitement_conf) * circumplex_arousal
    )
    blended_valence = valence_conf * valence + (1.0 - valence_conf) * circumplex_valence
    return make_affect(probs, blended_valence, arousal, valence_conf, SOURCE)


def attention_of(state: Any) -> tuple[float, float]:
    """ALMood's attention (0..1) and its confidence from a PersonState."""
    if not isinstance(state, Mapping):
        state = _sequence(state, "ALMood person state", len(PERSON_STATE_FIELDS))
    return _value_confidence(_field(state, 1, "attention"), "attention", 0.0, 1.0)
