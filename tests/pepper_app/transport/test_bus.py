"""The zenoh bus: real sessions on loopback, typed topics, bad payloads dropped."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
import time
from collections.abc import Callable, Iterator

import pytest
import zenoh

from pepper_app.core.affect_types import Affect
from pepper_app.core.errors import ConfigError
from pepper_app.core.events import Heard, PersonArrived, PersonLeft, RobotAffect, SpeechDone
from pepper_app.core.observations import FaceObservation
from pepper_app.core.tables import from_table
from pepper_app.transport.bus import Bus, BusConfig, BusError, event_key
from pepper_app.transport.codec import CodecError, encode


def wait_until(predicate: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    """Poll for an asynchronous condition (a liveness guard, not a speed assertion)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


@pytest.fixture
def bus() -> Iterator[Bus]:
    with Bus(BusConfig(), "pepper1") as b:
        yield b


def _peer_config(connect: tuple[str, ...]) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("peer"))
    config.insert_json5("listen/endpoints", json.dumps([]))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def test_endpoint_is_loopback_with_a_resolved_port(bus: Bus) -> None:
    (endpoint,) = bus.endpoints()
    assert endpoint.startswith("tcp/127.0.0.1:")
    assert int(endpoint.rsplit(":", 1)[1]) > 0


def test_zenoh_config_is_explicit_and_loopback() -> None:
    config = BusConfig().to_zenoh()
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(config.get_json("connect/endpoints")) == []
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("mode")) == "peer"
    assert json.loads(config.get_json("adminspace/permissions")) == {"read": True, "write": False}


def test_same_bus_delivery_is_immediate_ordered_and_single(bus: Bus) -> None:
    events = [Heard(2.0, "hello", 0.9, "p1"), PersonArrived(1.0, "p1", 1.5), PersonLeft(3.0, "p1")]
    for event in events:
        bus.publish(event)
    assert bus.drain() == events
    # zenoh's own loop-back is off: nothing comes back a second time.
    assert bus.drain(min_events=1, timeout_s=0.3) == []
    assert bus.dropped == 0


def test_two_sessions_exchange_events_both_ways(bus: Bus) -> None:
    with Bus(BusConfig(listen=(), connect=bus.endpoints()), "pepper1") as other:
        assert other.wait_for_peers() and bus.wait_for_peers()
        assert other.live_peers() == (bus.zid,)
        affect = Affect((0.0, 0.9, 0.1, 0.0, 0.0, 0.0, 0.0), 0.8, 0.5, 0.7, "pepper")
        other.publish(RobotAffect(1.0, "p1", affect))
        bus.publish(SpeechDone(2.0, "Nice to meet you."))
        got_first = bus.drain(min_events=2, timeout_s=10.0)
        got_other = other.drain(min_events=2, timeout_s=10.0)
        assert bus.drain(min_events=1, timeout_s=0.3) == []
    expected = [RobotAffect(1.0, "p1", affect), SpeechDone(2.0, "Nice to meet you.")]
    # Each side gets both, once; the remote one may arrive before or after the local one.
    assert sorted(got_first, key=lambda e: e.t) == expected
    assert sorted(got_other, key=lambda e: e.t) == expected


def test_other_robot_ids_are_not_received(bus: Bus) -> None:
    with Bus(BusConfig(listen=(), connect=bus.endpoints()), "pepper2") as other:
        assert wait_until(lambda: len(other.peers()) == 1)
        assert not other.wait_for_peers(timeout_s=0.3)
        other.publish(PersonLeft(1.0, "x"))
        bus.publish(PersonLeft(2.0, "y"))
        assert other.drain(min_events=1, timeout_s=10.0) == [PersonLeft(1.0, "x")]
        assert bus.drain(min_events=1, timeout_s=10.0) == [PersonLeft(2.0, "y")]


def test_a_second_process_joins_through_the_endpoint(bus: Bus) -> None:
    script = (
        "import sys, time\n"
        "from pepper_app.core.events import Heard\n"
        "from pepper_app.transport.bus import Bus, BusConfig\n"
        "with Bus(BusConfig(listen=(), connect=(sys.argv[1],)), 'pepper1') as b:\n"
        "    assert b.wait_for_peers(timeout_s=30.0)\n"
        "    for i in range(3):\n"
        "        b.publish(Heard(float(i), f'line {i}', 1.0))\n"
        "    b.drain(min_events=3, timeout_s=10.0)\n"
        "    time.sleep(0.2)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script, bus.endpoints()[0]],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    got = bus.drain(min_events=3, timeout_s=10.0)
    assert [e.text for e in got if isinstance(e, Heard)] == ["line 0", "line 1", "line 2"]


def test_malformed_payloads_are_dropped_counted_and_delivery_goes_on(
    bus: Bus, caplog: pytest.LogCaptureFixture
) -> None:
    good = [FaceObservation(float(i), "p1", 0.1, 0.05, 0.4, 0.5, 0.28) for i in range(3)]
    heard = encode(Heard(1.0, "hello", 1.0))
    bad: list[tuple[str, bytes]] = [
        ("Heard", b"\x00\xffnot an event"),
        ("Heard", b'{"v": 1, "type": "Heard"}'),
        ("Heard", heard[:2] + b"\x63" + heard[3:]),
        ("Heard", b"PP\x01\x06Gossip" + heard[10:]),
        ("Heard", heard[:-3]),
        ("Heard", heard[:11] + b"\x00" + heard[12:]),
        ("PersonLeft", heard),
        ("Gossip", heard),
    ]
    caplog.set_level(logging.WARNING, logger="pepper_app.transport.bus")
    with zenoh.open(_peer_config(bus.endpoints())) as raw:
        keys = {event_type for event_type, _ in bad} | {"FaceObservation"}
        publishers = {k: raw.declare_publisher(event_key("pepper1", k)) for k in keys}
        assert wait_until(lambda: all(p.matching_status for p in publishers.values()))
        for event_type, payload in bad:
            publishers[event_type].put(payload)
        for event in good:
            publishers["FaceObservation"].put(encode(event))
        got = bus.drain(min_events=len(good), timeout_s=10.0)
        assert wait_until(lambda: bus.dropped == len(bad))
    assert got == good
    assert bus.dropped == len(bad)
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == len(bad)
    assert any("expected b'PP'" in m for m in messages)
    assert any("codec version 99: expected 1" in m for m in messages)
    assert any("payload type 'Gossip'" in m for m in messages)
    assert any("payload truncated" in m for m in messages)
    assert any("the sender's event class differs" in m for m in messages)
    assert any("on the key of 'PersonLeft'" in m for m in messages)
    assert any("unknown event topic 'Gossip'" in m for m in messages)


def test_publish_rejects_non_events_and_closed_bus() -> None:
    b = Bus(BusConfig(), "pepper1")
    with pytest.raises(CodecError):
        b.publish("hello")  # type: ignore[arg-type]
    b.close()
    b.close()
    with pytest.raises(BusError, match="closed"):
        b.publish(PersonLeft(1.0, "p"))


def test_config_from_toml_table_and_bad_values() -> None:
    config = from_table(
        BusConfig, {"listen": ["tcp/127.0.0.1:7447"], "connect": [], "mode": "peer"}, "[bus]"
    )
    assert config.listen == ("tcp/127.0.0.1:7447",)
    with pytest.raises(ConfigError, match=r"listen\[0\].*'127.0.0.1:7447'.*PROTOCOL/ADDRESS"):
        from_table(BusConfig, {"listen": ["127.0.0.1:7447"]}, "[bus]")
    with pytest.raises(ConfigError, match="client mode"):
        from_table(BusConfig, {"mode": "client"}, "[bus]")
    with pytest.raises(ConfigError, match="one of 'peer', 'client'"):
        from_table(BusConfig, {"mode": "router"}, "[bus]")


def test_bad_robot_id_and_unbindable_endpoint() -> None:
    with pytest.raises(ConfigError, match="robot_id"):
        Bus(BusConfig(), "a/b")
    with Bus(BusConfig(), "pepper1") as first:
        taken = first.endpoints()[0]
        with pytest.raises(BusError, match="cannot open the zenoh session"):
            Bus(BusConfig(listen=(taken,)), "pepper1")
