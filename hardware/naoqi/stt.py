"""Free speech on a NAOqi robot: remote audio -> self-hearing gate -> end-pointer -> recogniser.

NAOqi 2.5's recogniser only spots words of a vocabulary; free speech needs an
engine fed with the microphone stream. `SpeechStream` is that seam: it takes
16 kHz 16-bit mono PCM chunks and returns `Partial` / `Final` events
(`pepper_app.speech.stream.StreamListener` is the real one: pocketsphinx's
endpointer in front of the `[listen]` engine).

`Hearing` runs the stream on its own thread, so decoding never blocks the tick:
it drains the bounded frame queue, skips what the robot heard of itself (frames
captured while it speaks, ALTextToSpeech's TextStarted..TextDone plus a tail;
the sink leaves them out of the queue and marks the gap), and turns the
stream's events into robot events: `Hearing` partials while the person speaks,
`Heard` with the engine's name and confidence at each utterance end, and the
utterance's `VoiceObservation` (prosody of the same audio) for voice affect.

Frames arrive at `[robot.naoqi] audio_sample_rate` (16 or 48 kHz) and are
brought to the 16 kHz every engine takes (`Downsampler`, stateful across frames)
before the stream sees them. Malformed frames (the sink drops and counts them
in `FrameQueue.bad`) are warned about once, in the log and as one `InputFault`
event (the robot's `input_faults()` counts them for the session summary); when
`ALL_BAD_FRAMES` of them have arrived and not one good frame, `failure` says
so and the robot raises it as a RobotError from `poll_events` (a deaf robot
ends the session, it does not wait forever for a person it cannot hear).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from hardware.naoqi.audio import GAP, FrameQueue
from pepper_app.affect.voice import prosody
from pepper_app.core.clock import Clock
from pepper_app.core.events import Heard, HeardPartial, InputFault, RobotEvent
from pepper_app.speech.config import ListenConfig
from pepper_app.speech.stream import Event, Final, Partial, StreamListener
from pepper_app.speech.types import SAMPLE_RATE
from pepper_app.speech.wav import Downsampler

log = logging.getLogger(__name__)

AUDIO_SOURCE = "ALAudioDevice"
BAD_FRAMES = "malformed audio frames"
"""The `InputFault` said at the first malformed frame (its `source` and `fault`)."""

ALL_BAD_FRAMES = 12
"""Malformed frames (about 2 s of the robot's 170 ms buffers) with no good one: deaf."""


class SpeechStream(Protocol):
    """Anything that end-points and recognises a PCM stream (see the module docstring)."""

    def feed(self, pcm: bytes) -> list[Event]: ...

    def reset(self) -> None: ...


def build_stream(listen: ListenConfig | None) -> tuple[SpeechStream, str] | None:
    """The `[listen]` engine behind an end-pointer, and its name; None for word spotting.

    Raises:
        ConfigError: the engine's package or model is missing (before any session).
    """
    from pepper_app.speech.factory import build_recogniser

    if listen is None:
        return None
    recogniser = build_recogniser(listen)
    if recogniser is None:
        return None
    return StreamListener(recogniser, listen), recogniser.engine


class Hearing:
    """The listening thread (see the module docstring).

    Args:
        frames: the queue the remote-audio sink fills.
        stream: the end-pointer + recogniser.
        engine: the engine's name, stored with each transcript.
        push: where robot events go (thread-safe).
        clock: stamps events.
        speaker: the id of the person in front of the robot.
        min_confidence: transcripts below it are dropped (logged).
        rate: the sample rate of the frames (a multiple of 16 kHz).
    """

    def __init__(
        self,
        frames: FrameQueue,
        stream: SpeechStream,
        engine: str,
        push: Callable[[RobotEvent], None],
        clock: Clock,
        speaker: Callable[[], str],
        min_confidence: float,
        rate: int = SAMPLE_RATE,
    ) -> None:
        self.frames = frames
        self._downsample = Downsampler(rate)
        self._bad_warned = False
        self.failure: str | None = None
        self.stream = stream
        self.engine = engine
        self._push = push
        self._clock = clock
        self._speaker = speaker
        self._min_confidence = min_confidence
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.latencies_s: list[float] = []
        self.heard = 0

    @property
    def running(self) -> bool:
        return self._thread is not None

    def start(self) -> None:
        if self._thread is not None:
            return
        self.frames.clear()
        self.stream.reset()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="naoqi-hearing", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._thread = None

    def _run(self) -> None:
        while not self._stop.is_set():
            frame = self.frames.get(timeout_s=0.1)
            self._check_frames()
            if frame is None:
                continue
            if frame == GAP:
                self.stream.reset()
                self._downsample.reset()
                continue
            try:
                events = self.stream.feed(self._downsample(frame))
            except (RuntimeError, ValueError) as exc:
                log.warning("speech-to-text failed on a frame (dropped): %s", exc)
                self.stream.reset()
                continue
            for event in events:
                self._report(event)

    def _check_frames(self) -> None:
        bad = self.frames.bad
        if not bad:
            return
        if not self._bad_warned:
            self._bad_warned = True
            log.warning(
                "remote audio: malformed frames from ALAudioDevice dropped (not one channel of "
                "16-bit samples, or a length that disagrees with the sample count); the count "
                "is in robot.frames.bad"
            )
            self._push(
                InputFault(self._clock.now(), AUDIO_SOURCE, BAD_FRAMES, self.frames.first_bad)
            )
        good = self.frames.received + self.frames.muted
        if self.failure is None and bad >= ALL_BAD_FRAMES and good == 0:
            self.failure = (
                f"remote audio: all {bad} frames from ALAudioDevice were malformed, "
                "none could be heard: the robot is deaf (check the robot's audio settings)"
            )
            log.error("%s", self.failure)

    def _report(self, event: Event) -> None:
        now = self._clock.now()
        person = self._speaker()
        if isinstance(event, Partial):
            self._push(HeardPartial(now, event.text, person))
            return
        assert isinstance(event, Final)
        self.latencies_s.append(event.latency_s)
        voice = prosody(np.frombuffer(event.audio, "<i2"), SAMPLE_RATE, t=now, person_id=person)
        if voice is not None:
            self._push(voice)
        text, confidence = event.transcript.text, event.transcript.confidence
        if not text:
            return
        if confidence < self._min_confidence:
            log.info("transcript %r at confidence %.2f dropped", text, confidence)
            return
        self.heard += 1
        self._push(Heard(now, text, confidence, person, engine=self.engine))


class SelfHearingGate:
    """Whether a frame arriving now was captured while the robot itself spoke.

    The robot speaks while ALTextToSpeech says so (TextStarted..TextDone,
    `tts(True/False)`) or while `own_speech()` (its own say() calls still
    running) is true, and for `tail_s` after either ends. Thread-safe.
    """

    def __init__(self, tail_s: float, own_speech: Callable[[], bool]) -> None:
        self.tail_s = tail_s
        self._own_speech = own_speech
        self._lock = threading.Lock()
        self._tts = False
        self._quiet_after = 0.0
        self.muted_frames = 0

    def tts(self, speaking: bool) -> None:
        with self._lock:
            if self._tts and not speaking:
                self._quiet_after = time.monotonic() + self.tail_s
            self._tts = speaking

    def own_speech_ended(self) -> None:
        with self._lock:
            self._quiet_after = max(self._quiet_after, time.monotonic() + self.tail_s)

    def muted(self) -> bool:
        with self._lock:
            tts, quiet_after = self._tts, self._quiet_after
        return tts or self._own_speech() or time.monotonic() < quiet_after
