"""Clocks: listeners hear all the time that passes, the work between sleeps included."""

from __future__ import annotations

import time

import pytest

from pepper_app.core.clock import VirtualClock, WallClock


def test_a_wall_clock_tells_listeners_the_work_between_sleeps_too() -> None:
    clock = WallClock()
    time.sleep(0.1)  # set-up before the simulator registers: not its time
    heard: list[float] = []
    clock.on_advance(heard.append)
    started = clock.now()
    for _ in range(5):
        time.sleep(0.03)  # a tick's work
        clock.sleep(0.01)  # what is left of its period
    assert sum(heard) == pytest.approx(clock.now() - started, abs=0.02)
    assert all(step >= 0.04 - 1e-3 for step in heard)


def test_a_virtual_clock_moves_only_when_slept_on() -> None:
    clock = VirtualClock(start=2.0)
    heard: list[float] = []
    clock.on_advance(heard.append)
    time.sleep(0.01)
    clock.sleep(0.5)
    clock.sleep(0.25)
    assert clock.now() == 2.75 and heard == [0.5, 0.25]
    with pytest.raises(ValueError, match="negative"):
        clock.sleep(-1.0)
