"""The versioned wire format of model-server requests and replies.

Layout: b"PQ" | version u8 | UTF-8 JSON object. The robot events of the bus use
the binary `pepper_app.transport.codec`; a policy request carries nested, variable data
(history, per-modality affect, extras, alternatives) that the event codec does
not carry, and its cost is dwarfed by the model call it asks for.

Everything from the network is untrusted: `decode` checks the size bound first,
then the header, then every field's type and range while rebuilding the
dataclasses, and raises `WireError` (a `CodecError`) naming what was wrong. It
never raises anything else on any input.
"""

from __future__ import annotations

import json
import math
from typing import Any

from pepper_app.core.affect_types import EMOTIONS, Affect, FusedAffect
from pepper_app.core.dialogue import DialogueTurn, LearnStats, PolicyContext, PolicyResponse
from pepper_app.transport.codec import CodecError

WIRE_VERSION: int = 1
MAGIC = b"PQ"
DEFAULT_MAX_BYTES = 256 * 1024


class WireError(CodecError):
    """A request or reply is not a valid message of this wire version."""


class TooLarge(WireError):
    """A payload is over the configured size bound."""


def encode(body: dict[str, Any]) -> bytes:
    """Serialise one message body (a JSON-able dict)."""
    try:
        text = json.dumps(body, allow_nan=False, separators=(",", ":"))
    except (TypeError, ValueError) as exc:
        raise WireError(f"cannot encode message: {exc}") from exc
    return MAGIC + bytes([WIRE_VERSION]) + text.encode("utf-8")


def decode(data: bytes, max_bytes: int = DEFAULT_MAX_BYTES) -> dict[str, Any]:
    """The message body of `data`; WireError (TooLarge over `max_bytes`) if invalid."""
    if len(data) > max_bytes:
        raise TooLarge(f"payload of {len(data)} bytes is over the bound of {max_bytes}")
    if len(data) < 3:
        raise WireError(f"payload of {len(data)} bytes is too short for a header")
    if data[:2] != MAGIC:
        raise WireError(f"payload starts with {bytes(data[:2])!r}: expected {MAGIC!r}")
    if data[2] != WIRE_VERSION:
        raise WireError(f"payload wire version {data[2]}: expected {WIRE_VERSION}")
    try:
        body = json.loads(data[3:].decode("utf-8"), parse_constant=_no_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise WireError(f"payload is not UTF-8 JSON: {exc}") from None
    if not isinstance(body, dict):
        raise WireError(f"payload is a JSON {type(body).__name__}, expected an object")
    return body


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not a finite number")


def field(body: dict[str, Any], name: str, kind: type | tuple[type, ...], where: str) -> Any:
    """`body[name]`, checked to be of `kind` (bool is never taken for a number)."""
    if name not in body:
        raise WireError(f"{where}: missing field {name!r}")
    value = body[name]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if isinstance(value, bool) and bool not in kinds:
        raise WireError(f"{where}.{name} = {value!r}: expected {_names(kinds)}")
    if float in kinds and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kinds):
        raise WireError(f"{where}.{name} = {value!r:.60}: expected {_names(kinds)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise WireError(f"{where}.{name} = {value!r}: expected a finite number")
    return value


def _names(kinds: tuple[type, ...]) -> str:
    return " or ".join("null" if k is type(None) else k.__name__ for k in kinds)


def affect_to_wire(affect: Affect) -> dict[str, Any]:
    """An `Affect` as a JSON object (the inverse of `affect_from_wire`)."""
    return {
        "probs": list(affect.probs),
        "valence": affect.valence,
        "arousal": affect.arousal,
        "confidence": affect.confidence,
        "source": affect.source,
    }


def affect_from_wire(body: Any, where: str = "affect") -> Affect:
    """Parse an `Affect`; `WireError` naming `where` and the field on anything malformed."""
    if not isinstance(body, dict):
        raise WireError(f"{where}: expected an object")
    probs = field(body, "probs", list, where)
    if len(probs) != len(EMOTIONS):
        raise WireError(f"{where}.probs: {len(probs)} values, expected {len(EMOTIONS)}")
    values = [field({"p": p}, "p", float, f"{where}.probs") for p in probs]
    try:
        return Affect(
            tuple(values),
            field(body, "valence", float, where),
            field(body, "arousal", float, where),
            field(body, "confidence", float, where),
            field(body, "source", str, where),
        )
    except ValueError as exc:
        raise WireError(f"{where}: {exc}") from None


def context_to_wire(ctx: PolicyContext) -> dict[str, Any]:
    """A `PolicyContext` as a JSON object (the inverse of `context_from_wire`)."""
    affect = None
    if ctx.affect is not None:
        affect = {
            "fused": affect_to_wire(ctx.affect.fused),
            "per_modality": {m: affect_to_wire(a) for m, a in ctx.affect.per_modality.items()},
        }
    return {
        "user_id": ctx.user_id,
        "topic": ctx.topic,
        "user_text": ctx.user_text,
        "history": [[t.speaker, t.text] for t in ctx.history],
        "affect": affect,
        "turn_index": ctx.turn_index,
    }


def context_from_wire(body: Any, where: str = "context") -> PolicyContext:
    """Parse a `PolicyContext`; `WireError` on a malformed field or an empty user id."""
    if not isinstance(body, dict):
        raise WireError(f"{where}: expected an object")
    history: list[DialogueTurn] = []
    for i, turn in enumerate(field(body, "history", list, where)):
        if (
            not isinstance(turn, list)
            or len(turn) != 2
            or turn[0] not in ("user", "robot")
            or not isinstance(turn[1], str)
        ):
            raise WireError(f'{where}.history[{i}]: expected ["user"|"robot", text]')
        history.append(DialogueTurn(turn[0], turn[1]))
    raw_affect = field(body, "affect", (dict, type(None)), where)
    affect = None
    if raw_affect is not None:
        per = field(raw_affect, "per_modality", dict, f"{where}.affect")
        affect = FusedAffect(
            fused=affect_from_wire(raw_affect.get("fused"), f"{where}.affect.fused"),
            per_modality={
                str(m): affect_from_wire(a, f"{where}.affect.per_modality.{m}")
                for m, a in per.items()
            },
        )
    user_id = field(body, "user_id", str, where)
    if not user_id:
        raise WireError(f"{where}.user_id: expected a non-empty id")
    return PolicyContext(
        user_id=user_id,
        topic=field(body, "topic", str, where),
        user_text=field(body, "user_text", str, where),
        history=tuple(history),
        affect=affect,
        turn_index=field(body, "turn_index", int, where),
    )


def response_to_wire(response: PolicyResponse) -> dict[str, Any]:
    """A `PolicyResponse` as a JSON object (the inverse of `response_from_wire`)."""
    return {
        "text": response.text,
        "source": response.source,
        "predicted_reward": response.predicted_reward,
        "latency_s": response.latency_s,
        "query": response.query,
        "extras": dict(response.extras),
        "alternatives": [[t, p] for t, p in response.alternatives],
    }


def response_from_wire(body: Any, where: str = "response") -> PolicyResponse:
    """Parse a `PolicyResponse`; `WireError` naming `where` and the field if malformed."""
    if not isinstance(body, dict):
        raise WireError(f"{where}: expected an object")
    extras = field(body, "extras", dict, where)
    alternatives: list[tuple[str, float | None]] = []
    for i, alt in enumerate(field(body, "alternatives", list, where)):
        if not isinstance(alt, list) or len(alt) != 2:
            raise WireError(f"{where}.alternatives[{i}]: expected [text, reward|null]")
        text = field({"t": alt[0]}, "t", str, f"{where}.alternatives[{i}]")
        reward = field({"r": alt[1]}, "r", (float, type(None)), f"{where}.alternatives[{i}]")
        alternatives.append((text, reward))
    return PolicyResponse(
        text=field(body, "text", str, where),
        source=field(body, "source", str, where),
        predicted_reward=field(body, "predicted_reward", (float, type(None)), where),
        latency_s=field(body, "latency_s", float, where),
        query=field(body, "query", str, where),
        extras={str(k): field(extras, k, float, f"{where}.extras") for k in extras},
        alternatives=tuple(alternatives),
    )


def stats_to_wire(stats: LearnStats) -> dict[str, Any]:
    """`LearnStats` as a JSON object (the inverse of `stats_from_wire`)."""
    return {
        "updated": stats.updated,
        "score": stats.score,
        "kl": stats.kl,
        "beta": stats.beta,
        "loss": stats.loss,
        "buffer_size": stats.buffer_size,
    }


def stats_from_wire(body: Any, where: str = "stats") -> LearnStats:
    """Parse `LearnStats`; `WireError` naming `where` and the field if malformed."""
    if not isinstance(body, dict):
        raise WireError(f"{where}: expected an object")
    return LearnStats(
        updated=field(body, "updated", bool, where),
        score=field(body, "score", float, where),
        kl=field(body, "kl", float, where),
        beta=field(body, "beta", float, where),
        loss=field(body, "loss", float, where),
        buffer_size=field(body, "buffer_size", int, where),
    )


MAX_FEATURES = 4096


def readings_to_wire(readings: Any) -> dict[str, Any]:
    """Per-modality `ModalityReading`s (affect, normalised features, extras) as JSON."""
    return {
        str(m): {
            "affect": affect_to_wire(r.affect),
            "features": [float(x) for x in r.features],
            "extras": {str(k): float(v) for k, v in r.extras.items()},
        }
        for m, r in readings.items()
    }


def readings_from_wire(body: Any, where: str = "readings") -> dict[str, Any]:
    """Parse per-modality readings; `WireError` if malformed or over `MAX_FEATURES` long."""
    import numpy as np

    from pepper_app.affect.modality import ModalityReading

    if not isinstance(body, dict):
        raise WireError(f"{where}: expected an object")
    out: dict[str, Any] = {}
    for modality, raw in body.items():
        at = f"{where}.{modality}"
        if not isinstance(raw, dict):
            raise WireError(f"{at}: expected an object")
        features = field(raw, "features", list, at)
        if len(features) > MAX_FEATURES:
            raise WireError(f"{at}.features: {len(features)} values, at most {MAX_FEATURES}")
        values = [field({"f": f}, "f", float, f"{at}.features") for f in features]
        extras = field(raw, "extras", dict, at)
        out[str(modality)] = ModalityReading(
            affect=affect_from_wire(raw.get("affect"), f"{at}.affect"),
            features=np.asarray(values, dtype=np.float32),
            extras={str(k): field(extras, k, float, f"{at}.extras") for k in extras},
        )
    return out
