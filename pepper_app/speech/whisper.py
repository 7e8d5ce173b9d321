"""Whisper through transformers, from a local checkpoint directory (never the hub).

Any directory `WhisperForConditionalGeneration.save_pretrained` and
`WhisperProcessor.save_pretrained` wrote works (openai/whisper-tiny.en copied to
the robot's laptop, or a fine-tuned one). Whisper decodes a whole utterance at
once, so it gives no partial hypotheses; the utterance is cut at 30 s, the
window the model was trained on. Confidence is the geometric mean probability
of the generated tokens.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from pepper_app.core.errors import ConfigError
from pepper_app.speech.types import SAMPLE_RATE, Recogniser, Transcript

WHERE = "[listen]"
WINDOW_S = 30.0


class WhisperRecogniser(Recogniser):
    """A local Whisper checkpoint on the CPU (or `device`).

    Args:
        model_dir: a directory holding the model and its processor.
        language: a language code the checkpoint knows ("en"); ignored by
            English-only checkpoints.
        max_new_tokens: cap on generated tokens per utterance.

    Raises:
        ConfigError: the directory is missing or holds no loadable Whisper
            checkpoint and processor.
    """

    engine = "whisper"

    def __init__(
        self, model_dir: Path, language: str = "en", max_new_tokens: int = 96, device: str = "cpu"
    ) -> None:
        if not model_dir.is_dir() or not (model_dir / "config.json").is_file():
            raise ConfigError(
                WHERE,
                "model",
                str(model_dir),
                "for engine 'whisper' a local Whisper checkpoint directory (config.json, weights, "
                "processor files, as save_pretrained writes them; nothing is downloaded)",
            )
        try:
            import torch
            from transformers import WhisperForConditionalGeneration, WhisperProcessor
        except ImportError as exc:
            raise ConfigError(
                WHERE,
                "engine",
                "whisper",
                "torch and transformers for engine 'whisper' (pip install transformers)",
            ) from exc
        try:
            self._processor: Any = WhisperProcessor.from_pretrained(model_dir)
            model: Any = WhisperForConditionalGeneration.from_pretrained(model_dir)
            self._model: Any = model.to(device)
        except (OSError, ValueError, KeyError) as exc:
            raise ConfigError(
                WHERE,
                "model",
                str(model_dir),
                f"for engine 'whisper' a loadable Whisper checkpoint and processor ({exc})",
            ) from exc
        self._model.eval()
        self._torch = torch
        self._device = device
        limit = int(getattr(self._model.config, "max_target_positions", max_new_tokens))
        self._max_new_tokens = max(1, min(max_new_tokens, limit - 4))
        lang_to_id = getattr(self._model.generation_config, "lang_to_id", None) or {}
        multilingual = bool(getattr(self._model.generation_config, "is_multilingual", False))
        self._language = language if multilingual and f"<|{language}|>" in lang_to_id else None
        self._chunks: list[bytes] = []

    def start(self) -> None:
        self._chunks = []

    def feed(self, pcm: bytes) -> None:
        self._chunks.append(pcm)

    def finish(self) -> Transcript:
        pcm = b"".join(self._chunks)
        self._chunks = []
        if not pcm:
            return Transcript("", 0.0, self.engine)
        audio = np.frombuffer(pcm, "<i2").astype(np.float32) / 32768.0
        audio = audio[: int(WINDOW_S * SAMPLE_RATE)]
        features = self._processor(
            audio, sampling_rate=SAMPLE_RATE, return_tensors="pt"
        ).input_features.to(self._device)
        options: dict[str, Any] = {"max_new_tokens": self._max_new_tokens}
        if self._language is not None:
            options.update(language=self._language, task="transcribe")
        with self._torch.inference_mode():
            out = self._model.generate(
                features, return_dict_in_generate=True, output_scores=True, **options
            )
        text = self._processor.batch_decode(out.sequences, skip_special_tokens=True)[0].strip()
        return Transcript(text, _confidence(self._torch, out) if text else 0.0, self.engine)


def _confidence(torch: Any, out: Any) -> float:
    scores = getattr(out, "scores", None)
    if not scores:
        return 0.0
    chosen = out.sequences[0, -len(scores) :]
    logps = [
        float(torch.log_softmax(step[0].float(), dim=-1)[token])
        for step, token in zip(scores, chosen, strict=True)
    ]
    finite = [lp for lp in logps if math.isfinite(lp)]
    return math.exp(sum(finite) / len(finite)) if finite else 0.0
