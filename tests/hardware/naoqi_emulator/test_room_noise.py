"""The emulator's room noise at a stated SNR: measured on the microphone's mixed frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hardware.naoqi_emulator.emulator import NaoqiEmulator
from hardware.naoqi_emulator.voice import Microphone
from pepper_app.cli.main import main
from pepper_app.speech import synth

SENTENCE = "I went to the coast last summer."
FRAME = 2720
needs_espeak = pytest.mark.skipif(not synth.available(), reason="espeak-ng is not installed")


def _frames(mic: Microphone, samples: int) -> np.ndarray:
    out = [np.frombuffer(mic.frame(FRAME), "<i2") for _ in range(math.ceil(samples / FRAME))]
    return np.concatenate(out)[:samples].astype(np.float64)


def _db(power: float) -> float:
    return 10 * math.log10(power)


@needs_espeak
@pytest.mark.parametrize("snr_db", [0.0, 10.0, 30.0])
def test_the_noise_is_the_stated_snr_below_the_utterance_and_stays_in_the_silence(
    snr_db: float,
) -> None:
    mic = Microphone(seed=1, snr_db=snr_db)
    lead = _frames(mic, FRAME * 3)  # before anyone speaks: the reference level
    speech = np.frombuffer(synth.render(SENTENCE, synth.Voice()), "<i2").astype(np.float64)
    mic.say(SENTENCE, synth.Voice())
    mixed = _frames(mic, speech.size + 16000)  # the utterance, then 1 s of silence
    assert not mic.busy()
    speech_db = _db(float(np.mean(speech**2)))
    noise_db = _db(float(np.mean((mixed[: speech.size] - speech) ** 2)))
    assert abs(speech_db - noise_db - snr_db) < 0.5, (speech_db, noise_db)
    silence_db = _db(float(np.mean(mixed[speech.size :] ** 2)))
    assert abs(speech_db - silence_db - snr_db) < 0.5, (speech_db, silence_db)
    assert abs(_db(2500.0**2) - _db(float(np.mean(lead**2))) - snr_db) < 0.5


def test_the_noise_is_seeded_and_off_by_default() -> None:
    a, b, c = (Microphone(seed=s, snr_db=10.0) for s in (7, 7, 8))
    first = _frames(a, 8000)
    assert np.array_equal(first, _frames(b, 8000))
    assert not np.array_equal(first, _frames(c, 8000))
    faint = _frames(Microphone(seed=7), 8000)
    assert np.sqrt(np.mean(faint**2)) < 40 < np.sqrt(np.mean(first**2))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, -20.5, 80.5])
def test_absurd_snrs_are_refused_by_the_emulator_and_the_cli(
    bad: float, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ValueError, match="room noise SNR"):
        NaoqiEmulator(room_noise_snr_db=bad)
    emulator = NaoqiEmulator(room_noise_snr_db=10.0)
    with pytest.raises(ValueError, match="room noise SNR"):
        emulator.room_noise_snr_db = bad
    assert emulator.room_noise_snr_db == 10.0
    emulator.room_noise_snr_db = None
    assert emulator.microphone.snr_db is None
    assert main(["emulate", f"--room-noise-snr-db={bad}"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--room-noise-snr-db" in err and len(err.splitlines()) == 1
