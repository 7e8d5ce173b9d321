"""NAOqi backend costs, measured side by side on one emulator (real libqi, loopback).

  python benchmarks/bench_naoqi.py [--calls 2000] [--kills 10] [--events 200]

1. call round trip: `Connection.call` (async + timeout + error mapping) against a
   raw synchronous qi proxy call, interleaved on the same service (target ratio <= 1.2);
2. reconnect: time from the emulator's return on the same port, after a kill, to
   the backend being connected again (target < 1 s);
3. event latency: ALMemory event raised in the emulator -> visible in
   `NaoqiRobot.poll_events()`, and further through the zenoh bus to `Bus.drain()`
   (the runtime's path to the blackboard);
4. emulator start: cost of the pytest fixture (target well under 100 ms).
The last line is a one-line JSON summary.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from tqdm import tqdm  # type: ignore[import-untyped]

from hardware.naoqi.config import NaoqiConfig
from hardware.naoqi.robot import NaoqiRobot
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from pepper_app.core.clock import WallClock
from pepper_app.core.events import TabletInput
from pepper_app.transport.bus import Bus, BusConfig


def _ms(values: list[float]) -> float:
    return statistics.median(values) * 1000.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--kills", type=int, default=10)
    parser.add_argument("--events", type=int, default=200)
    args = parser.parse_args()

    starts: list[float] = []
    for _ in range(10):
        t0 = time.perf_counter()
        emu = NaoqiEmulator().start()
        starts.append(time.perf_counter() - t0)
        emu.stop()

    emulator = NaoqiEmulator().start()
    config = NaoqiConfig(url=emulator.url, heartbeat_s=0.5, reconnect_max_s=0.2)
    robot = NaoqiRobot(config, WallClock())
    robot.connect()
    emulator.insert_data("Bench/Key", 1)
    raw = robot.connection.session.service("ALMemory")

    backend_s: list[float] = []
    raw_s: list[float] = []
    for _ in tqdm(range(args.calls), desc="round trips", leave=False):
        t0 = time.perf_counter()
        raw.getData("Bench/Key")
        t1 = time.perf_counter()
        robot.connection.call("ALMemory", "getData", "Bench/Key")
        t2 = time.perf_counter()
        raw_s.append(t1 - t0)
        backend_s.append(t2 - t1)
    ratio = _ms(backend_s) / _ms(raw_s)

    reconnect_s: list[float] = []
    for _ in tqdm(range(args.kills), desc="kills", leave=False):
        emulator.kill()
        while robot.is_connected:
            time.sleep(0.001)
        time.sleep(0.3)
        emulator.restart()
        t0 = time.perf_counter()
        while not robot.is_connected:
            time.sleep(0.001)
        reconnect_s.append(time.perf_counter() - t0)
    robot.poll_events()

    latency_s: list[float] = []
    for i in tqdm(range(args.events), desc="events", leave=False):
        t0 = time.perf_counter()
        emulator.raise_event("PepperApp/TabletInput", ["bench", str(i)])
        seen = False
        while not seen:
            seen = any(isinstance(e, TabletInput) for e in robot.poll_events())
        latency_s.append(time.perf_counter() - t0)

    bus_s: list[float] = []
    with Bus(BusConfig(), robot.robot_id) as bus:
        for i in tqdm(range(args.events), desc="events via bus", leave=False):
            t0 = time.perf_counter()
            emulator.raise_event("PepperApp/TabletInput", ["bench", str(i)])
            seen = False
            while not seen:
                for event in robot.poll_events():
                    bus.publish(event)
                seen = any(isinstance(e, TabletInput) for e in bus.drain())
            bus_s.append(time.perf_counter() - t0)

    robot.disconnect()
    emulator.stop()

    rows = [
        ("raw qi call (ms, median)", _ms(raw_s), ""),
        ("backend call (ms, median)", _ms(backend_s), f"ratio {ratio:.2f} (target <= 1.2)"),
        (
            "reconnect after return (ms, median)",
            _ms(reconnect_s),
            f"max {max(reconnect_s) * 1000:.0f} ms (target < 1000)",
        ),
        (
            "event -> poll_events (ms, median)",
            _ms(latency_s),
            f"p95 {sorted(latency_s)[int(0.95 * len(latency_s))] * 1000:.2f} ms",
        ),
        ("event -> poll -> bus -> drain (ms, median)", _ms(bus_s), "the runtime's tick path"),
        ("emulator start (ms, median)", _ms(starts), f"max {max(starts) * 1000:.0f} ms"),
    ]
    for name, value, note in rows:
        print(f"{name:<44} {value:9.3f}   {note}")
    print(
        json.dumps(
            {
                "bench": "naoqi",
                "raw_call_ms": round(_ms(raw_s), 4),
                "backend_call_ms": round(_ms(backend_s), 4),
                "call_ratio": round(ratio, 3),
                "reconnect_ms_median": round(_ms(reconnect_s), 2),
                "reconnect_ms_max": round(max(reconnect_s) * 1000, 2),
                "event_latency_ms_median": round(_ms(latency_s), 3),
                "event_via_bus_ms_median": round(_ms(bus_s), 3),
                "emulator_start_ms_median": round(_ms(starts), 2),
            }
        )
    )


if __name__ == "__main__":
    main()
