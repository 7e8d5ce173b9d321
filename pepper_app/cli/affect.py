"""`pepper-app affect train|eval|text`: the MELD-trained text emotion model.

Examples:
    pepper-app affect train --meld ../shared/data/meld --out models/text --epochs 4
    pepper-app affect eval --meld ../shared/data/meld --split dev --json
    pepper-app affect text "I can't believe you did that!"
"""

from __future__ import annotations

import argparse
import datetime as dt
import shlex
from pathlib import Path
from typing import Any

from pepper_app.core.errors import DataError, UsageError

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
    from pepper_app.affect.meld import load_meld, split_path
    from pepper_app.affect.text import PACKAGED_ENCODER, TextAffectModel
    from pepper_app.cli.output import emit_json
    from pepper_app.training.text_train import TrainConfig, train_text_model, with_metrics

    train_path = split_path(args.meld, "train")
    dev_path = split_path(args.meld, "dev")
    if args.out.exists() and not args.out.is_dir():
        raise DataError(f"{args.out}: exists and is not a directory (expected MODEL_DIR)")
    train = load_meld(train_path)
    dev = load_meld(dev_path)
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
    print(f"training on {train_path} ({len(train)} utterances), selecting on {dev_path}")
    result = train_text_model(
        train, dev, config, cache_dir=None if args.no_cache else args.cache_dir
    )
    command = _train_command(args)
    trained = result.model
    trained.save(args.out)
    reloaded = TextAffectModel.load(args.out, encoder=trained.encoder)
    report = _evaluate(reloaded, dev, progress=False)
    metrics = {
        "split": "dev",
        "n": report.n,
        "weighted_f1": report.weighted_f1,
        "accuracy": report.accuracy,
        "macro_f1": report.macro_f1,
        "per_class_f1": report.per_class_f1,
    }
    training = {
        "command": command,
        "train_file": train_path.name,
        "train_n": len(train),
        "dev_file": dev_path.name,
        "dev_n": len(dev),
        "best_epoch": result.best_epoch,
        "history": result.history,
        "seconds": round(result.seconds, 1),
        "date": dt.date.today().isoformat(),
        "seed": args.seed,
    }
    reloaded.config = with_metrics(reloaded.config, metrics, training)
    reloaded.save(args.out)
    (args.out / "MODEL_CARD.md").write_text(_model_card(reloaded.config, report), encoding="utf-8")
    print(
        f"dev weighted-F1 {report.weighted_f1:.4f}, accuracy {report.accuracy:.4f} "
        f"(best epoch {result.best_epoch}, {result.seconds:.0f} s); wrote {args.out}"
    )
    if args.json:
        emit_json(
            {
                "verb": "affect train",
                "out": str(args.out),
                **metrics,
                "best_epoch": result.best_epoch,
                "seconds": round(result.seconds, 1),
            }
        )
    return 0


def _model_card(config: Any, report: Any) -> str:
    from pepper_app.core.affect_types import EMOTIONS

    t = config.training
    tuned = (
        f"Top {config.tuned_layers} encoder layer(s) fine-tuned, stored here in float16; "
        "the rest frozen."
        if config.tuned_layers
        else "Encoder frozen (its packaged weights are used as they are)."
    )
    rows = "\n".join(
        f"| {e} | {report.per_class_f1[e]:.3f} | {report.support[e]} |" for e in EMOTIONS
    )
    history = "\n".join(
        f"| {h['epoch']} | {h['loss']:.4f} | {h['dev_weighted_f1']:.4f} | {h['dev_accuracy']:.4f} |"
        for h in t["history"]
    )
    return f"""# Text affect model (MELD emotions + circumplex valence/arousal)

Trained {t["date"]} by:

```
{t["command"]}
```

## Model
- Encoder: `{config.encoder}`; features: hidden states {list(config.pool_layers)} each
  mean-pooled over the utterance's tokens and L2-normalised, concatenated.
- {tuned}
- Head: {"MLP, " + str(config.hidden) + " hidden units" if config.hidden else "linear"},
  dropout {config.dropout}: 7 MELD emotions (softmax) and (valence, arousal) (tanh).
  The app's psychological reward is the circumplex expectation under the
  emotion probabilities (`pepper_app.affect.circumplex.affect_reward`).
- Dialogue context: {config.context} earlier utterance(s) as the second tokenizer segment.
- Loss: cross-entropy{" (class-weighted)" if "--balance" in t["command"] else ""}
  + 0.5 * MSE to the circumplex (valence, arousal) of the label.

## Data
- MELD (Poria et al. 2019, GPL-3.0; not distributed with this project):
  fit on `{t["train_file"]}` ({t["train_n"]} utterances), epoch selected by dev
  weighted-F1 on `{t["dev_file"]}` ({t["dev_n"]} utterances). Test split not used.
- Seed {t["seed"]}; best epoch {t["best_epoch"]}; training took {t["seconds"]} s on CPU.

## Metrics (dev split, this saved model)
- weighted-F1 **{report.weighted_f1:.4f}**, accuracy {report.accuracy:.4f},
  macro-F1 {report.macro_f1:.4f}, n = {report.n}.
- Anchors (MELD test, text): bc-LSTM 0.564, EmoBERTa 0.656.
- The dev split selected the epoch, so dev figures are mildly optimistic; evaluate
  the test split with `pepper-app affect eval --split test`.

| emotion | F1 | support |
|---|---|---|
{rows}

| epoch | train loss | dev weighted-F1 | dev accuracy |
|---|---|---|---|
{history}

## Intended use and limits
Reads the emotion of short conversational English (sitcom dialogue domain) for
the robot's psychological reward. Minority classes (fear, disgust) are weak; do
not use for decisions about people.
"""


def _evaluate(model: Any, utterances: Any, *, progress: bool) -> Any:
    import numpy as np
    from tqdm import tqdm

    from pepper_app.affect.meld import dialogue_contexts
    from pepper_app.affect.metrics import classification_report

    texts = [u.text for u in utterances]
    contexts = dialogue_contexts(utterances, model.config.context)
    chunk = 256
    preds: list[int] = []
    for start in tqdm(
        range(0, len(texts), chunk), desc="predicting", unit="chunk", disable=not progress
    ):
        probs, _ = model.predict_arrays(
            texts[start : start + chunk], contexts[start : start + chunk]
        )
        preds.extend(int(i) for i in np.argmax(probs, axis=1))
    return classification_report([u.label for u in utterances], preds)


def run_eval(args: argparse.Namespace) -> int:
    """Evaluate a text model on a MELD split; `--json` ends with the metrics.

    Raises:
        UsageError: `--confusion` is not a .png file name.
        DataError: the split's CSV is missing or malformed.
    """
    from pepper_app.affect.meld import load_meld, split_path
    from pepper_app.affect.metrics import plot_confusion
    from pepper_app.cli.output import emit_json
    from pepper_app.core.affect_types import EMOTIONS

    confusion = args.confusion or Path(f"meld_{args.split}_confusion.png")
    if confusion.suffix.lower() != ".png":
        raise UsageError(f"--confusion {confusion}: expected a .png file name")
    path = split_path(args.meld, args.split)
    utterances = load_meld(path)
    model = _load_model(args.model)
    report = _evaluate(model, utterances, progress=True)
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
