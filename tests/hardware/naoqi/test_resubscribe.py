"""Remote audio after a hang, a busy robot and a late answer: re-subscribed, never a robot error.

A robot that hangs keeps the subscription made over the session the backend then
gives up; calls in flight when the heartbeat gives up fail as their session
closes. The backend must take both as a lost link, unsubscribe its stale name
and stream again once the robot answers.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest

from hardware.errors import RobotError, RobotNotConnected
from hardware.naoqi.audio import SERVICE_NAME
from hardware.naoqi.config import NaoqiConfig
from hardware.naoqi.robot import NaoqiRobot
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from hardware.naoqi_emulator.sim_backing import SimBacking
from pepper_app.core.clock import WallClock
from pepper_app.core.errors import ConfigError
from pepper_app.core.events import ConnectionChanged, Heard
from pepper_app.speech.stream import Event, Final
from pepper_app.speech.types import Transcript


class LoudnessStream:
    """A real, tiny speech stream: a run of loud frames is one utterance."""

    def __init__(self) -> None:
        self.loud = 0
        self.frames: list[bytes] = []

    def feed(self, pcm: bytes) -> list[Event]:
        self.frames.append(pcm)
        if float(np.sqrt(np.mean(np.frombuffer(pcm, "<i2").astype(float) ** 2))) > 1000:
            self.loud += 1
            return []
        if self.loud:
            self.loud = 0
            return [Final(Transcript("loud", 0.9, "loud"), 0.0, 1.0, pcm, 0.0, 0.0)]
        return []

    def reset(self) -> None:
        self.loud = 0


def _changes(log: Any) -> list[bool]:
    return [e.connected for e in log.of(ConnectionChanged)]


def _listening_robot(url: str, make_config: Any, **changes: Any) -> tuple[NaoqiRobot, Any]:
    stream = LoudnessStream()
    robot = NaoqiRobot(make_config(url, **changes), WallClock(), stt=stream, stt_engine="loud")
    robot.connect()
    return robot, stream


def test_a_call_in_flight_when_a_hang_is_caught_raises_not_connected(
    emulator: NaoqiEmulator, make_config: Any
) -> None:
    robot = NaoqiRobot(make_config(emulator.url, call_timeout_s=8.0), WallClock())
    robot.connect()
    try:
        emulator.hang()
        started = time.monotonic()
        with pytest.raises(RobotNotConnected):
            robot.connection.call("ALTextToSpeech", "getVolume")
        # The heartbeat (0.5 s) ended the wait, not the call's own 8 s timeout.
        assert time.monotonic() - started < 6.0
    finally:
        emulator.resume()
        robot.disconnect()


def test_free_speech_streams_again_after_a_hang_that_left_the_subscription_registered(
    emulator: NaoqiEmulator, make_config: Any, event_log: Any
) -> None:
    robot, stream = _listening_robot(emulator.url, make_config)
    log = event_log(robot)
    try:
        robot.listen(None)
        log.wait_for(lambda: len(stream.frames) >= 2, "audio frames")
        emulator.hang()
        log.wait_for(lambda: False in _changes(log), "the hang to be caught")
        assert emulator.audio_clients(), "the hung robot keeps the old subscription"
        time.sleep(0.5)
        emulator.resume()
        log.wait_for(lambda: _changes(log)[-1] is True and robot.is_connected, "reconnection")
        subscribes = len(emulator.calls("ALAudioDevice", "subscribe"))
        assert subscribes >= 2
        before = len(stream.frames)
        log.wait_for(lambda: len(stream.frames) >= before + 3, "frames over the new session")
        emulator.person_arrives(5)
        emulator.person_says(" ".join(["word"] * 6), person_id=5)
        assert log.wait_event(Heard)[-1].person_id == "5"
        assert emulator.calls("ALAudioDevice", "unsubscribe")  # the stale name ended first
    finally:
        robot.disconnect()


def test_a_second_subscribe_of_a_subscribed_name_fails_on_the_emulator(
    emulator: NaoqiEmulator, make_config: Any
) -> None:
    robot, _stream = _listening_robot(emulator.url, make_config)
    try:
        robot.listen(None)
        with pytest.raises(RobotError, match="already subscribed"):
            robot.connection.call("ALAudioDevice", "subscribe", SERVICE_NAME)
        robot.listen(None)  # the backend's own re-subscribe is idempotent
        assert emulator.audio_clients()
    finally:
        robot.disconnect()


class _BusyBacking(SimBacking):
    """A backing whose simulation is slow to take the robot's listening state."""

    def robot_listens(self, listening: bool) -> None:
        time.sleep(3.0)
        super().robot_listens(listening)


def test_a_busy_backing_does_not_hold_up_the_subscribe_call(make_config: Any) -> None:
    emulator = NaoqiEmulator(speed=20.0, backing=_BusyBacking(seed=1, speed=20.0)).start()
    robot, _stream = _listening_robot(
        emulator.url, make_config, call_timeout_s=1.0, audio_subscribe_timeout_s=0.0
    )
    try:
        started = time.monotonic()
        robot.listen(None)
        assert time.monotonic() - started < 1.0
        assert emulator.audio_clients()
    finally:
        robot.disconnect()
        emulator.stop()


class _LateEmulator(NaoqiEmulator):
    """Answers the first `late` subscribes after the client's timeout (then subscribes),
    or with `refuse` fails every subscribe."""

    def __init__(self, late: int = 0, refuse: bool = False, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.late = late
        self.refuse = refuse
        self.subscribe_tries = 0

    def start_audio(self, name: str) -> None:
        self.subscribe_tries += 1
        self.require(not self.refuse, "ALAudioDevice::subscribe: the audio device is busy")
        if self.subscribe_tries <= self.late:
            time.sleep(1.5)
        super().start_audio(name)


def test_a_subscribe_answered_too_late_is_retried_and_streams(
    make_config: Any, event_log: Any
) -> None:
    emulator = _LateEmulator(late=1, speed=20.0)
    emulator.start()
    robot, stream = _listening_robot(emulator.url, make_config, call_timeout_s=1.0)
    try:
        robot.listen(None)
        assert emulator.subscribe_tries >= 2
        log = event_log(robot)
        log.wait_for(lambda: len(stream.frames) >= 3, "audio frames after the retry")
    finally:
        robot.disconnect()
        emulator.stop()


def test_a_subscribe_that_never_succeeds_ends_as_a_clear_error_after_the_window(
    make_config: Any,
) -> None:
    emulator = _LateEmulator(refuse=True, speed=20.0)
    emulator.start()
    robot, _stream = _listening_robot(emulator.url, make_config, audio_subscribe_timeout_s=1.0)
    try:
        started = time.monotonic()
        with pytest.raises(RobotError, match=r"remote audio not subscribed after \d+ tries.*busy"):
            robot.listen(None)
        assert 1.0 <= time.monotonic() - started < 5.0
        assert emulator.subscribe_tries >= 2
    finally:
        robot.disconnect()
        emulator.stop()


@pytest.mark.parametrize("value", [-1.0, 601.0])
def test_the_subscribe_window_is_validated(value: float) -> None:
    with pytest.raises(ConfigError, match="audio_subscribe_timeout_s"):
        NaoqiConfig(audio_subscribe_timeout_s=value).validate()
