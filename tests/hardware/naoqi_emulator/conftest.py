"""Fixtures: a NAOqi emulator on a free loopback port."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from hardware.naoqi_emulator.emulator import NaoqiEmulator


@pytest.fixture
def emulator() -> Iterator[NaoqiEmulator]:
    emu = NaoqiEmulator("tcp://127.0.0.1:0", speed=20.0).start()
    yield emu
    emu.stop()
