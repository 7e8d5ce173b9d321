"""Voice activity detection and end-pointing in front of a recogniser.

`StreamListener.feed` takes PCM chunks of any size as they arrive, cuts them
into the endpointer's frames, starts an utterance where pocketsphinx's
`Endpointer` hears speech begin, streams the speech into the recogniser and ends
the utterance where the endpointer hears it stop (or at `max_utterance_s`). It
returns what happened in that chunk: a `Partial` when speech starts and each
time the running hypothesis changes (at most every `partial_every_s` of audio),
a `Final` at each utterance end. Utterances shorter than `min_speech_s` are
dropped as noise (a cough, a door). The VAD's aggressiveness is `vad_mode`
(pocketsphinx's 0-3, default 3): in steady room noise the loosest modes call
the noise speech (white noise at 10 dB SNR: nearly all its frames voiced in
modes 0 and 1), so the endpointer never heard speech end and the robot
transcribed nothing; mode 2 ends a single utterance there but, in the same
noise heard continuously as a robot hears its room, now and then misses an end
and runs two sentences into one; mode 3 ends them, and its tighter speech
starts are covered by the lead-in below.

The recogniser also hears `PREROLL_S` of the audio before the endpointer's
speech start: under noise the endpointer's window opens after a soft first
consonant ("could" heard as "of"), and Whisper, given a window that starts
abruptly mid-noise, drops the first word. That lead-in goes to the recogniser
only; `Final.audio` (what voice affect reads) stays the end-pointed speech.

Early decoding: the endpointer needs most of its window of silence
(`vad_window_s` x `vad_ratio`) to be sure speech has ended, and an engine that
decodes the whole utterance at once (Whisper: `Recogniser.speculative`) would
only start then. So once `early_decode_s` of unvoiced frames (the endpointer's
own VAD, run beside it) follow speech, everything heard of the utterance so
far, that pause included (a soft last syllable the VAD called unvoiced stays
in), is decoded then (`Recogniser.decode_pcm`), while the endpointer is still
making sure; if the endpointer then ends the utterance with no voiced frame
since, that transcript is the `Final`'s and `finish()` is not run. A voiced
frame throws the early transcript away (the person went on; its text is the
next `Partial`), and the next pause decodes again. No partial is decoded while
the person pauses or an early transcript stands: it would hear nothing new, and
would hold up the end of the utterance.
The early decode blocks the owning thread as `finish()` does; frames queue
meanwhile (the robot's hearing queue holds seconds) and are end-pointed as soon
as it returns.

Times are seconds of audio since the listener was built or reset, so the same
code runs on a live stream, a file and a benchmark.

One thread owns a listener (for the robot, its listening thread): nothing here
is thread-safe.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from pepper_app.speech.config import ListenConfig
from pepper_app.speech.sphinx import import_pocketsphinx
from pepper_app.speech.types import BYTES_PER_SAMPLE, SAMPLE_RATE, Recogniser, Transcript

PREROLL_S = 0.4
"""Seconds of audio before the endpointer's speech start that the recogniser also hears."""


@dataclass(frozen=True)
class Partial:
    """The person is speaking; `text` is the hypothesis so far ("" at speech start)."""

    text: str
    start_s: float


@dataclass(frozen=True)
class Final:
    """One end-pointed utterance.

    `audio` is its PCM (for the voice prosody estimator); `endpoint_delay_s` is
    how much audio after the end of speech the endpointer needed to be sure;
    `decode_s` the wall time of the decode that gave the transcript, and
    `decode_from_s` how much audio after the end of speech it began (the
    endpoint delay for `finish()`, less for an early decode).
    """

    transcript: Transcript
    start_s: float
    end_s: float
    audio: bytes
    endpoint_delay_s: float
    decode_s: float
    decode_from_s: float | None = None

    @property
    def latency_s(self) -> float:
        """End of speech -> transcript on a live stream, had no other work queued."""
        began = self.endpoint_delay_s if self.decode_from_s is None else self.decode_from_s
        return max(self.endpoint_delay_s, began + self.decode_s)


Event = Partial | Final


class StreamListener:
    """Endpointer + recogniser over a PCM stream (see the module docstring).

    Raises:
        ConfigError: pocketsphinx (whose endpointer is used for every engine) is
            not installed.
    """

    def __init__(self, recogniser: Recogniser, config: ListenConfig) -> None:
        self._ps = import_pocketsphinx()
        self.recogniser = recogniser
        self.config = config
        self._early_on = recogniser.speculative and config.early_decode_s > 0
        self.early_decodes = 0
        self.early_used = 0
        self.reset()

    def reset(self) -> None:
        """Forget any half-heard utterance and restart the clock at 0 (listening resumed)."""
        self._endpointer = self._new_endpointer()
        self._vad = self._ps.Vad(mode=self.config.vad_mode, sample_rate=SAMPLE_RATE)
        self._frame_bytes = int(self._endpointer.frame_bytes)
        self._frame_s = self._frame_bytes / BYTES_PER_SAMPLE / SAMPLE_RATE
        # The whole frames of pause that make `early_decode_s`.
        self._early_frames = math.ceil(self.config.early_decode_s / self._frame_s - 1e-9)
        self._heard = bytearray()
        self._quiet = 0
        self._early: tuple[Transcript, float, float] | None = None
        self._went_on = ""
        self._pending = b""
        self._samples = 0
        self._recent = b""
        self._in_speech = False
        self._utterance: list[bytes] = []
        self._start_s = 0.0
        self._last_partial_s = 0.0
        self._last_partial = ""
        self.utterances = 0
        self.dropped_short = 0

    def _new_endpointer(self) -> Any:
        return self._ps.Endpointer(
            window=self.config.vad_window_s,
            ratio=self.config.vad_ratio,
            vad_mode=self.config.vad_mode,
            sample_rate=SAMPLE_RATE,
        )

    @property
    def in_speech(self) -> bool:
        return self._in_speech

    @property
    def position_s(self) -> float:
        """Seconds of audio consumed so far."""
        return self._samples / SAMPLE_RATE

    def feed(self, pcm: bytes) -> list[Event]:
        """Consume a chunk (a whole number of 16-bit samples) and report what it finished."""
        if len(pcm) % BYTES_PER_SAMPLE:
            raise ValueError(f"PCM chunk of {len(pcm)} bytes: expected whole 16-bit samples")
        events: list[Event] = []
        data = self._pending + pcm
        whole = len(data) - len(data) % self._frame_bytes
        for offset in range(0, whole, self._frame_bytes):
            self._frame(data[offset : offset + self._frame_bytes], events)
        self._pending = data[whole:]
        return events

    def flush(self) -> list[Event]:
        """End of the stream: finish an utterance still open."""
        events: list[Event] = []
        if self._in_speech:
            tail = self._endpointer.end_stream(self._pending)
            if tail:
                self._speech(tail, events)
            self._early = None
            self._end(events, self.position_s, delay_s=0.0)
        self._pending = b""
        return events

    def _frame(self, frame: bytes, events: list[Event]) -> None:
        self._samples += len(frame) // BYTES_PER_SAMPLE
        if self._in_speech:
            self._heard += frame
        else:
            self._remember(frame)
        speech = self._endpointer.process(frame)
        if speech is None:
            return
        if not self._in_speech:
            self._in_speech = True
            self._start_s = float(self._endpointer.speech_start)
            self._utterance = []
            self._last_partial, self._last_partial_s = "", self._start_s
            self._quiet, self._early, self._went_on = 0, None, ""
            self.recogniser.start()
            lead, held = self._preroll()
            self._heard = bytearray(lead + held)
            if lead:
                self.recogniser.feed(lead)
            events.append(Partial("", self._start_s))
        self._speech(speech, events)
        now = self.position_s
        if not self._endpointer.in_speech:
            end = float(self._endpointer.speech_end)
            self._end(events, end, delay_s=max(0.0, now - end))
        elif now - self._start_s >= self.config.max_utterance_s:
            self._early = None
            self._end(events, now, delay_s=0.0)
            self._endpointer = self._new_endpointer()
        elif self._early_on:
            self._maybe_decode_early(frame)

    def _maybe_decode_early(self, frame: bytes) -> None:
        """Track the pause after the last voiced frame; decode once it is `early_decode_s` long."""
        if self._vad.is_speech(frame):
            self._quiet = 0
            if self._early is not None:
                self._went_on, self._early = self._early[0].text, None
            return
        self._quiet += 1
        if self._early is None and self._quiet >= self._early_frames:
            began = time.perf_counter()
            transcript = self.recogniser.decode_pcm(bytes(self._heard))
            self._early = (transcript, time.perf_counter() - began, self._quiet * self._frame_s)
            self.early_decodes += 1

    def _remember(self, frame: bytes) -> None:
        """Keep the last audio heard outside speech (the endpointer's window and `PREROLL_S`)."""
        keep = int((PREROLL_S + self.config.vad_window_s) * SAMPLE_RATE) * BYTES_PER_SAMPLE
        self._recent = (self._recent + frame)[-keep - len(frame) :]

    def _preroll(self) -> tuple[bytes, bytes]:
        """The `PREROLL_S` of remembered audio before the speech start, and the audio since."""
        recent_start_s = self.position_s - len(self._recent) / BYTES_PER_SAMPLE / SAMPLE_RATE
        begin_s = max(recent_start_s, self._start_s - PREROLL_S)
        first = round((begin_s - recent_start_s) * SAMPLE_RATE) * BYTES_PER_SAMPLE
        last = round((self._start_s - recent_start_s) * SAMPLE_RATE) * BYTES_PER_SAMPLE
        recent, self._recent = self._recent, b""
        return recent[max(0, first) : max(0, last)], recent[max(0, last) :]

    def _speech(self, pcm: bytes, events: list[Event]) -> None:
        self._utterance.append(pcm)
        self.recogniser.feed(pcm)
        now = self.position_s
        if self._went_on:
            self._last_partial_s = now
            self._say_partial(self._went_on, events)
            self._went_on = ""
        elif self._quiet or self._early is not None:
            return
        elif now - self._last_partial_s >= self.config.partial_every_s:
            self._last_partial_s = now
            self._say_partial(self.recogniser.partial(), events)

    def _say_partial(self, text: str, events: list[Event]) -> None:
        if text and text != self._last_partial:
            self._last_partial = text
            events.append(Partial(text, self._start_s))

    def _end(self, events: list[Event], end_s: float, delay_s: float) -> None:
        self._in_speech = False
        audio = b"".join(self._utterance)
        self._utterance, self._heard = [], bytearray()
        early, self._early = self._early, None
        if early is not None:
            transcript, decode_s, decode_from_s = early
            self.recogniser.start()
            self.early_used += 1
        else:
            began = time.perf_counter()
            transcript = self.recogniser.finish()
            decode_s, decode_from_s = time.perf_counter() - began, delay_s
        if end_s - self._start_s < self.config.min_speech_s:
            self.dropped_short += 1
            return
        self.utterances += 1
        events.append(
            Final(transcript, self._start_s, end_s, audio, delay_s, decode_s, decode_from_s)
        )
