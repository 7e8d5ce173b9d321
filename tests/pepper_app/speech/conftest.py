"""Fixtures: espeak-ng renderings, the domain language model, a tiny random Whisper.

SENTENCES are verbatim in the text the domain LM is built from (in-domain);
HELD_OUT_FILE holds everyday sentences that share no phrase with that text
(`test_speech` checks it), the honest measure of words the robot was not
written to expect.
"""

from __future__ import annotations

import json
import string
from pathlib import Path

import pytest

from pepper_app.speech import synth

HELD_OUT_FILE = Path(__file__).with_name("held_out_sentences.txt")
EXTRA_HELD_OUT_FILE = Path(__file__).with_name("extra_held_out_sentences.txt")
LONG_HELD_OUT_FILE = Path(__file__).with_name("long_held_out_sentences.txt")
"""Held-out sentences of 5-6 s (the latency target's longest utterances)."""
DEV_FILE = Path(__file__).with_name("dev_sentences.txt")
"""Sentences for tuning the listening path (never reported as held out)."""

SENTENCES = (
    "I went to the coast last summer.",
    "My parents live in the countryside.",
    "My colleagues threw me a surprise party, it was great!",
)


def needs_espeak() -> None:
    if not synth.available():
        pytest.skip("espeak-ng is not installed (apt-get install espeak-ng)")


@pytest.fixture(scope="session")
def speech() -> dict[str, bytes]:
    """Each of SENTENCES rendered by the default voice, padded with 0.5 s of silence."""
    needs_espeak()
    pad = bytes(16000)
    return {s: pad + synth.render(s) + pad for s in SENTENCES}


def sentences_of(path: Path) -> list[str]:
    """The sentences of a sentence file, one a line, in file order."""
    lines = path.read_text(encoding="utf-8").splitlines()
    return [line.strip() for line in lines if line.strip()]


def held_out_sentences() -> list[str]:
    """The sentences of HELD_OUT_FILE, one a line, in file order."""
    return sentences_of(HELD_OUT_FILE)


@pytest.fixture(scope="session")
def held_out_speech() -> dict[str, bytes]:
    """Each held-out sentence rendered by the default voice, padded with 0.5 s of silence."""
    needs_espeak()
    pad = bytes(16000)
    return {s: pad + synth.render(s) + pad for s in held_out_sentences()}


@pytest.fixture(scope="session")
def domain_lm(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pepper_app.session.listening import domain_texts
    from pepper_app.speech.ngram_lm import build_lm

    out = tmp_path_factory.mktemp("lm")
    build_lm(domain_texts(), out)
    return out


@pytest.fixture(scope="session")
def tiny_whisper(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A randomly initialised two-layer Whisper and its processor, saved locally."""
    import torch
    from transformers import (
        WhisperConfig,
        WhisperFeatureExtractor,
        WhisperForConditionalGeneration,
        WhisperProcessor,
        WhisperTokenizer,
    )

    out = tmp_path_factory.mktemp("whisper")
    letters = list(string.ascii_lowercase)
    specials = [
        "<|endoftext|>",
        "<|startoftranscript|>",
        "<|en|>",
        "<|transcribe|>",
        "<|notimestamps|>",
    ]
    vocab = {t: i for i, t in enumerate([*letters, *("Ġ" + c for c in letters), *specials])}
    (out / "vocab.json").write_text(json.dumps(vocab))
    (out / "merges.txt").write_text("#version: 0.2\n")
    tokenizer = WhisperTokenizer(
        str(out / "vocab.json"), str(out / "merges.txt"), additional_special_tokens=specials[1:]
    )

    def ids(token: str) -> int:
        return int(tokenizer.convert_tokens_to_ids(token))  # type: ignore[arg-type]

    config = WhisperConfig(
        vocab_size=len(tokenizer),
        num_mel_bins=80,
        d_model=32,
        encoder_layers=1,
        decoder_layers=1,
        encoder_attention_heads=2,
        decoder_attention_heads=2,
        encoder_ffn_dim=64,
        decoder_ffn_dim=64,
        max_target_positions=64,
        decoder_start_token_id=ids("<|startoftranscript|>"),
        eos_token_id=ids("<|endoftext|>"),
        pad_token_id=ids("<|endoftext|>"),
        bos_token_id=ids("<|endoftext|>"),
    )
    torch.manual_seed(0)
    WhisperForConditionalGeneration(config).save_pretrained(out)
    WhisperProcessor(WhisperFeatureExtractor(feature_size=80), tokenizer).save_pretrained(out)
    return out
