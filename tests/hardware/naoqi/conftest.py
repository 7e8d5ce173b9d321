"""Fixtures: a NAOqi emulator on a free loopback port and a backend connected to it."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import replace

import pytest

from hardware.naoqi.config import NaoqiConfig
from hardware.naoqi.robot import NaoqiRobot
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from pepper_app.core.clock import WallClock
from pepper_app.core.events import RobotEvent

# Generous upper bounds for waiting on real sockets and threads; never asserted as speed.
WAIT_S = 10.0


@pytest.fixture
def emulator() -> Iterator[NaoqiEmulator]:
    emu = NaoqiEmulator("tcp://127.0.0.1:0", speed=20.0).start()
    yield emu
    emu.stop()


def fast_config(url: str, **changes: object) -> NaoqiConfig:
    """A config with short heartbeat and backoff so fault tests finish quickly."""
    base = NaoqiConfig(
        url=url,
        connect_timeout_s=2.0,
        call_timeout_s=2.0,
        heartbeat_s=0.1,
        heartbeat_timeout_s=0.5,
        reconnect_initial_s=0.02,
        reconnect_max_s=0.2,
        perception_hz=10.0,
    )
    return replace(base, **changes)  # type: ignore[arg-type]


@pytest.fixture
def make_config() -> Callable[..., NaoqiConfig]:
    return fast_config


@pytest.fixture
def robot(emulator: NaoqiEmulator) -> Iterator[NaoqiRobot]:
    bot = NaoqiRobot(fast_config(emulator.url), WallClock())
    bot.connect()
    yield bot
    bot.disconnect()


class EventLog:
    """Everything a robot emitted, polled on demand, with waiting helpers."""

    def __init__(self, robot: NaoqiRobot) -> None:
        self.robot = robot
        self.events: list[RobotEvent] = []

    def poll(self) -> list[RobotEvent]:
        self.events += self.robot.poll_events()
        return self.events

    def of(self, cls: type) -> list[RobotEvent]:
        return [e for e in self.poll() if isinstance(e, cls)]

    def wait_for(self, predicate: Callable[[], bool], what: str) -> None:
        deadline = time.monotonic() + WAIT_S
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"timed out waiting for {what}; last events: {self.events[-8:]}"
                )
            self.poll()
            time.sleep(0.01)

    def wait_event(self, cls: type, count: int = 1) -> list[RobotEvent]:
        self.wait_for(lambda: len(self.of(cls)) >= count, f"{count} x {cls.__name__}")
        return self.of(cls)


@pytest.fixture
def log(robot: NaoqiRobot) -> EventLog:
    return EventLog(robot)


@pytest.fixture
def event_log() -> Callable[[NaoqiRobot], EventLog]:
    """Build an EventLog for a robot a test made itself."""
    return EventLog
