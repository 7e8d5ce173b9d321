"""Faults injected by the emulator: the backend notices, waits safely and carries on."""

from __future__ import annotations

from typing import Any

import pytest

from hardware.errors import RobotNotConnected
from hardware.naoqi.robot import NaoqiRobot
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from pepper_app.core.events import ConnectionChanged, Heard, SpeechDone


def _changes(log: Any) -> list[bool]:
    return [e.connected for e in log.of(ConnectionChanged)]


def test_kill_and_return_on_the_same_port_reconnects_and_continues(
    emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any
) -> None:
    robot.listen(["yes", "no"])
    emulator.person_arrives(1)
    emulator.kill()
    log.wait_for(lambda: _changes(log)[-1] is False, "the loss to be noticed")
    assert not robot.is_connected
    with pytest.raises(RobotNotConnected):
        robot.say("nobody hears this")

    emulator.restart()
    log.wait_for(lambda: _changes(log)[-1] is True, "the reconnection")
    assert robot.is_connected
    assert robot.connection.reconnects == 1
    # The session continues: listening and ALMemory subscriptions were re-established.
    assert "PepperApp" in emulator.asr_subscribers
    emulator.person_says("yes")
    assert log.wait_event(Heard)[0].text == "yes"
    robot.say("welcome back")
    assert log.wait_event(SpeechDone)[-1].text == "welcome back"


def test_speech_cut_by_a_kill_ends_as_interrupted(
    emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any
) -> None:
    robot.say(" ".join(["word"] * 500))
    log.wait_for(lambda: emulator.speaking, "speech to start")
    emulator.kill()
    done = log.wait_event(SpeechDone)[0]
    assert done.interrupted and not robot.is_speaking()


def test_a_hang_is_detected_by_the_heartbeat(
    emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any
) -> None:
    emulator.hang()
    log.wait_for(lambda: False in _changes(log), "the hang to be detected")
    lost = [e for e in log.of(ConnectionChanged) if not e.connected][-1]
    assert "stopped answering" in lost.reason
    emulator.resume()
    log.wait_for(lambda: robot.is_connected, "the reconnection after resume")
    robot.say("I am back")
    log.wait_event(SpeechDone)


def test_a_slow_robot_is_still_served(emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any) -> None:
    emulator.slow(0.05)
    robot.set_leds("FaceLeds", (0.2, 0.2, 0.2))
    robot.say("slowly")
    log.wait_event(SpeechDone)
    assert robot.is_connected


def test_periodic_drops_are_survived(emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any) -> None:
    robot.listen(["yes"])
    emulator.drop_every(0.3, down_s=0.1)
    log.wait_for(lambda: robot.connection.reconnects >= 2, "two reconnections")
    emulator.stop_dropping()
    if not emulator.running:
        emulator.restart()
    log.wait_for(lambda: robot.is_connected, "a final reconnection")
    log.wait_for(lambda: "PepperApp" in emulator.asr_subscribers, "listening re-established")
    emulator.person_says("yes")
    log.wait_event(Heard)
