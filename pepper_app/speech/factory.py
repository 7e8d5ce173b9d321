"""`[listen]` -> a recogniser, built (and its model loaded) before any session starts."""

from __future__ import annotations

from pathlib import Path

from pepper_app.speech.config import ListenConfig
from pepper_app.speech.ngram_lm import DICT_NAME, lm_file
from pepper_app.speech.types import Recogniser


def domain_lm(config: ListenConfig) -> tuple[Path, Path] | None:
    """(language model, dictionary) of `config.lm_dir` when it is wanted and present."""
    if not config.domain_lm:
        return None
    lm = lm_file(config.lm_dir)
    dictionary = config.lm_dir / DICT_NAME
    return (lm, dictionary) if lm is not None and dictionary.is_file() else None


def build_recogniser(config: ListenConfig) -> Recogniser | None:
    """The engine `config.engine` names, loaded; None for "wordspot".

    Whisper: a CTranslate2 directory (or none: the wheel's tiny.en) runs on
    faster-whisper; a transformers directory (config.json and weights, no
    model.bin) on transformers.

    Raises:
        ConfigError: the engine's package or model directory is missing, naming
            the engine and what to install.
    """
    config.validate()
    if config.engine == "wordspot":
        return None
    if config.engine == "whisper":
        from pepper_app.speech.fast_whisper import FasterWhisperRecogniser, is_ctranslate2_dir

        model = config.model
        if (
            model is not None
            and (model / "config.json").is_file()
            and not is_ctranslate2_dir(model)
        ):
            from pepper_app.speech.whisper import WhisperRecogniser

            return WhisperRecogniser(model, language=config.language)
        return FasterWhisperRecogniser(
            model,
            language=config.language,
            cpu_threads=config.cpu_threads,
            beam_size=config.beam_size,
        )
    if config.engine == "vosk":
        from pepper_app.speech.vosk import VoskRecogniser

        assert config.model is not None
        return VoskRecogniser(config.model)
    from pepper_app.speech.sphinx import PocketsphinxRecogniser

    lm = domain_lm(config)
    return PocketsphinxRecogniser(
        config.model,
        lm=lm[0] if lm else None,
        dictionary=lm[1] if lm else None,
        second_pass=config.second_pass,
    )
