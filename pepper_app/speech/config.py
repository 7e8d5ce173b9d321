"""`[listen]`: which speech-to-text engine hears the person, and how speech is end-pointed.

    engine   "pocketsphinx" (default: the PyPI wheel ships an en-us model),
             "whisper" (a local Hugging Face Whisper directory in `model`),
             "vosk" (a local Vosk model directory in `model`),
             "wordspot" (no engine: the robot's own recogniser spots words)
    model    the model directory whisper and vosk need; for pocketsphinx an
             optional acoustic model directory instead of the wheel's
    lm_dir   a domain language model built by `pepper-app listen build-lm`; used
             by pocketsphinx when `domain_lm` is true and the directory holds one

Times are seconds of audio. Speech starts and ends where pocketsphinx's
endpointer says (`vad_window_s`, `vad_ratio` of voiced frames in the window);
utterances shorter than `min_speech_s` are dropped as noise, longer than
`max_utterance_s` are cut. After the robot stops talking, `self_hearing_tail_s`
more of audio is ignored (echo, the end of its own sentence). `second_pass`
runs pocketsphinx's second decoding pass when an utterance ends: off by default,
since it multiplies the end-of-speech -> transcript latency for a small gain.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from pepper_app.core.errors import ConfigError
from pepper_app.core.tables import check_range

Engine = Literal["pocketsphinx", "whisper", "vosk", "wordspot"]
ENGINES: tuple[str, ...] = ("pocketsphinx", "whisper", "vosk", "wordspot")
DEFAULT_LM_DIR = Path("runs/lm")
WHERE = "[listen]"


@dataclass(frozen=True)
class ListenConfig:
    """How the robot listens to free speech (see the module docstring)."""

    engine: Engine = "pocketsphinx"
    model: Path | None = None
    lm_dir: Path = DEFAULT_LM_DIR
    domain_lm: bool = True
    language: str = "en"
    vad_window_s: float = 0.3
    vad_ratio: float = 0.9
    min_speech_s: float = 0.25
    max_utterance_s: float = 20.0
    self_hearing_tail_s: float = 0.4
    partial_every_s: float = 0.3
    second_pass: bool = False

    def validate(self) -> None:
        if self.engine not in ENGINES:
            raise ConfigError(WHERE, "engine", self.engine, "one of " + ", ".join(ENGINES))
        if self.engine in ("whisper", "vosk") and self.model is None:
            raise ConfigError(
                WHERE,
                "model",
                None,
                f"a local {self.engine} model directory when engine = {self.engine!r}",
            )
        check_range(WHERE, "vad_window_s", self.vad_window_s, 0.03, 3.0)
        check_range(WHERE, "vad_ratio", self.vad_ratio, 0.05, 1.0)
        check_range(WHERE, "min_speech_s", self.min_speech_s, 0.0, 10.0)
        check_range(WHERE, "max_utterance_s", self.max_utterance_s, 1.0, 120.0)
        check_range(WHERE, "self_hearing_tail_s", self.self_hearing_tail_s, 0.0, 10.0)
        check_range(WHERE, "partial_every_s", self.partial_every_s, 0.05, 10.0)
        if not self.language.strip():
            raise ConfigError(WHERE, "language", self.language, "a language code such as 'en'")
