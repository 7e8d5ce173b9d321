"""Audio files and arrays -> the 16 kHz 16-bit mono PCM every engine takes.

Any sample rate and channel count is accepted: channels are averaged and the
rate converted with scipy's polyphase resampler (`resample_poly`, which filters
before decimating, so 48 kHz speech does not alias). Integer PCM of 16 or 32
bits and float WAVs are read; 8-bit WAVs (unsigned, telephone quality) are
refused with a message, as are empty and truncated files.
"""

from __future__ import annotations

import math
import struct
import wave
from pathlib import Path

import numpy as np

from pepper_app.core.errors import DataError
from pepper_app.speech.types import SAMPLE_RATE


def to_pcm16(audio: np.ndarray, rate: int) -> bytes:
    """Samples (n,) or (n, channels), integer or float in [-1, 1], at `rate` -> 16 kHz PCM.

    Raises:
        ValueError: the rate is not positive or the array is not 1-D/2-D.
    """
    if rate <= 0:
        raise ValueError(f"sample rate must be positive, got {rate}")
    data = np.asarray(audio)
    if data.ndim not in (1, 2):
        raise ValueError(f"audio must be (n,) or (n, channels), got shape {data.shape}")
    if data.dtype.kind in "iu":
        info = np.iinfo(data.dtype)
        floats = (data.astype(np.float64) - (info.max + info.min + 1) / 2) / (info.max + 1)
    else:
        floats = data.astype(np.float64)
    if floats.ndim == 2:
        floats = floats.mean(axis=1)
    if rate != SAMPLE_RATE and floats.size:
        from scipy.signal import resample_poly  # seconds to import: only when resampling

        g = math.gcd(SAMPLE_RATE, rate)
        floats = resample_poly(floats, SAMPLE_RATE // g, rate // g)
    return np.clip(np.round(floats * 32768.0), -32768, 32767).astype("<i2").tobytes()


WAV_RATES = (1_000, 384_000)
"""Sample rates (Hz, inclusive) a WAV file may declare: beyond them a damaged header,
whose rate would make the resampler's filter billions of taps long."""


def read_speech_wav(path: Path) -> bytes:
    """A WAV file as 16 kHz mono PCM.

    Raises:
        DataError: missing, empty, not a WAV, 8-bit, truncated, no samples, a
            sample rate outside `WAV_RATES`, or a header or chunk that the WAV
            readers cannot parse (every way scipy's and the wave module's parsers
            fail on damaged bytes is this error, never another exception).
    """
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise DataError(f"{path}: the file is empty; expected a WAV recording")
    with path.open("rb") as f:
        head = f.read(12)
    if head[:4] not in (b"RIFF", b"RIFX") or head[8:12] != b"WAVE":
        raise DataError(f"{path}: not a WAV file (no RIFF/WAVE header)")
    _check_complete(path)
    from scipy.io import wavfile

    try:
        rate, data = wavfile.read(path)
    except Exception as exc:
        # Besides OSError and ValueError, scipy's reader fails on damaged headers
        # with struct.error (a chunk size past the end), ZeroDivisionError (more
        # channels than the block align has bytes) and UnboundLocalError (no fmt
        # or no data chunk).
        raise DataError(f"{path}: cannot read as a PCM WAV ({type(exc).__name__}: {exc})") from exc
    if not WAV_RATES[0] <= int(rate) <= WAV_RATES[1]:
        raise DataError(
            f"{path}: sample rate {int(rate)} Hz: expected {WAV_RATES[0]}..{WAV_RATES[1]} Hz "
            "(a damaged header?)"
        )
    if data.dtype == np.uint8:
        raise DataError(
            f"{path}: 8-bit audio is too coarse for speech recognition; "
            "record 16-bit PCM (e.g. sox in.wav -b 16 out.wav)"
        )
    if data.shape[0] == 0:
        raise DataError(f"{path}: the WAV holds no samples")
    return to_pcm16(data, int(rate))


def _check_complete(path: Path) -> None:
    """A data chunk shorter than its header says (a cut-off recording) is an error."""
    try:
        with wave.open(str(path), "rb") as w:
            declared = w.getnframes() * w.getnchannels() * w.getsampwidth()
            actual = len(w.readframes(w.getnframes()))
    except (wave.Error, EOFError, RuntimeError, struct.error):
        # Not plain PCM (e.g. float), or a damaged header: a chunk running past the
        # end of the file (RuntimeError from its seek), a short fmt chunk
        # (struct.error). scipy decides.
        return
    if actual < declared:
        raise DataError(
            f"{path}: truncated WAV: the header promises {declared} bytes of audio, "
            f"the file holds {actual}"
        )


class Downsampler:
    """A live stream of 16-bit mono PCM at `rate` (a multiple of 16 kHz) -> 16 kHz, chunk by chunk.

    An anti-aliasing FIR low-pass (cut at 90% of 8 kHz) whose state carries from
    one chunk to the next, then every `rate // 16000`-th sample, counted across
    chunks: a stream cut into frames comes out as the whole stream would, with
    no clicks at frame edges. At 16 kHz it passes chunks through unchanged.

    Raises:
        ValueError: `rate` is not a positive multiple of 16000.
    """

    def __init__(self, rate: int) -> None:
        if rate <= 0 or rate % SAMPLE_RATE:
            raise ValueError(f"sample rate {rate}: expected a multiple of {SAMPLE_RATE}")
        self.rate = rate
        self.factor = rate // SAMPLE_RATE
        self._taps = np.ones(1)
        if self.factor > 1:
            from scipy.signal import firwin

            self._taps = firwin(24 * self.factor + 1, 0.9 / self.factor)
        self.reset()

    def reset(self) -> None:
        """Forget the filter state (the stream broke)."""
        self._state = np.zeros(len(self._taps) - 1)
        self._phase = 0

    def __call__(self, pcm: bytes) -> bytes:
        if self.factor == 1:
            return pcm
        from scipy.signal import lfilter

        samples = np.frombuffer(pcm, "<i2").astype(np.float64)
        filtered, self._state = lfilter(self._taps, 1.0, samples, zi=self._state)
        kept: np.ndarray = filtered[self._phase :: self.factor]
        self._phase = (self._phase - len(samples)) % self.factor
        return bytes(np.clip(np.rint(kept), -32768, 32767).astype("<i2").tobytes())
