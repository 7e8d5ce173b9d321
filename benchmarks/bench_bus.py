"""Bus round trip through `pepper_app.transport.bus.Bus` + codec vs raw zenoh, side by side.

A round trip is: the producer publishes one FaceObservation (the most frequent
event) and the consumer thread holds it in its hands. Raw zenoh puts the very
bytes the codec produces and wakes the consumer from its subscriber callback;
the bus encodes, puts, decodes in the callback, queues and wakes `drain()`.
Both run on identical loopback configs, interleaved in blocks so machine noise
hits both alike. Two layouts:
  remote  two sessions over loopback TCP (a perception process feeding the
          runtime): the codec's full cost on the wire. This is the headline
          `ratio` (target <= 1.3).
  local   one session, the runtime's own path (the backend publishes, the tick
          thread drains). The bus hands its own events over in-process, so
          it beats raw zenoh's session-local loop-back; reported as
          `ratio_local`.

    python benchmarks/bench_bus.py [--iterations N]

Prints one line per measurement, then a one-line JSON summary last.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from collections.abc import Callable

import zenoh

from pepper_app.core.events import RobotEvent
from pepper_app.core.observations import FaceObservation
from pepper_app.transport.bus import Bus, BusConfig, event_key
from pepper_app.transport.codec import decode, encode

TARGET_RATIO = 1.3
ROBOT_ID = "bench"
_BLOCK = 100


def _event(i: int) -> FaceObservation:
    return FaceObservation(float(i), "p1", 0.1, 0.05, 0.41, 0.5, 0.28, 0.9)


class _RawPair:
    """A raw zenoh producer/consumer: put bytes, the callback wakes the consumer."""

    def __init__(self, producer: zenoh.Session, consumer: zenoh.Session) -> None:
        self._key = event_key(ROBOT_ID, "FaceObservation")
        self._publisher = producer.declare_publisher(self._key)
        self._arrived = threading.Event()
        self._subscriber = consumer.declare_subscriber(self._key, self._on_sample)
        deadline = time.monotonic() + 10.0
        while producer is not consumer and not self._publisher.matching_status:
            if time.monotonic() > deadline:
                raise RuntimeError("raw zenoh sessions did not connect on loopback")
            time.sleep(0.01)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        sample.payload.to_bytes()
        self._arrived.set()

    def round_trip(self, payload: bytes) -> int:
        start = time.perf_counter_ns()
        self._publisher.put(payload)
        self._arrived.wait(5.0)
        elapsed = time.perf_counter_ns() - start
        self._arrived.clear()
        return elapsed

    def close(self) -> None:
        self._subscriber.undeclare()
        self._publisher.undeclare()


def _bus_round_trip(producer: Bus, consumer: Bus, event: RobotEvent) -> int:
    start = time.perf_counter_ns()
    producer.publish(event)
    got = consumer.drain(min_events=1, timeout_s=5.0)
    elapsed = time.perf_counter_ns() - start
    if not got:
        raise RuntimeError("bus round trip timed out")
    return elapsed


def _interleaved(
    raw: Callable[[int], int], bus: Callable[[int], int], iterations: int
) -> tuple[list[int], list[int]]:
    """Blocks of each side in turn, the order flipped every block pair."""
    raw_ns: list[int] = []
    bus_ns: list[int] = []
    sides = [(raw_ns, raw), (bus_ns, bus)]
    for block in range(max(1, iterations // _BLOCK)):
        for samples, fn in sides if block % 2 == 0 else sides[::-1]:
            samples.extend(fn(i) for i in range(_BLOCK))
    return raw_ns, bus_ns


def _local(iterations: int, payload: bytes) -> tuple[list[int], list[int]]:
    with Bus(BusConfig(), ROBOT_ID) as bus, zenoh.open(BusConfig().to_zenoh()) as session:
        raw = _RawPair(session, session)

        def bus_trip(i: int) -> int:
            return _bus_round_trip(bus, bus, _event(i))

        _interleaved(lambda i: raw.round_trip(payload), bus_trip, _BLOCK * 2)  # warm-up
        result = _interleaved(lambda i: raw.round_trip(payload), bus_trip, iterations)
        raw.close()
    return result


def _remote(iterations: int, payload: bytes) -> tuple[list[int], list[int]]:
    with Bus(BusConfig(), ROBOT_ID) as consumer:
        remote = BusConfig(listen=(), connect=consumer.endpoints())
        with Bus(remote, ROBOT_ID) as producer:
            if not producer.wait_for_peers(timeout_s=10.0):
                raise RuntimeError("the two buses did not connect on loopback")
            with (
                zenoh.open(BusConfig().to_zenoh()) as raw_consumer,
                zenoh.open(
                    BusConfig(listen=(), connect=_raw_endpoint(raw_consumer)).to_zenoh()
                ) as raw_producer,
            ):
                raw = _RawPair(raw_producer, raw_consumer)

                def bus_trip(i: int) -> int:
                    elapsed = _bus_round_trip(producer, consumer, _event(i))
                    producer.drain()
                    return elapsed

                _interleaved(lambda i: raw.round_trip(payload), bus_trip, _BLOCK * 2)  # warm-up
                result = _interleaved(lambda i: raw.round_trip(payload), bus_trip, iterations)
                raw.close()
    return result


def _raw_endpoint(session: zenoh.Session) -> tuple[str, ...]:
    """The raw consumer's bound endpoint, from the admin space as `Bus.endpoints` does."""
    zid = str(session.info.zid())
    for reply in session.get(f"@/{zid}/peer"):
        if reply.ok is not None:
            return tuple(json.loads(reply.ok.payload.to_bytes())["locators"])
    raise RuntimeError("cannot read the raw session's endpoint")


def _codec_us(n: int = 5000) -> float:
    event = _event(0)
    start = time.perf_counter_ns()
    for _ in range(n):
        decode(encode(event))
    return (time.perf_counter_ns() - start) / n / 1000


def run(iterations: int = 2000) -> dict[str, float | int | bool]:
    """Measure both layouts; medians in microseconds and bus/raw ratios."""
    payload = encode(_event(0))
    summary: dict[str, float | int | bool] = {
        "iterations": iterations,
        "payload_bytes": len(payload),
    }
    for name, measure in (("local", _local), ("remote", _remote)):
        raw_ns, bus_ns = measure(iterations, payload)
        raw_us = statistics.median(raw_ns) / 1000
        bus_us = statistics.median(bus_ns) / 1000
        summary[f"raw_{name}_us"] = round(raw_us, 1)
        summary[f"bus_{name}_us"] = round(bus_us, 1)
        summary[f"ratio_{name}"] = round(bus_us / raw_us, 3)
    summary["codec_round_trip_us"] = round(_codec_us(), 2)
    summary["ratio"] = summary["ratio_remote"]
    summary["target_ratio"] = TARGET_RATIO
    summary["met"] = bool(summary["ratio"] <= TARGET_RATIO)
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=2000, help="round trips per side")
    args = parser.parse_args(argv)
    if args.iterations < 1:
        parser.error(f"--iterations must be >= 1, got {args.iterations}")
    summary = run(args.iterations)
    for name in ("remote", "local"):
        print(
            f"{name:6s} raw zenoh {summary[f'raw_{name}_us']:8.1f} us   "
            f"bus+codec {summary[f'bus_{name}_us']:8.1f} us   "
            f"ratio {summary[f'ratio_{name}']:.3f} (target <= {TARGET_RATIO})"
        )
    print(f"codec encode+decode {summary['codec_round_trip_us']:.2f} us")
    print(json.dumps(summary, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
