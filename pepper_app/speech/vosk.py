"""Vosk (Kaldi) on a local model directory; the `vosk` package is imported when built."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pepper_app.core.errors import ConfigError
from pepper_app.speech.types import SAMPLE_RATE, Recogniser, Transcript

WHERE = "[listen]"


class VoskRecogniser(Recogniser):
    """A `KaldiRecognizer` per utterance; confidence is the mean word confidence.

    Raises:
        ConfigError: the model directory is not an unpacked Vosk model, or vosk is
            not installed.
    """

    engine = "vosk"

    def __init__(self, model_dir: Path) -> None:
        if not model_dir.is_dir() or not (model_dir / "conf").is_dir():
            raise ConfigError(
                WHERE,
                "model",
                str(model_dir),
                "for engine 'vosk' an unpacked Vosk model directory (with conf/)",
            )
        try:
            import vosk
        except ImportError as exc:
            raise ConfigError(
                WHERE, "engine", "vosk", "the vosk package (pip install vosk) and a model directory"
            ) from exc
        vosk.SetLogLevel(-1)
        self._vosk = vosk
        self._model = vosk.Model(str(model_dir))
        self._recogniser: Any = None

    def start(self) -> None:
        self._recogniser = self._vosk.KaldiRecognizer(self._model, SAMPLE_RATE)
        self._recogniser.SetWords(True)

    def feed(self, pcm: bytes) -> None:
        if self._recogniser is None:
            self.start()
        self._recogniser.AcceptWaveform(pcm)

    def partial(self) -> str:
        if self._recogniser is None:
            return ""
        return str(json.loads(self._recogniser.PartialResult()).get("partial", ""))

    def finish(self) -> Transcript:
        if self._recogniser is None:
            return Transcript("", 0.0, self.engine)
        result = json.loads(self._recogniser.FinalResult())
        self._recogniser = None
        text = str(result.get("text", "")).strip()
        words = result.get("result") or []
        confidence = sum(float(w.get("conf", 0.0)) for w in words) / len(words) if words else 0.0
        return Transcript(text, confidence if text else 0.0, self.engine)
