r"""`pepper-app policy pretrain`: rebuild the embedded LM (tokenizer + tiny GPT-2) from a corpus.

Example::

    nice pepper-app policy pretrain --corpus pepper_app/policy/data/dialogue.jsonl \
        --out pepper_app/policy/models/tiny-gpt --steps 400 --seed 0 --json
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    """Register `pepper-app policy pretrain` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "pretrain",
        help="train the embedded tokenizer and small GPT-2 on the dialogue corpus",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--corpus",
        type=Path,
        default=None,
        help="dialogue corpus JSONL (default: the shipped pepper_app/policy/data/dialogue.jsonl)",
    )
    parser.add_argument("--out", type=Path, required=True, help="output model directory")
    parser.add_argument("--steps", type=int, default=None, help="optimiser steps (default 400)")
    parser.add_argument("--batch", type=int, default=None, help="batch size (default 32)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--tiny",
        action="store_true",
        help="a 1-layer, 64-wide model with a 400-token vocabulary (for smoke tests)",
    )
    parser.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Rebuild the tokenizer and the tiny GPT-2 from the corpus into `--out`.

    Args:
        args: the parsed command line of `pepper-app policy pretrain`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: `--steps` or `--batch` is not positive.
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    from dataclasses import replace

    from pepper_app.cli.output import emit_json
    from pepper_app.core.errors import UsageError
    from pepper_app.policy.corpus import default_corpus_path
    from pepper_app.training.pretrain import PretrainConfig, pretrain

    config = PretrainConfig(seed=args.seed)
    if args.tiny:
        config = replace(config, n_layer=1, n_embd=64, n_head=2, vocab_size=400, warmup_steps=2)
    if args.steps is not None:
        if args.steps < 1:
            raise UsageError(f"--steps {args.steps}: expected a positive number of steps")
        config = replace(
            config, steps=args.steps, warmup_steps=min(config.warmup_steps, args.steps)
        )
    if args.batch is not None:
        if args.batch < 1:
            raise UsageError(f"--batch {args.batch}: expected a positive batch size")
        config = replace(config, batch_size=args.batch)
    corpus = args.corpus if args.corpus is not None else default_corpus_path()
    parts = ["pepper-app", "policy", "pretrain", "--corpus", str(corpus), "--out", str(args.out)]
    parts += ["--steps", str(config.steps), "--batch", str(config.batch_size)]
    parts += ["--seed", str(config.seed)] + (["--tiny"] if args.tiny else [])
    command = " ".join(shlex.quote(p) for p in parts)
    result = pretrain(corpus, args.out, config, command=command, progress=True)
    print(
        f"wrote {result.out_dir} ({result.parameters:,} parameters, "
        f"{result.weights_bytes / 1e6:.1f} MB) in {result.seconds:.0f} s: loss "
        f"{result.first_loss:.3f} -> {result.final_loss:.3f}, held-out perplexity "
        f"{result.held_out_perplexity:.2f}"
    )
    if args.json:
        emit_json({"verb": "policy pretrain", **result.summary()})
    return 0
