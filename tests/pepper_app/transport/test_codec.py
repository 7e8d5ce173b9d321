"""The bus codec: every event type round-trips; anything malformed is a CodecError."""

from __future__ import annotations

import math
import struct
import zlib

import pytest

from pepper_app.core.affect_types import Affect
from pepper_app.core.events import (
    EVENT_TYPES,
    ConnectionChanged,
    Heard,
    HeardPartial,
    InputFault,
    PerceptionChanged,
    PersonArrived,
    PersonLeft,
    RobotAffect,
    SamRating,
    SpeechDone,
    TabletInput,
)
from pepper_app.core.observations import BodyObservation, FaceObservation, VoiceObservation
from pepper_app.transport.codec import CODEC_VERSION, CodecError, decode, encode

SAMPLES = {
    "PersonArrived": PersonArrived(1.5, "p1", 2.25),
    "PersonLeft": PersonLeft(3.0, "p1"),
    "Heard": Heard(4.0, "I love football, ça va ✓", 0.875, person_id="p1", engine="whisper"),
    "HeardPartial": HeardPartial(4.5, "i love foot", person_id="p1"),
    "SpeechDone": SpeechDone(5.0, "Hello there.", interrupted=True),
    "TabletInput": TabletInput(6.0, "sam_valence", "7"),
    "SamRating": SamRating(7.0, "p1", 8, 3),
    "RobotAffect": RobotAffect(
        8.0, "p1", Affect((0.1, 0.5, 0.1, 0.1, 0.1, 0.05, 0.05), 0.4, 0.3, 0.6, "pepper")
    ),
    "ConnectionChanged": ConnectionChanged(9.0, False, reason="socket closed"),
    "PerceptionChanged": PerceptionChanged(9.5, True, reason="the robot reports people again"),
    "InputFault": InputFault(
        9.75, "ALAudioDevice", "malformed audio frames", detail="2 channels of 160 samples"
    ),
    "FaceObservation": FaceObservation(10.0, "p1", 0.12, 0.05, 0.41, 0.5, 0.28, 0.9),
    "BodyObservation": BodyObservation(11.0, "p1", 0.3, 0.7, -0.2),
    "VoiceObservation": VoiceObservation(12.0, "p1", 180.0, 25.0, -20.0, 4.5, 1.2, 0.8),
}


def _payload(name: str, schema_text: str, body: bytes, version: int = CODEC_VERSION) -> bytes:
    """Bytes as a sender with its own idea of the class `schema_text` would write them."""
    raw = name.encode("ascii")
    header = b"PP" + bytes([version, len(raw)]) + raw
    return header + struct.pack("<I", zlib.crc32(schema_text.encode())) + body


def _string(text: bytes) -> bytes:
    return struct.pack("<I", len(text)) + text


PERSON_LEFT = "PersonLeft(t:float,person_id:str)"
AFFECT = "Affect(probs:tuple[float,...],valence:float,arousal:float,confidence:float,source:str)"
ROBOT_AFFECT = f"RobotAffect(t:float,person_id:str,affect:{AFFECT})"


def test_samples_cover_every_event_type() -> None:
    assert set(SAMPLES) == set(EVENT_TYPES)


@pytest.mark.parametrize("name", sorted(EVENT_TYPES))
def test_round_trip_every_event_type(name: str) -> None:
    event = SAMPLES[name]
    back = decode(encode(event))
    assert back == event
    assert type(back) is type(event)


def test_nested_affect_is_rebuilt_with_tuple_probs() -> None:
    back = decode(encode(SAMPLES["RobotAffect"]))
    assert isinstance(back, RobotAffect)
    assert isinstance(back.affect, Affect)
    assert isinstance(back.affect.probs, tuple)
    assert back.affect.emotion == "joy"


def test_nan_observation_survives() -> None:
    event = FaceObservation(1.0, "p", math.nan, 0.0, 0.4, 0.5, 0.3)
    back = decode(encode(event))
    assert isinstance(back, FaceObservation)
    assert math.isnan(back.lip_corner)


def test_header_names_version_type_and_schema() -> None:
    data = encode(PersonLeft(3.0, "p1"))
    assert data[:2] == b"PP"
    assert data[2] == CODEC_VERSION
    assert data[4 : 4 + data[3]] == b"PersonLeft"
    assert data == _payload("PersonLeft", PERSON_LEFT, struct.pack("<d", 3.0) + _string(b"p1"))


def test_ints_stay_ints_and_floats_stay_floats() -> None:
    back = decode(encode(SamRating(7, "p1", 8, 3)))
    assert isinstance(back, SamRating)
    assert type(back.t) is float and type(back.valence) is int


def test_encode_rejects_non_events_and_bad_values() -> None:
    with pytest.raises(CodecError, match="cannot encode dict"):
        encode({"t": 1.0})  # type: ignore[arg-type]
    with pytest.raises(CodecError, match=r"cannot encode SamRating\.valence\.\.arousal"):
        encode(SamRating(1.0, "p", 2.5, 3))  # type: ignore[arg-type]
    with pytest.raises(CodecError, match=r"cannot encode Heard\.text = 7: expected a string"):
        encode(Heard(1.0, 7, 1.0))  # type: ignore[arg-type]


_GOOD_LEFT = encode(PersonLeft(1.0, "p1"))
_SPEECH = encode(SpeechDone(1.0, "hi", interrupted=True))


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "too short for a header"),
        (b"\xff\xfe garbage bytes", r"starts with b'\\xff\\xfe': expected b'PP'"),
        (b'{"v": 1, "type": "Heard"}', "expected b'PP'"),
        (_payload("PersonLeft", PERSON_LEFT, b"", version=2), "codec version 2: expected 1"),
        (_payload("Teleported", "Teleported(t:float)", b""), "type 'Teleported': expected one of"),
        (
            _payload("PersonLeft", "PersonLeft(t:float,person_id:int)", struct.pack("<dq", 1, 2)),
            r"PersonLeft has schema 0x[0-9a-f]{8}, expected .*person_id:str\)",
        ),
        (
            _payload("PersonLeft", "PersonLeft(t:float)", struct.pack("<d", 1.0)),
            "the sender's event class differs",
        ),
        (_GOOD_LEFT[:-1], r"PersonLeft\.person_id: payload truncated"),
        (_GOOD_LEFT[:20], r"PersonLeft\.t: payload truncated"),
        (_GOOD_LEFT + b"\x00", "1 trailing bytes"),
        (_SPEECH[:-1] + b"\x07", r"SpeechDone\.interrupted = byte 7: expected a bool"),
        (
            _payload("PersonLeft", PERSON_LEFT, struct.pack("<d", 1.0) + _string(b"\xc3\x28")),
            r"PersonLeft\.person_id: not UTF-8",
        ),
        (
            _payload(
                "RobotAffect",
                ROBOT_AFFECT,
                struct.pack("<d", 1.0)
                + _string(b"p")
                + struct.pack("<I2d3d", 2, 0.5, 0.5, 0.0, 0.0, 1.0)
                + _string(b"pepper"),
            ),
            r"invalid Affect: Affect\.probs needs 7 values, got 2",
        ),
        (
            _payload(
                "RobotAffect",
                ROBOT_AFFECT,
                struct.pack("<d", 1.0) + _string(b"p") + struct.pack("<I", 1000),
            ),
            r"Affect\.probs: payload truncated",
        ),
    ],
)
def test_malformed_payloads_raise_specific_errors(data: bytes, message: str) -> None:
    with pytest.raises(CodecError, match=message):
        decode(data)
