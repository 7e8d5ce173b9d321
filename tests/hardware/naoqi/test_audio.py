"""Remote audio from ALAudioDevice reaches the backend as bytes and feeds speech-to-text."""

from __future__ import annotations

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
