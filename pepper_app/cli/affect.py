"""`pepper-app affect train|eval|text`: the MELD-trained text emotion model.

Examples:
    pepper-app affect train --meld ../shared/data/meld --out models/text --epochs 4
    pepper-app affect eval --meld ../shared/data/meld --split dev --json
    pepper-app affect text "I can't believe you did that!"
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any

from pepper_app.core.errors import UsageError

SPLITS = ("train", "dev", "test")


def add_parser(sub: Any) -> None:
    """Register `pepper-app affect train|eval|text` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "affect",
        help="train, evaluate and run the MELD text emotion model",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    affect_sub = parser.add_subparsers(dest="affect_verb", metavar="SUBVERB")
    affect_sub.required = True

    train = affect_sub.add_parser(
        "train",
        help="train the text model on MELD (train split; dev split for model selection)",
        description="Train on DIR/train_sent_emo.csv, select the epoch by dev weighted-F1 "
        "(DIR/dev_sent_emo.csv), write config.json, model.safetensors and MODEL_CARD.md.",
    )
    train.add_argument("--meld", type=Path, required=True, metavar="DIR", help="MELD CSV folder")
    train.add_argument("--out", type=Path, required=True, metavar="MODEL_DIR")
    train.add_argument("--context", type=int, default=0, metavar="N", help="earlier utterances")
    train.add_argument("--balance", action="store_true", help="class-weighted loss")
    train.add_argument("--balance-power", type=float, default=0.5, metavar="P")
    train.add_argument("--epochs", type=int, default=30)
    train.add_argument(
        "--tuned-layers", type=int, default=0, metavar="K", help="top encoder layers fine-tuned"
    )
    train.add_argument(
        "--pool-layers",
        type=_layer_list,
        default=(),
        metavar="I,J,..",
        help="hidden states pooled into the features (default: the last layer)",
    )
    train.add_argument("--hidden", type=int, default=256, help="head width (0 = linear)")
    train.add_argument("--lr-encoder", type=float, default=1e-4)
    train.add_argument("--lr-head", type=float, default=1e-3)
    train.add_argument("--batch-size", type=int, default=64)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument(
        "--encoder",
        default=None,
        metavar="DIR",
        help="local sentence-encoder directory (default: the packaged all-MiniLM-L6-v2)",
    )
    train.add_argument(
        "--cache-dir",
        type=Path,
        default=Path("~/.cache/pepper-app/text-affect").expanduser(),
        help="where encoder states are cached between runs",
    )
    train.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    train.add_argument("--json", action="store_true", help="end with a one-line JSON summary")
    train.set_defaults(handler=run_train)

    ev = affect_sub.add_parser(
        "eval",
        help="weighted-F1, accuracy, per-class F1 and a confusion matrix on a MELD split",
    )
    ev.add_argument("--meld", type=Path, required=True, metavar="DIR")
    ev.add_argument("--split", required=True, choices=SPLITS)
    ev.add_argument("--model", type=Path, default=None, metavar="MODEL_DIR")
    ev.add_argument("--confusion", type=Path, default=None, metavar="FILE.png")
    ev.add_argument("--json", action="store_true", help="end with a one-line JSON summary")
    ev.set_defaults(handler=run_eval)

    text = affect_sub.add_parser("text", help="emotion, valence, arousal and reward of a sentence")
    text.add_argument("text", help="the utterance")
    text.add_argument(
        "--context",
        action="append",
        default=None,
        metavar="UTTERANCE",
        help="an earlier utterance of the dialogue (repeat, oldest first)",
    )
    text.add_argument("--model", type=Path, default=None, metavar="MODEL_DIR")
    text.add_argument("--json", action="store_true", help="end with a one-line JSON summary")
    text.set_defaults(handler=run_text)


def _layer_list(text: str) -> tuple[int, ...]:
    try:
        layers = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected comma-separated layer indices, e.g. 4,5,6"
        ) from None
    if not layers:
        raise argparse.ArgumentTypeError("expected at least one layer index")
    return layers


def run(args: argparse.Namespace) -> int:
    """Dispatch to `run_train`, `run_eval` or `run_text` by sub-verb.

    Args:
        args: the parsed command line of `pepper-app affect`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    handler = {"train": run_train, "eval": run_eval, "text": run_text}[args.affect_verb]
    return handler(args)


def _load_model(model_dir: Path | None) -> Any:
    from pepper_app.affect.text import TextAffectModel

    if model_dir is None:
        return TextAffectModel.load_default()
    return TextAffectModel.load(model_dir)


def _train_command(args: argparse.Namespace) -> str:
    parts = [
        "pepper-app",
        "affect",
        "train",
        "--meld",
        str(args.meld),
        "--out",
        str(args.out),
        "--context",
        str(args.context),
        "--epochs",
        str(args.epochs),
        "--tuned-layers",
        str(args.tuned_layers),
        "--hidden",
        str(args.hidden),
        "--lr-encoder",
        str(args.lr_encoder),
        "--lr-head",
        str(args.lr_head),
        "--batch-size",
        str(args.batch_size),
        "--seed",
        str(args.seed),
    ]
    if args.pool_layers:
        parts += ["--pool-layers", ",".join(str(k) for k in args.pool_layers)]
    if args.balance:
        parts += ["--balance", "--balance-power", str(args.balance_power)]
    if args.encoder:
        parts += ["--encoder", str(args.encoder)]
    return shlex.join(parts)


def run_train(args: argparse.Namespace) -> int:
    """Train the text emotion model on MELD into `--out`, with its model card.

    Raises:
        DataError: `--out` exists and is not a directory, or the MELD CSVs are
            missing or malformed.
    """
    from pepper_app.affect.text import PACKAGED_ENCODER
    from pepper_app.cli.output import emit_json
    from pepper_app.training.text_model_run import train_text_model_on_meld
    from pepper_app.training.text_train import TrainConfig

    config = TrainConfig(
        encoder=args.encoder or PACKAGED_ENCODER,
        context=args.context,
        tuned_layers=args.tuned_layers,
        pool_layers=tuple(args.pool_layers),
        hidden=args.hidden,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr_encoder=args.lr_encoder,
        lr_head=args.lr_head,
        balance=args.balance,
        balance_power=args.balance_power,
        seed=args.seed,
    )
    run = train_text_model_on_meld(
        args.meld,
        args.out,
        config,
        command=_train_command(args),
        cache_dir=None if args.no_cache else args.cache_dir,
    )
    metrics = run.metrics
    print(
        f"dev weighted-F1 {metrics['weighted_f1']:.4f}, accuracy {metrics['accuracy']:.4f} "
        f"(best epoch {run.best_epoch}, {run.seconds:.0f} s); wrote {args.out}"
    )
    if args.json:
        emit_json(
            {
                "verb": "affect train",
                "out": str(args.out),
                **metrics,
                "best_epoch": run.best_epoch,
                "seconds": round(run.seconds, 1),
            }
        )
    return 0


def run_eval(args: argparse.Namespace) -> int:
    """Evaluate a text model on a MELD split; `--json` ends with the metrics.

    Raises:
        UsageError: `--confusion` is not a .png file name.
        DataError: the split's CSV is missing or malformed.
    """
    from pepper_app.affect.meld import load_meld, split_path
    from pepper_app.affect.metrics import plot_confusion
    from pepper_app.affect.text_eval import evaluate_text_model
    from pepper_app.cli.output import emit_json
    from pepper_app.core.affect_types import EMOTIONS

    confusion = args.confusion or Path(f"meld_{args.split}_confusion.png")
    if confusion.suffix.lower() != ".png":
        raise UsageError(f"--confusion {confusion}: expected a .png file name")
    path = split_path(args.meld, args.split)
    utterances = load_meld(path)
    model = _load_model(args.model)
    report = evaluate_text_model(model, utterances, progress=True)
    plot_confusion(report, confusion, f"MELD {args.split} ({model.model_dir.name})")
    print(f"MELD {args.split}: {path} ({report.n} utterances), model {model.model_dir}")
    print(
        f"weighted-F1 {report.weighted_f1:.4f}  accuracy {report.accuracy:.4f}  "
        f"macro-F1 {report.macro_f1:.4f}"
    )
    for e in EMOTIONS:
        print(f"  {e:<9} F1 {report.per_class_f1[e]:.3f}  (n={report.support[e]})")
    print(f"confusion matrix: {confusion}")
    if args.json:
        emit_json(
            {
                "verb": "affect eval",
                "split": args.split,
                "model": str(model.model_dir),
                "confusion": str(confusion),
                **report.to_dict(),
            }
        )
    return 0


def run_text(args: argparse.Namespace) -> int:
    """Print the text model's emotion and (valence, arousal) for one utterance.

    Raises:
        UsageError: the text is empty.
    """
    from pepper_app.affect.circumplex import affect_reward
    from pepper_app.cli.output import emit_json
    from pepper_app.core.affect_types import EMOTIONS

    text = args.text.strip()
    if not text:
        raise UsageError("affect text: the text is empty: expected an utterance in quotes")
    context = [c for c in (args.context or []) if c.strip()]
    model = _load_model(args.model)
    (affect,) = model.predict([text], [context])
    reward = affect_reward(affect)
    print(f"text: {text}")
    for emotion, p in sorted(zip(EMOTIONS, affect.probs, strict=True), key=lambda x: -x[1]):
        print(f"  {emotion:<9} {p:.3f}")
    print(
        f"emotion {affect.emotion}  valence {affect.valence:+.3f}  "
        f"arousal {affect.arousal:+.3f}  reward {reward:+.3f}  confidence {affect.confidence:.3f}"
    )
    if args.json:
        emit_json({"verb": "affect text", "text": text, "reward": reward, **affect.to_dict()})
    return 0
