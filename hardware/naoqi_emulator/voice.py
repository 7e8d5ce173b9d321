"""What the emulated robot's front microphone picks up: speech over room noise.

`Microphone` mixes everything audible into the 16 kHz frames ALAudioDevice
streams: each utterance of a simulated person, rendered by espeak-ng in that
person's voice (`pepper_app.speech.synth`), the robot's own speech (another
voice, so self-hearing can be tested for real), and between them low room
noise. Utterances queue and play one after another at real time (the emulator
sends frames `speed` times faster).

Room noise: by default a faint white hiss (`NOISE_RMS`). With `snr_db` set
(`Microphone(snr_db=10)`, or the attribute, or `NaoqiEmulator(room_noise_snr_db=...)`)
it is seeded white Gaussian noise (as in `benchmarks/bench_stt.py`, so the
figures compare; pink noise at 10 dB keeps the endpointer's VAD voiced in every
mode, white lets modes >= 1 hear the silences) whose power is `snr_db` below the mean power of the
person's utterance now playing (over the whole rendered utterance); it keeps that
level in the silence after it until the next utterance starts (before the first,
`REFERENCE_SPEECH_RMS` stands in for the speech). The robot's own speech does
not set the level. Where espeak-ng is missing the microphone
says so once and falls back to a 220 Hz tone while someone speaks.
Thread-safe: the service threads queue speech, the streaming thread reads frames.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque

import numpy as np

from pepper_app.speech import synth
from pepper_app.speech.types import SAMPLE_RATE

log = logging.getLogger(__name__)

ROBOT_VOICE = synth.Voice("en-us+m3", rate_wpm=160, pitch=60)
NOISE_RMS = 30.0
REFERENCE_SPEECH_RMS = 2500.0
"""About the RMS of espeak-ng's speech: the room noise's reference before anyone speaks."""
SNR_RANGE_DB = (-20.0, 80.0)
TONE_HZ = 220.0
_warned = threading.Event()


def check_snr_db(value: float | None) -> float | None:
    """`value` as a room-noise SNR in dB (None: no SNR, the faint default hiss).

    Raises:
        ValueError: not a finite number in `SNR_RANGE_DB`, in one line.
    """
    if value is None:
        return None
    low, high = SNR_RANGE_DB
    try:
        db = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"room noise SNR must be a number of dB, got {value!r}") from None
    if not (math.isfinite(db) and low <= db <= high):
        raise ValueError(
            f"room noise SNR must be a finite number in [{low:g}, {high:g}] dB, got {value!r}"
        )
    return db


def speech_available() -> bool:
    """Whether utterances can be rendered; says once (a warning) when they cannot."""
    if synth.available():
        return True
    if not _warned.is_set():
        _warned.set()
        log.warning("espeak-ng is not installed: the emulated person speaks as a 220 Hz tone")
    return False


class _Track:
    """One speaker's queued utterances, played one after another."""

    def __init__(self) -> None:
        self.queue: deque[np.ndarray] = deque()
        self.current: np.ndarray | None = None
        self.offset = 0

    def mix_into(self, out: np.ndarray, starts: list[tuple[int, float]] | None = None) -> None:
        """Add the next `out.size` samples of this track to `out`.

        Each utterance that begins appends (its index in `out`, its mean power) to `starts`.
        """
        filled = 0
        while filled < out.size:
            if self.current is None:
                if not self.queue:
                    return
                self.current, self.offset = self.queue.popleft(), 0
                if starts is not None:
                    starts.append((filled, float(np.mean(self.current**2))))
            take = min(out.size - filled, self.current.size - self.offset)
            out[filled : filled + take] += self.current[self.offset : self.offset + take]
            filled += take
            self.offset += take
            if self.offset >= self.current.size:
                self.current = None

    @property
    def busy(self) -> bool:
        return self.current is not None or bool(self.queue)


class Microphone:
    """Two tracks, the person and the robot, mixed over room noise, read frame by frame."""

    def __init__(self, seed: int = 0, snr_db: float | None = None) -> None:
        """Raises ValueError: `snr_db` not None and not a finite number in `SNR_RANGE_DB`."""
        self._lock = threading.Lock()
        self._tracks = {"person": _Track(), "robot": _Track()}
        self._rng = np.random.default_rng(seed)
        self._snr_db = check_snr_db(snr_db)
        self._speech_power = REFERENCE_SPEECH_RMS**2
        self.rendered = 0

    @property
    def snr_db(self) -> float | None:
        """The room noise's SNR below the person's speech (dB), None for the faint hiss."""
        return self._snr_db

    @snr_db.setter
    def snr_db(self, value: float | None) -> None:
        db = check_snr_db(value)
        with self._lock:
            self._snr_db = db

    def say(self, text: str, voice: synth.Voice, track: str = "person") -> float:
        """Queue `text` in `voice` on `track`; returns its length in seconds of audio.

        Without espeak-ng, queues the fallback tone for as long as the words take
        (the robot's own track then stays silent).
        """
        if not text.strip():
            return 0.0
        if speech_available():
            try:
                pcm = synth.render(text, voice)
            except synth.SynthesisUnavailable as exc:
                log.warning("%s", exc)
                return 0.0
            samples = np.frombuffer(pcm, "<i2").astype(np.float64)
            self.rendered += 1
        elif track == "person":
            seconds = max(1, len(text.split())) / 2.5
            t = np.arange(round(seconds * SAMPLE_RATE)) / SAMPLE_RATE
            samples = 8000.0 * np.sin(2 * math.pi * TONE_HZ * t)
        else:
            return 0.0
        with self._lock:
            self._tracks[track].queue.append(samples)
        return samples.size / SAMPLE_RATE

    def busy(self, track: str = "person") -> bool:
        """Whether `track` is playing or has speech queued."""
        with self._lock:
            return self._tracks[track].busy

    def clear(self, track: str) -> None:
        with self._lock:
            self._tracks[track] = _Track()

    def frame(self, samples: int) -> bytes:
        """The next `samples` of 16 kHz audio as int16 PCM."""
        with self._lock:
            if self._snr_db is None:
                out = self._rng.normal(0.0, NOISE_RMS, samples)
                for track in self._tracks.values():
                    track.mix_into(out)
            else:
                out = np.zeros(samples)
                starts: list[tuple[int, float]] = []
                self._tracks["person"].mix_into(out, starts)
                self._tracks["robot"].mix_into(out)
                out += self._rng.normal(0.0, 1.0, samples) * self._noise_rms(samples, starts)
        return np.clip(out, -32768, 32767).astype("<i2").tobytes()

    def _noise_rms(self, samples: int, starts: list[tuple[int, float]]) -> np.ndarray:
        """Per sample, the noise RMS `snr_db` below the utterance playing (or last played)."""
        assert self._snr_db is not None
        ratio = 10 ** (self._snr_db / 10)
        rms = np.empty(samples)
        at = 0
        for index, power in starts:
            rms[at:index] = math.sqrt(self._speech_power / ratio)
            at, self._speech_power = index, power
        rms[at:] = math.sqrt(self._speech_power / ratio)
        return rms
