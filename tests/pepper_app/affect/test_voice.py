"""Voice: prosody from raw audio (synthetic signals and espeak-ng speech) -> arousal."""

from __future__ import annotations

import logging
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pepper_app.affect.voice import VoiceAffectEstimator, prosody, read_wav
from pepper_app.core.errors import DataError
from pepper_app.core.observations import VoiceObservation

SR = 16000


def tone(f0: float, seconds: float = 1.0, amplitude: float = 0.1) -> np.ndarray:
    """A voiced-like harmonic tone (fundamental plus two weaker harmonics)."""
    t = np.arange(int(seconds * SR)) / SR
    wave = sum(np.sin(2 * np.pi * f0 * k * t) / k for k in (1, 2, 3))
    return amplitude * wave / np.max(np.abs(wave))


def syllables(rate_hz: float, seconds: float = 3.0, f0: float = 180.0) -> np.ndarray:
    """A tone whose loudness pulses `rate_hz` times a second, like syllable nuclei."""
    t = np.arange(int(seconds * SR)) / SR
    envelope = np.abs(np.sin(np.pi * rate_hz * t)) ** 2
    return tone(f0, seconds) * envelope


def test_pitch_of_a_harmonic_tone() -> None:
    for f0 in (110.0, 220.0, 330.0):
        obs = prosody(tone(f0), SR)
        assert obs is not None
        assert obs.pitch_hz == pytest.approx(f0, rel=0.02)
        assert obs.pitch_std_hz < 3.0


def test_energy_in_dbfs() -> None:
    t = np.arange(SR) / SR
    obs = prosody(0.1 * np.sin(2 * np.pi * 200 * t), SR)
    assert obs is not None
    assert obs.energy_db == pytest.approx(20 * math.log10(0.1 / math.sqrt(2)), abs=0.3)
    louder = prosody(0.4 * np.sin(2 * np.pi * 200 * t), SR)
    assert louder is not None and louder.energy_db == pytest.approx(obs.energy_db + 12.04, abs=0.3)


def test_speech_rate_counts_energy_peaks() -> None:
    for rate in (2.5, 4.0, 6.0):
        obs = prosody(syllables(rate), SR)
        assert obs is not None
        assert obs.speech_rate == pytest.approx(rate, rel=0.15)
        assert obs.duration_s == pytest.approx(3.0, abs=0.1)


def test_silence_and_noise_have_no_voice() -> None:
    assert prosody(np.zeros(SR), SR) is None
    noise = np.random.default_rng(0).normal(0.0, 0.1, SR)
    assert prosody(noise, SR) is None


def test_int16_stereo_audio_is_accepted() -> None:
    pcm = (tone(200.0) * 32767).astype(np.int16)
    obs = prosody(np.stack([pcm, pcm], axis=1), SR)
    assert obs is not None and obs.pitch_hz == pytest.approx(200.0, rel=0.02)


def test_bad_audio_raises_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="sample rate"):
        prosody(tone(200.0), 1000)
    with pytest.raises(ValueError, match="non-finite"):
        prosody(np.full(SR, np.nan), SR)
    broken = tmp_path / "broken.wav"
    broken.write_bytes(b"RIFF\x00\x00not really a wav")
    with pytest.raises(DataError, match=r"broken\.wav"):
        read_wav(broken)


def voice(pitch: float, energy: float, rate: float) -> VoiceObservation:
    return VoiceObservation(0.0, "p", pitch, 25.0, energy, rate, 2.0)


def test_arousal_is_relative_to_the_users_own_voice() -> None:
    est = VoiceAffectEstimator(baseline_seconds=10.0)
    # A high, loud, fast voice at rest: after the baseline it no longer reads excited.
    first = est.read([voice(260.0, -14.0, 5.8)] * 5, "loud")
    later = est.read([voice(260.0, -14.0, 5.8)], "loud")
    assert first is not None and later is not None
    assert first.affect.arousal > 0.5
    assert abs(later.affect.arousal) < 0.1
    calmer = est.read([voice(230.0, -20.0, 4.5)], "loud")
    assert calmer is not None and calmer.affect.arousal < -0.3


def test_bad_voice_frames_are_ignored_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        reading = VoiceAffectEstimator().read(
            [voice(math.nan, -20.0, 4.0), voice(2000.0, -20.0, 4.0), voice(180.0, -20.0, 4.0)], "p"
        )
    assert reading is not None and np.all(np.isfinite(reading.features))
    assert "pitch_hz = nan" in caplog.text and "pitch_hz = 2000.0" in caplog.text


ESPEAK = shutil.which("espeak-ng")
SENTENCE = "I went to the market this morning and bought fresh bread and apples for the picnic."


def speak(path: Path, speed: int, pitch: int, amplitude: int) -> Path:
    cmd = [ESPEAK or "espeak-ng", "-w", str(path), "-s", str(speed), "-p", str(pitch)]
    subprocess.run([*cmd, "-a", str(amplitude), SENTENCE], check=True, capture_output=True)
    return path


@pytest.mark.skipif(ESPEAK is None, reason="espeak-ng not installed (apt-get install espeak-ng)")
def test_excited_synthesised_speech_reads_higher_arousal_than_calm(tmp_path: Path) -> None:
    calm_audio, calm_sr = read_wav(speak(tmp_path / "calm.wav", 120, 25, 50))
    excited_audio, excited_sr = read_wav(speak(tmp_path / "excited.wav", 240, 85, 180))
    calm = prosody(calm_audio, calm_sr, person_id="calm")
    excited = prosody(excited_audio, excited_sr, person_id="excited")
    assert calm is not None and excited is not None
    assert excited.pitch_hz > calm.pitch_hz * 1.3
    assert excited.energy_db > calm.energy_db + 6.0
    assert excited.speech_rate > calm.speech_rate
    assert excited.duration_s < calm.duration_s
    assert 60.0 < calm.pitch_hz < 400.0 and 2.0 < calm.speech_rate < 8.0
    est = VoiceAffectEstimator()
    calm_reading = est.read([calm], "visitor-1")
    excited_reading = est.read([excited], "visitor-2")
    assert calm_reading is not None and excited_reading is not None
    assert excited_reading.affect.arousal > calm_reading.affect.arousal + 0.5
    assert calm_reading.affect.arousal < 0 < excited_reading.affect.arousal
