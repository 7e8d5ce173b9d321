"""Synthetic speech with espeak-ng, for the emulator's simulated people and the tests.

`render(text, voice)` runs the `espeak-ng` program (Debian package espeak-ng) and
returns 16 kHz mono PCM. A `Voice` is an espeak-ng voice name plus speaking rate
(words per minute) and pitch (0-99); `voice_for(persona, arousal)` gives each
persona its own voice, faster and higher when aroused, so the audio carries the
prosody the voice affect estimator reads. US English voices suit the en-us
acoustic model pocketsphinx ships.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from pepper_app.core.errors import PepperAppError
from pepper_app.speech.wav import to_pcm16

ESPEAK = "espeak-ng"


class SynthesisUnavailable(PepperAppError):
    """espeak-ng is not installed or failed."""

    exit_code = 3


DEFAULT_VOICE = "en-us+f2"


@dataclass(frozen=True)
class Voice:
    """An espeak-ng voice: its name, speaking rate (words per minute) and pitch (0..99)."""

    name: str = DEFAULT_VOICE
    rate_wpm: int = 150
    pitch: int = 50


PERSONA_VOICES: dict[str, str] = {
    "enthusiast": "en-us+f3",
    "introvert": "en-us+f2",
    "skeptic": "en-us+m1",
    "empath": "en-us+f1",
    "grump": "en-us+m7",
}


def available() -> bool:
    """Whether espeak-ng can be run."""
    return shutil.which(ESPEAK) is not None


def voice_for(persona: str, arousal: float) -> Voice:
    """The persona's voice, rate and pitch rising with arousal in [-1, 1]."""
    a = max(-1.0, min(1.0, arousal))
    name = PERSONA_VOICES.get(persona, DEFAULT_VOICE)
    return Voice(name, rate_wpm=round(150 + 25 * a), pitch=round(50 + 20 * a))


def render(text: str, voice: Voice = Voice()) -> bytes:
    """`text` spoken by `voice` as 16 kHz mono PCM.

    Raises:
        SynthesisUnavailable: espeak-ng is missing or failed.
    """
    if not available():
        raise SynthesisUnavailable(f"{ESPEAK} is not installed (apt-get install espeak-ng)")
    from scipy.io import wavfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "speech.wav"
        command = [ESPEAK, "-v", voice.name, "-s", str(voice.rate_wpm), "-p", str(voice.pitch)]
        try:
            subprocess.run(
                [*command, "-w", str(out), "--", text], check=True, capture_output=True, timeout=30
            )
            rate, data = wavfile.read(out)
        except (OSError, ValueError, subprocess.SubprocessError) as exc:
            raise SynthesisUnavailable(f"{ESPEAK} failed on {text!r}: {exc}") from exc
    return to_pcm16(data, int(rate))
