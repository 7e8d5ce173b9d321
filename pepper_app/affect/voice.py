"""Voice: prosody (pitch, energy, speaking rate) from raw audio -> arousal.

`prosody` is numpy/scipy on a mono clip:
- energy: RMS level of the frames holding speech, in dBFS;
- pitch: YIN (de Cheveigné & Kawahara 2002: cumulative-mean-normalised
  difference, absolute threshold, parabolic interpolation) on 40 ms frames,
  voiced frames only, octave jumps away from the median discarded;
- speaking rate: syllable nuclei per second of speech, as de Jong & Wempe
  (2009) count them: peaks of the smoothed intensity contour that stand out by
  a dip on both sides and fall on voiced frames.

Arousal rises with pitch, loudness, rate and pitch variability (Juslin & Laukka
2003), each read relative to the user's own voice (`NeutralBaseline`), since a
high voice is not an excited one. Prosody barely tells valence, so the voice's
valence stays near zero and its emotion probabilities spread over emotions of
similar arousal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.io import wavfile
from scipy.signal import find_peaks

from pepper_app.affect.baseline import NeutralBaseline
from pepper_app.affect.modality import (
    ModalityReading,
    clean_frames,
    make_affect,
    probs_from_va,
    turn_confidence,
)
from pepper_app.core.errors import DataError
from pepper_app.core.observations import VOICE_FEATURES, VoiceObservation

FRAME_S = 0.040
HOP_S = 0.010
F0_MIN_HZ = 60.0
F0_MAX_HZ = 500.0
YIN_THRESHOLD = 0.15
VOICED_MAX_CMNDF = 0.35
SILENCE_BELOW_PEAK_DB = 35.0
SILENCE_FLOOR_DB = -60.0
NUCLEUS_DIP_DB = 2.0
NUCLEUS_MIN_GAP_S = 0.1

VOICE_PRIOR: tuple[float, ...] = (160.0, 25.0, -24.0, 4.2, 2.0)
"""Population voice in `VOICE_FEATURES` order (pitch between typical male and female)."""
VOICE_RANGES: dict[str, tuple[float, float]] = {
    "pitch_hz": (F0_MIN_HZ, F0_MAX_HZ),
    "pitch_std_hz": (0.0, 300.0),
    "energy_db": (-100.0, 0.0),
    "speech_rate": (0.0, 15.0),
    "duration_s": (0.0, 600.0),
}


def read_wav(path: Path) -> tuple[np.ndarray, int]:
    """A WAV file as mono float samples in [-1, 1] and its sample rate.

    Raises:
        DataError: the file cannot be read as a PCM WAV.
    """
    try:
        rate, data = wavfile.read(path)
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: cannot read as a WAV file ({exc}); expected a PCM WAV") from exc
    return to_float_mono(data), int(rate)


def to_float_mono(data: np.ndarray) -> np.ndarray:
    """Convert integer or float PCM, mono or multichannel, to mono float64 in [-1, 1].

    Raises:
        ValueError: `data` is neither (n,) nor (n, channels).
    """
    audio = np.asarray(data)
    if audio.dtype.kind in "iu":
        info = np.iinfo(audio.dtype)
        audio = (audio.astype(np.float64) - (info.max + info.min + 1) / 2) / (info.max + 1)
    else:
        audio = audio.astype(np.float64)
    if audio.ndim == 2:
        audio = audio.mean(axis=1)
    if audio.ndim != 1:
        raise ValueError(f"audio must be (n,) or (n, channels), got {np.shape(data)}")
    return audio


def _frames(audio: np.ndarray, length: int, hop: int) -> np.ndarray:
    if audio.size < length:
        audio = np.pad(audio, (0, length - audio.size))
    count = 1 + (audio.size - length) // hop
    return np.lib.stride_tricks.sliding_window_view(audio, length)[::hop][:count]


def yin_pitch(frames: np.ndarray, sample_rate: int) -> tuple[np.ndarray, np.ndarray]:
    """F0 (Hz) and the CMNDF minimum (lower = more periodic) of each frame."""
    n_frames, width = frames.shape
    tau_min = max(2, int(sample_rate / F0_MAX_HZ))
    tau_max = min(width // 2, math.ceil(sample_rate / F0_MIN_HZ))
    window = width - tau_max
    size = 1 << math.ceil(math.log2(width + window))
    spectrum = np.fft.rfft(frames, size, axis=1)
    head = np.fft.rfft(frames[:, :window], size, axis=1)
    # r(tau) = sum_j x[j] x[j + tau] over the first `window` samples.
    corr = np.fft.irfft(np.conj(head) * spectrum, size, axis=1)[:, : tau_max + 1]
    squares = np.concatenate([np.zeros((n_frames, 1)), np.cumsum(frames**2, axis=1)], axis=1)
    energy_head = squares[:, window][:, None]
    taus = np.arange(tau_max + 1)
    energy_shift = squares[:, taus + window] - squares[:, taus]
    diff = np.maximum(energy_head + energy_shift - 2 * corr, 0.0)
    diff[:, 0] = 0.0
    running = np.cumsum(diff[:, 1:], axis=1) / taus[1:]
    cmndf = np.ones_like(diff)
    cmndf[:, 1:] = diff[:, 1:] / np.maximum(running, 1e-12)

    f0 = np.zeros(n_frames)
    best = np.ones(n_frames)
    search = cmndf[:, tau_min:]
    for i in range(n_frames):
        row = search[i]
        below = np.flatnonzero(row < YIN_THRESHOLD)
        if below.size:
            k = below[0]
            while k + 1 < row.size and row[k + 1] < row[k]:
                k += 1
        else:
            k = int(np.argmin(row))
        best[i] = row[k]
        tau = float(k + tau_min)
        if 0 < k < row.size - 1:
            a, b, c = row[k - 1], row[k], row[k + 1]
            denom = a - 2 * b + c
            if denom > 0:
                tau += 0.5 * (a - c) / denom
        f0[i] = sample_rate / tau
    return f0, best


def prosody(
    audio: np.ndarray,
    sample_rate: int,
    *,
    t: float = 0.0,
    person_id: str = "unknown",
) -> VoiceObservation | None:
    """Prosodic features of one utterance, or None when the clip holds no voiced speech.

    Args:
        audio: the utterance's samples (any PCM `to_float_mono` accepts).
        sample_rate: in Hz, at least 4000.
        t: the observation's session time.
        person_id: who spoke.

    Raises:
        ValueError: a sample rate below 4000 Hz, or non-finite samples.
    """
    if sample_rate < 4000:
        raise ValueError(f"sample rate must be >= 4000 Hz, got {sample_rate}")
    samples = to_float_mono(audio)
    if not np.all(np.isfinite(samples)):
        raise ValueError("audio contains non-finite samples")
    length = round(FRAME_S * sample_rate)
    hop = round(HOP_S * sample_rate)
    frames = _frames(samples - samples.mean(), length, hop)
    rms = np.sqrt(np.mean(frames**2, axis=1))
    level_db = 20 * np.log10(np.maximum(rms, 1e-10))
    threshold = max(SILENCE_FLOOR_DB, float(level_db.max()) - SILENCE_BELOW_PEAK_DB)
    active = level_db > threshold
    if not active.any():
        return None

    f0, periodicity = yin_pitch(frames, sample_rate)
    voiced = active & (periodicity < VOICED_MAX_CMNDF) & (f0 >= F0_MIN_HZ) & (f0 <= F0_MAX_HZ)
    if voiced.sum() < 3:
        return None
    pitches = f0[voiced]
    median = float(np.median(pitches))
    pitches = pitches[(pitches > median / 1.6) & (pitches < median * 1.6)]

    energy_db = 10 * math.log10(float(np.mean(rms[active] ** 2)))
    first, last = np.flatnonzero(active)[[0, -1]]
    duration_s = float((last - first) * HOP_S + FRAME_S)

    kernel = np.hanning(7)
    smooth = np.convolve(level_db, kernel / kernel.sum(), mode="same")
    peaks, _ = find_peaks(
        smooth,
        prominence=NUCLEUS_DIP_DB,
        distance=max(1, int(NUCLEUS_MIN_GAP_S / HOP_S)),
    )
    nuclei = [p for p in peaks if voiced[max(0, p - 2) : p + 3].any() and smooth[p] > threshold]
    speaking_s = float(active.sum() * HOP_S)
    speech_rate = len(nuclei) / max(speaking_s, FRAME_S)

    return VoiceObservation(
        t=t,
        person_id=person_id,
        pitch_hz=float(np.mean(pitches)),
        pitch_std_hz=float(np.std(pitches)),
        energy_db=float(energy_db),
        speech_rate=float(speech_rate),
        duration_s=duration_s,
        confidence=float(np.clip(voiced.sum() / max(active.sum(), 1), 0.0, 1.0)),
    )


class VoiceAffectEstimator:
    """A turn's voice clips -> arousal, relative to the user's own voice."""

    modality = "voice"
    feature_dim = 8

    def __init__(self, *, baseline_seconds: float = 20.0) -> None:
        # Clips count by their length: one long utterance says more than a short one.
        self.baseline = NeutralBaseline(VOICE_PRIOR, frames=baseline_seconds, prior_weight=3.0)

    def read(self, frames: Sequence[VoiceObservation], user_id: str) -> ModalityReading | None:
        values, confidences = clean_frames(frames, "voice", VOICE_FEATURES, VOICE_RANGES)
        if values.shape[0] == 0:
            return None
        reference = self.baseline.baseline(user_id)
        seconds = np.maximum(values[:, VOICE_FEATURES.index("duration_s")], 0.05)
        self.baseline.absorb(user_id, values, amounts=seconds)
        mean = np.average(values, axis=0, weights=confidences * seconds)
        z = self.deviation(mean, reference)
        arousal = self.arousal_of(z)
        probs = probs_from_va(0.0, arousal, valence_weight=0.0)
        affect = make_affect(probs, 0.0, arousal, 0.8 * turn_confidence(confidences, 1.0), "voice")
        absolute = np.array(
            [
                math.log2(mean[0] / VOICE_PRIOR[0]) / 0.5,
                (mean[2] - VOICE_PRIOR[2]) / 8.0,
                (mean[3] - VOICE_PRIOR[3]) / 1.5,
                math.log1p(mean[4]) - 1.0,
            ]
        )
        return ModalityReading(
            affect=affect, features=np.concatenate([z, absolute]).astype(np.float32)
        )

    @staticmethod
    def deviation(mean: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """(pitch, pitch variability, loudness, rate) relative to the user, in typical-change units.

        Pitch in quarter octaves, variability as a log ratio, loudness per 6 dB,
        rate per 1.2 syllables/s.
        """
        pitch = math.log2(mean[0] / reference[0]) / 0.25
        variability = math.log((mean[1] + 5.0) / (reference[1] + 5.0)) / 0.5
        loudness = (mean[2] - reference[2]) / 6.0
        rate = (mean[3] - reference[3]) / 1.2
        return np.array([pitch, variability, loudness, rate])

    @staticmethod
    def arousal_of(z: np.ndarray) -> float:
        return math.tanh(0.4 * z[0] + 0.15 * z[1] + 0.35 * z[2] + 0.3 * z[3])
