"""pocketsphinx 5: the default engine, offline with the model its PyPI wheel ships.

Audio is decoded while it arrives (`process_raw` per chunk), so a transcript is
ready almost as soon as the speech ends, and the running hypothesis is the
partial. Confidence is the mean posterior of the recognised words (fillers and
silences left out). A domain language model from `pepper-app listen build-lm`
replaces the general one when given.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pepper_app.core.errors import ConfigError
from pepper_app.speech.types import SAMPLE_RATE, Recogniser, Transcript

WHERE = "[listen]"
INSTALL = "pip install 'pocketsphinx>=5,<6' (its wheel ships the en-us model)"


def import_pocketsphinx() -> Any:
    """The pocketsphinx module, or a ConfigError saying how to install it."""
    try:
        import pocketsphinx
    except ImportError as exc:
        raise ConfigError(
            WHERE, "engine", "pocketsphinx", f"the pocketsphinx package: {INSTALL}"
        ) from exc
    return pocketsphinx


class PocketsphinxRecogniser(Recogniser):
    """A pocketsphinx `Decoder` at 16 kHz.

    Args:
        model: an acoustic model directory instead of the wheel's en-us one.
        lm: an n-gram language model (ARPA or binary) instead of the general one.
        dictionary: the pronunciation dictionary that goes with `lm`.
        second_pass: run pocketsphinx's flat-lexicon second pass at the end of each
            utterance (`fwdflat`): a few errors fewer, a finish many times slower.

    Raises:
        ConfigError: pocketsphinx is not installed, or a given file is missing.
    """

    engine = "pocketsphinx"

    def __init__(
        self,
        model: Path | None = None,
        lm: Path | None = None,
        dictionary: Path | None = None,
        *,
        second_pass: bool = True,
    ) -> None:
        ps = import_pocketsphinx()
        options: dict[str, Any] = {
            "samprate": SAMPLE_RATE,
            "loglevel": "FATAL",
            "fwdflat": second_pass,
        }
        for field, path, key in (
            ("model", model, "hmm"),
            ("lm_dir", lm, "lm"),
            ("lm_dir", dictionary, "dict"),
        ):
            if path is None:
                continue
            if not path.exists():
                raise ConfigError(WHERE, field, str(path), f"an existing pocketsphinx {key} path")
            options[key] = str(path)
        try:
            self._decoder = ps.Decoder(**options)
        except (RuntimeError, ValueError) as exc:
            raise ConfigError(
                WHERE, "model", str(model), f"a loadable pocketsphinx model ({exc})"
            ) from exc
        self._logmath = self._decoder.get_logmath()
        self.domain_lm = lm
        self._started = False

    def start(self) -> None:
        if self._started:
            self._decoder.end_utt()
        self._decoder.start_utt()
        self._started = True

    def feed(self, pcm: bytes) -> None:
        if not self._started:
            self.start()
        if pcm:
            self._decoder.process_raw(pcm, False, False)

    def partial(self) -> str:
        hyp = self._decoder.hyp() if self._started else None
        return hyp.hypstr if hyp is not None else ""

    def finish(self) -> Transcript:
        if not self._started:
            return Transcript("", 0.0, self.engine)
        self._decoder.end_utt()
        self._started = False
        hyp = self._decoder.hyp()
        text = hyp.hypstr.strip() if hyp is not None else ""
        posteriors = [
            float(seg.prob)
            for seg in self._decoder.seg()
            if not (seg.word.startswith(("<", "[")) or seg.word == "")
        ]
        confidence = sum(posteriors) / len(posteriors) if posteriors and text else 0.0
        return Transcript(text, max(0.0, min(1.0, confidence)), self.engine)
