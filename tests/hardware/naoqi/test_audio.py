"""Remote audio from ALAudioDevice reaches the backend as bytes and feeds speech-to-text."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from hardware.naoqi.audio import GAP, FrameQueue, RemoteAudioSink
from hardware.naoqi.robot import NaoqiRobot
from hardware.naoqi.stt import build_stream
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from pepper_app.core.clock import WallClock
from pepper_app.core.events import Heard, HeardPartial
from pepper_app.speech.config import ListenConfig
from pepper_app.speech.stream import Event, Final, Partial
from pepper_app.speech.types import Transcript


class LoudnessStream:
    """A real, tiny speech stream: an utterance is a run of loud frames, named by its length."""

    def __init__(self) -> None:
        self.loud = 0
        self.frames: list[bytes] = []
        self.resets = 0

    def feed(self, pcm: bytes) -> list[Event]:
        self.frames.append(pcm)
        rms = float(np.sqrt(np.mean(np.frombuffer(pcm, "<i2").astype(float) ** 2)))
        if rms > 1000:
            self.loud += 1
            return [Partial("", 0.0)] if self.loud == 1 else []
        if self.loud:
            text, self.loud = f"loud for {self.loud} frames", 0
            return [Final(Transcript(text, 0.9, "loudness"), 0.0, 1.0, pcm, 0.0, 0.0)]
        return []

    def reset(self) -> None:
        self.loud = 0
        self.resets += 1


def test_free_speech_streams_frames_as_bytes_into_the_recogniser(
    emulator: NaoqiEmulator, make_config: Any, event_log: Any
) -> None:
    stream = LoudnessStream()
    robot = NaoqiRobot(make_config(emulator.url), WallClock(), stt=stream, stt_engine="loudness")
    robot.connect()
    try:
        assert robot.capabilities.free_speech and robot.capabilities.remote_audio
        log = event_log(robot)
        robot.listen(None)
        prefs = emulator.calls("ALAudioDevice", "setClientPreferences")[0].args
        assert prefs == ("PepperAppRemoteAudio", 16000, 3, 0)
        log.wait_for(lambda: len(stream.frames) >= 2, "audio frames")
        assert all(isinstance(f, bytes) and len(f) == 2 * 2720 for f in stream.frames)
        emulator.person_arrives(4)
        emulator.person_says(" ".join(["word"] * 6), person_id=4)
        heard = log.wait_event(Heard)[0]
        assert heard.text.startswith("loud for") and heard.person_id == "4"
        assert heard.engine == "loudness"
        assert log.of(HeardPartial)
        robot.stop_listening()
        assert emulator.calls("ALAudioDevice", "unsubscribe")
    finally:
        robot.disconnect()


def test_without_an_engine_free_speech_falls_back_to_word_spotting(
    emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any
) -> None:
    assert not robot.capabilities.free_speech
    robot.listen(None)
    vocabulary, spotting = emulator.calls("ALSpeechRecognition", "setVocabulary")[0].args
    assert "music" in vocabulary and spotting is True
    emulator.person_says("I listen to music every day")
    assert log.wait_event(Heard)[0].text == "music"


def test_the_frame_queue_drops_the_oldest_when_full() -> None:
    queue = FrameQueue(capacity=3)
    for i in range(5):
        queue.put(bytes([i]))
    assert (queue.received, queue.dropped, len(queue)) == (5, 2, 3)
    assert [queue.get(0.0) for _ in range(3)] == [b"\x02", b"\x03", b"\x04"]
    assert queue.get(0.0) is None


def test_bad_frames_are_dropped_and_counted_never_raised() -> None:
    queue = FrameQueue(capacity=8)
    muted = [False]
    sink = RemoteAudioSink(queue, lambda: muted[0])
    good = bytes(2 * 160)
    sink.processRemote(1, 160, [0, 0], good)
    sink.processRemote(1, 160, [0, 0], good[:-3])  # truncated over the wire
    sink.processRemote(4, 160, [0, 0], good)  # interleaved channels, not asked for
    sink.processRemote(1, 0, [0, 0], b"")
    sink.processRemote(1, 160, [0, 0], "not a buffer")
    assert (queue.received, queue.bad) == (1, 4)
    muted[0] = True
    sink.processRemote(1, 160, [0, 0], good)
    sink.processRemote(1, 160, [0, 0], good)
    muted[0] = False
    sink.processRemote(1, 160, [0, 0], good)
    assert queue.muted == 2
    assert [queue.get(0.0) for _ in range(3)] == [good, GAP, good]


def test_wordspot_builds_no_engine() -> None:
    assert build_stream(ListenConfig(engine="wordspot")) is None
    assert build_stream(None) is None


def test_malformed_frames_are_warned_once_and_all_bad_frames_end_in_a_robot_error(
    caplog: Any,
) -> None:
    import logging

    import pytest

    from hardware.errors import RobotError
    from hardware.naoqi.stt import ALL_BAD_FRAMES, Hearing

    queue = FrameQueue(capacity=64)
    sink = RemoteAudioSink(queue)
    hearing = Hearing(queue, LoudnessStream(), "loudness", lambda e: None, WallClock(), str, 0.0)
    caplog.set_level(logging.WARNING, logger="hardware.naoqi.stt")
    hearing.start()
    try:
        for _ in range(ALL_BAD_FRAMES + 3):
            sink.processRemote(2, 160, [0, 0], bytes(4 * 160))  # stereo, not asked for
        deadline = time.monotonic() + 5.0
        while hearing.failure is None and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        hearing.stop()
    assert queue.bad == ALL_BAD_FRAMES + 3
    warnings = [r for r in caplog.records if "malformed frames" in r.getMessage()]
    assert len(warnings) == 1
    assert hearing.failure is not None and "deaf" in hearing.failure

    robot = NaoqiRobot.__new__(NaoqiRobot)
    robot.hearing = hearing
    with pytest.raises(RobotError, match="all 15 frames from ALAudioDevice were malformed"):
        robot.poll_events()


def test_a_good_frame_keeps_a_few_bad_ones_a_warning() -> None:
    from hardware.naoqi.stt import ALL_BAD_FRAMES, Hearing

    queue = FrameQueue(capacity=64)
    sink = RemoteAudioSink(queue)
    hearing = Hearing(queue, LoudnessStream(), "loudness", lambda e: None, WallClock(), str, 0.0)
    sink.processRemote(1, 160, [0, 0], bytes(2 * 160))
    for _ in range(ALL_BAD_FRAMES * 2):
        sink.processRemote(1, 160, [0, 0], bytes(3))
    hearing._check_frames()
    assert hearing.failure is None and queue.bad == ALL_BAD_FRAMES * 2


def test_the_downsampler_matches_a_whole_stream_resample_across_frames() -> None:
    from scipy.signal import resample_poly

    from pepper_app.speech.wav import Downsampler

    t = np.arange(48000 * 2) / 48000
    tone = (8000 * np.sin(2 * np.pi * 440 * t) + 8000 * np.sin(2 * np.pi * 11000 * t)).astype("<i2")
    down = Downsampler(48000)
    out = np.frombuffer(
        b"".join(down(tone[i : i + 8160].tobytes()) for i in range(0, tone.size, 8160)), "<i2"
    )
    assert out.size == tone.size // 3
    reference = resample_poly(tone.astype(float), 1, 3)
    # The 11 kHz tone (above 16 kHz's Nyquist) is filtered out, not folded to 5 kHz;
    # the 440 Hz tone passes (the filter's delay is 12 output samples).
    lag = 12
    error = out[lag + 100 : -100].astype(float) - reference[100 : -100 - lag]
    assert float(np.sqrt(np.mean(error**2))) < 0.05 * 8000
    assert Downsampler(16000)(tone[:10].tobytes()) == tone[:10].tobytes()


def test_malformed_frames_among_good_ones_are_said_once_and_counted(
    emulator: NaoqiEmulator, make_config: Any, event_log: Any
) -> None:
    """Through the emulator: one InputFault at the first bad frame, the rest only counted."""
    from pepper_app.core.events import InputFault

    stream = LoudnessStream()
    robot = NaoqiRobot(make_config(emulator.url), WallClock(), stt=stream, stt_engine="loudness")
    robot.connect()
    try:
        log = event_log(robot)
        assert robot.input_faults() == {"bad_audio_frames": 0}
        emulator.malform_audio(4, every=2)  # good, bad, good, bad, ...
        robot.listen(None)
        log.wait_for(lambda: emulator.audio.malformed_sent == 4, "4 malformed frames sent")
        log.wait_for(lambda: robot.frames.bad == 4 and log.of(InputFault), "the InputFault")
        emulator.malform_audio(3)  # three in a row, later in the session
        log.wait_for(lambda: robot.frames.bad == 7, "3 more malformed frames counted")
        assert emulator.audio.malformed_sent == 7
        emulator.person_arrives(4)
        emulator.person_says(" ".join(["word"] * 6), person_id=4)
        heard = log.wait_event(Heard)[0]  # the session goes on: the robot still hears
        assert heard.text.startswith("loud for")
        (fault,) = log.of(InputFault)
        assert (fault.source, fault.fault) == ("ALAudioDevice", "malformed audio frames")
        assert "2721 samples in 5440 bytes" in fault.detail
        assert robot.input_faults() == {"bad_audio_frames": 7}
        assert robot.hearing is not None and robot.hearing.failure is None
        assert all(len(f) == 2 * 2720 for f in stream.frames)
    finally:
        robot.disconnect()
