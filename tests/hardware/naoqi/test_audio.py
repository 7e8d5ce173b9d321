"""Remote audio from ALAudioDevice reaches the backend as bytes and feeds speech-to-text."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hardware.naoqi.audio import FrameQueue
from hardware.naoqi.emulator import NaoqiEmulator
from hardware.naoqi.robot import NaoqiRobot
from hardware.naoqi.stt import SpeechToText, Transcript, VoskSpeechToText, build_stt
from pepper_app.clock import WallClock
from pepper_app.errors import ConfigError
from pepper_app.events import Heard


class LoudnessSpeechToText(SpeechToText):
    """A real, tiny recogniser: reports the utterance as its length in loud frames."""

    def __init__(self) -> None:
        self.loud = 0
        self.frames: list[bytes] = []

    def accept(self, pcm: bytes) -> Transcript | None:
        self.frames.append(pcm)
        rms = float(np.sqrt(np.mean(np.frombuffer(pcm, "<i2").astype(float) ** 2)))
        if rms > 1000:
            self.loud += 1
            return None
        if self.loud:
            text, self.loud = f"loud for {self.loud} frames", 0
            return Transcript(text, 0.9)
        return None

    def reset(self) -> None:
        self.loud = 0


def test_free_speech_streams_frames_as_bytes_into_the_recogniser(
    emulator: NaoqiEmulator, make_config: Any, event_log: Any
) -> None:
    stt = LoudnessSpeechToText()
    robot = NaoqiRobot(make_config(emulator.url), WallClock(), stt=stt)
    robot.connect()
    try:
        assert robot.capabilities.free_speech and robot.capabilities.remote_audio
        log = event_log(robot)
        robot.listen(None)
        prefs = emulator.calls("ALAudioDevice", "setClientPreferences")[0].args
        assert prefs == ("PepperAppRemoteAudio", 16000, 3, 0)
        log.wait_for(lambda: len(stt.frames) >= 2, "audio frames")
        assert all(isinstance(f, bytes) and len(f) == 2 * 2720 for f in stt.frames)
        emulator.person_arrives(4)
        emulator.person_says(" ".join(["word"] * 60), person_id=4)
        heard = log.wait_event(Heard)[0]
        assert heard.text.startswith("loud for") and heard.person_id == "4"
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


def test_vosk_needs_a_model_directory(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="vosk_model_dir"):
        VoskSpeechToText(tmp_path / "missing", 16000)


def test_stt_none_builds_no_engine(make_config: Any) -> None:
    assert build_stt(make_config("tcp://127.0.0.1:9559")) is None
