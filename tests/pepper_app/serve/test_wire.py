"""The wire format of model-server requests: round trips, and nothing malformed gets through."""

from __future__ import annotations

import contextlib
import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pepper_app.core.affect_types import Affect, FusedAffect
from pepper_app.core.dialogue import DialogueTurn, LearnStats, PolicyContext, PolicyResponse
from pepper_app.remote import wire


def _context() -> PolicyContext:
    text = Affect((0.1, 0.5, 0.1, 0.1, 0.1, 0.05, 0.05), 0.4, 0.2, 0.7, "text")
    return PolicyContext(
        user_id="P07",
        topic="travel",
        user_text="I just got back from Lisbon!",
        history=(DialogueTurn("robot", "Hello."), DialogueTurn("user", "Hi ✓")),
        affect=FusedAffect(fused=text, per_modality={"text": text}),
        turn_index=3,
    )


def test_context_response_and_stats_round_trip() -> None:
    ctx = _context()
    assert wire.context_from_wire(wire.decode(wire.encode(wire.context_to_wire(ctx)))) == ctx
    response = PolicyResponse(
        "Lovely!", "gpt", 0.25, 0.01, "Robot: ...", {"candidates": 4.0}, (("Nice.", None),)
    )
    body = wire.decode(wire.encode(wire.response_to_wire(response)))
    assert wire.response_from_wire(body) == response
    stats = LearnStats(True, 0.5, 0.01, 0.1, 0.2, 8)
    assert wire.stats_from_wire(wire.decode(wire.encode(wire.stats_to_wire(stats)))) == stats


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "too short"),
        (b"XX\x01{}", "expected b'PQ'"),
        (b"PQ\x02{}", "wire version 2"),
        (b"PQ\x01[1]", "expected an object"),
        (b"PQ\x01{bad", "not UTF-8 JSON"),
        (b"PQ\x01\xff\xfe", "not UTF-8 JSON"),
        (b'PQ\x01{"a": NaN}', "not UTF-8 JSON"),
    ],
)
def test_malformed_payloads_raise_wire_errors(data: bytes, message: str) -> None:
    with pytest.raises(wire.WireError, match=message):
        wire.decode(data)


def test_the_size_bound_is_checked_first() -> None:
    big = wire.encode({"x": "a" * 2000})
    with pytest.raises(wire.TooLarge, match="over the bound of 1000"):
        wire.decode(big, max_bytes=1000)
    assert wire.decode(big, max_bytes=len(big)) == {"x": "a" * 2000}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"user_id": ""}, "non-empty"),
        ({"user_id": 7}, "user_id = 7: expected str"),
        ({"turn_index": True}, "expected int"),
        ({"history": [["robot", "hi", "extra"]]}, "history\\[0\\]"),
        ({"history": [["alien", "hi"]]}, "history\\[0\\]"),
        ({"affect": {"fused": {"probs": [1.0]}, "per_modality": {}}}, "probs: 1 values"),
    ],
)
def test_bad_context_fields_are_named(change: dict[str, object], message: str) -> None:
    body = {**wire.context_to_wire(_context()), **change}
    with pytest.raises(wire.WireError, match=message):
        wire.context_from_wire(body)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_any_bytes_either_decode_or_raise_a_wire_error(data: bytes) -> None:
    for payload in (data, b"PQ\x01" + data):
        try:
            body = wire.decode(payload)
        except wire.WireError:
            continue
        with contextlib.suppress(wire.WireError):
            wire.context_from_wire(body.get("context"))


@settings(max_examples=100, deadline=None)
@given(
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.text(),
        lambda c: st.lists(c) | st.dictionaries(st.text(), c),
        max_leaves=20,
    )
)
def test_any_json_context_is_a_context_or_a_wire_error(value: object) -> None:
    payload = wire.MAGIC + bytes([wire.WIRE_VERSION]) + json.dumps({"context": value}).encode()
    with contextlib.suppress(wire.WireError):
        wire.context_from_wire(wire.decode(payload)["context"])


def test_modality_readings_round_trip_and_bad_features_are_refused() -> None:
    import numpy as np

    from pepper_app.affect.modality import ModalityReading

    face = Affect((0.2, 0.4, 0.1, 0.1, 0.1, 0.05, 0.05), 0.3, 0.1, 0.6, "face")
    readings = {
        "face": ModalityReading(face, np.array([0.5, -1.25], dtype=np.float32), {"frames": 12.0})
    }
    back = wire.readings_from_wire(wire.decode(wire.encode(wire.readings_to_wire(readings))))
    assert back["face"].affect == face and back["face"].extras == {"frames": 12.0}
    assert back["face"].features.tolist() == [0.5, -1.25]
    raw = wire.readings_to_wire(readings)
    raw["face"]["features"] = ["x"]
    with pytest.raises(wire.WireError, match="features"):
        wire.readings_from_wire(raw)
    raw["face"]["features"] = [0.0] * (wire.MAX_FEATURES + 1)
    with pytest.raises(wire.WireError, match="at most"):
        wire.readings_from_wire(raw)
