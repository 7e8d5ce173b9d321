"""`pepper-app listen transcribe|build-lm`: offline speech-to-text from the command line.

Examples:
  pepper-app listen transcribe recording.wav
  pepper-app listen transcribe take2.wav --engine whisper --model ~/models/whisper-tiny --json
  pepper-app listen build-lm --out runs/lm

`transcribe` reads any PCM WAV (any rate, any channel count: averaged to mono
and resampled to 16 kHz) and prints what the `[listen]` engine (or `--engine`)
heard; with `--json` the last line is {"text", "engine", "seconds", ...}.
`build-lm` writes a domain language model of the conversation text the project
ships (the dialogue corpus, the robot's phrase banks, the simulator's utterance
bank) into DIR; pocketsphinx uses it with `--lm-dir DIR` or `[listen] domain_lm =
true` (lm_dir default runs/lm, built there on first use when missing). It lowers
the word error rate only on the project's own lines and raises it on everyday
speech, so it is off by default (docs/results.md, Speech-to-text). The default
engine is Whisper tiny.en (faster-whisper), pocketsphinx the light one.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pepper_app.session.listening import domain_texts, ensure_domain_lm

ENGINE_CHOICES = ("pocketsphinx", "whisper", "vosk")

if TYPE_CHECKING:
    pass


def add_parser(sub: Any) -> None:
    """Register `pepper-app listen transcribe|build-lm` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "listen",
        help="transcribe a WAV file; build the domain language model",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    actions = parser.add_subparsers(dest="listen_verb", metavar="ACTION")
    actions.required = True
    transcribe = actions.add_parser("transcribe", help="transcribe a WAV file")
    transcribe.add_argument("wav", type=Path, metavar="FILE.wav")
    transcribe.add_argument("--engine", choices=ENGINE_CHOICES, help="default: [listen] engine")
    transcribe.add_argument("--model", type=Path, metavar="DIR", help="model directory")
    transcribe.add_argument(
        "--lm-dir", type=Path, metavar="DIR", help="pocketsphinx: use the domain LM in DIR"
    )
    transcribe.add_argument(
        "--general", action="store_true", help="pocketsphinx: ignore the domain LM"
    )
    transcribe.add_argument("--config", type=Path, metavar="FILE", help="TOML configuration")
    transcribe.add_argument(
        "--json", action="store_true", help="print a one-line JSON summary last"
    )
    transcribe.set_defaults(handler=run)
    build = actions.add_parser("build-lm", help="build the domain language model")
    build.add_argument("--out", type=Path, default=Path("runs/lm"), metavar="DIR")
    build.add_argument(
        "--general-words",
        type=int,
        default=3000,
        metavar="N",
        help="most probable words of the general model mixed in (default 3000)",
    )
    build.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    build.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Transcribe audio files or build a speech language model, by sub-verb.

    Args:
        args: the parsed command line of `pepper-app listen`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: `--general-words` < 0.
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    if args.listen_verb == "build-lm":
        return _build(args)
    return _transcribe(args)


def _build(args: argparse.Namespace) -> int:
    from pepper_app.cli.output import emit_json
    from pepper_app.core.errors import UsageError
    from pepper_app.speech.ngram_lm import build_lm

    if args.general_words < 0:
        raise UsageError(f"--general-words {args.general_words}: expected a count >= 0")
    began = time.perf_counter()
    summary = build_lm(domain_texts(), args.out, general_words=args.general_words)
    print(
        f"domain LM in {args.out}: {summary.sentences} sentences, {summary.vocabulary} words, "
        f"{summary.ngrams[0]}/{summary.ngrams[1]}/{summary.ngrams[2]} 1/2/3-grams, "
        f"{summary.oov_words} words without a pronunciation left out"
        + ("" if summary.binary else " (binary form unavailable: ARPA only)")
    )
    if args.json:
        emit_json(
            {
                "out": str(args.out),
                "sentences": summary.sentences,
                "vocabulary": summary.vocabulary,
                "ngrams": list(summary.ngrams),
                "oov_words": summary.oov_words,
                "binary": summary.binary is not None,
                "seconds": round(time.perf_counter() - began, 3),
            }
        )
    return 0


def _transcribe(args: argparse.Namespace) -> int:
    from pepper_app.cli.output import emit_json
    from pepper_app.session.app_config import load_config
    from pepper_app.speech.factory import build_recogniser, domain_lm
    from pepper_app.speech.types import BYTES_PER_SAMPLE, SAMPLE_RATE
    from pepper_app.speech.wav import read_speech_wav

    listen = load_config(args.config).listen
    changes: dict[str, Any] = {}
    if args.engine is not None:
        changes["engine"] = args.engine
        if args.engine != listen.engine and args.model is None:
            changes["model"] = None
    if args.model is not None:
        changes["model"] = args.model
    if args.lm_dir is not None:
        changes["lm_dir"] = args.lm_dir
        changes["domain_lm"] = True
    if args.general:
        changes["domain_lm"] = False
    listen = replace(listen, **changes)
    if listen.engine == "wordspot":
        listen = replace(listen, engine="pocketsphinx")
    pcm = read_speech_wav(args.wav)
    ensure_domain_lm(listen, sys.stderr)
    recogniser = build_recogniser(listen)
    assert recogniser is not None
    began = time.perf_counter()
    transcript = recogniser.transcribe(pcm)
    seconds = time.perf_counter() - began
    print(transcript.text)
    if args.json:
        lm = domain_lm(listen) if listen.engine == "pocketsphinx" else None
        emit_json(
            {
                "text": transcript.text,
                "engine": transcript.engine,
                "confidence": round(transcript.confidence, 4),
                "seconds": round(seconds, 3),
                "audio_s": round(len(pcm) / BYTES_PER_SAMPLE / SAMPLE_RATE, 3),
                "lm": str(lm[0]) if lm else "general",
            }
        )
    return 0
