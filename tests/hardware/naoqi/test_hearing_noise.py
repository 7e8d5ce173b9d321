"""Hearing in a noisy room: the emulator's person speaks over seeded white room noise at
10 dB SNR, and the backend's endpointer (the default `[listen]` settings and engine) still
hears each sentence end, so the transcripts come back.

With the VAD's loosest modes (pocketsphinx's default, and this project's before `vad_mode`)
nearly every noise frame counts as speech, the first utterance never ends, and this test
times out waiting for the first Heard: a robot in a noisy room was deaf. Each sentence must
come back as its own Heard (a missed end runs two sentences into one)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from hardware.naoqi.robot import NaoqiRobot
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from pepper_app.core.clock import WallClock
from pepper_app.core.events import Heard
from pepper_app.speech import synth
from pepper_app.speech.config import ListenConfig
from pepper_app.speech.wer import word_error_rate

pytestmark = pytest.mark.skipif(
    not synth.available(), reason="espeak-ng is not installed (apt-get install espeak-ng)"
)

HELD_OUT = Path(__file__).parents[2] / "pepper_app" / "speech" / "held_out_sentences.txt"
SENTENCES = tuple(line.strip() for line in HELD_OUT.read_text().splitlines() if line.strip())[:3]
SNR_DB = 10.0
SPEED = 3.0
# Three sentences: a loose bound that a deaf or cross-talking path fails (bench_stt measures).
NOISY_WER_BOUND = 0.7


def _hear(snr_db: float | None, make_config: Any, event_log: Any) -> list[tuple[str, str]]:
    """The (sentence, transcript) pairs heard through the emulator at `snr_db` (None: clean)."""
    with NaoqiEmulator(speed=SPEED, room_noise_snr_db=snr_db, noise_seed=0) as emulator:
        robot = NaoqiRobot(
            make_config(emulator.url, min_confidence=0.0), WallClock(), listen=ListenConfig()
        )
        robot.connect()
        try:
            emulator.person_arrives(1)
            log = event_log(robot)
            robot.listen(None)
            pairs = []
            for count, sentence in enumerate(SENTENCES, 1):
                emulator.person_says(sentence, person_id=1)
                heard = log.wait_event(Heard, count)[-1]
                assert heard.engine == ListenConfig().engine
                pairs.append((sentence, heard.text))
            robot.stop_listening()
            return pairs
        finally:
            robot.disconnect()


def test_the_person_is_heard_over_10_db_room_noise(make_config: Any, event_log: Any) -> None:
    began = time.monotonic()
    noisy = _hear(SNR_DB, make_config, event_log)
    clean = _hear(None, make_config, event_log)
    noisy_wer, clean_wer = word_error_rate(noisy), word_error_rate(clean)
    took = time.monotonic() - began
    print(f"WER clean {clean_wer:.3f}, {SNR_DB:g} dB {noisy_wer:.3f} ({took:.1f} s)")
    print("clean", clean)
    print("noisy", noisy)
    assert all(text.strip() for _, text in noisy), noisy
    assert noisy_wer <= NOISY_WER_BOUND, noisy
    assert clean_wer < noisy_wer, (clean, noisy)
