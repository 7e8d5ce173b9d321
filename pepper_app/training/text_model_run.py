"""`train_text_model` run end to end on a MELD directory: fit, save, re-score, card.

`train_text_model_on_meld` is what `pepper-app affect train` runs: it fits the
text emotion model on MELD train (epoch chosen on dev), saves it into `out`,
reloads the saved model and scores it on dev, records those metrics and the
training facts in its config.json, and writes its MODEL_CARD.md.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pepper_app.affect.meld import load_meld, split_path
from pepper_app.affect.metrics import ClassificationReport
from pepper_app.affect.text import TextAffectModel
from pepper_app.affect.text_eval import evaluate_text_model
from pepper_app.core.affect_types import EMOTIONS
from pepper_app.core.errors import DataError
from pepper_app.core.model_card import CardSection, bullets, table, write_model_card
from pepper_app.training.text_train import TrainConfig, train_text_model, with_metrics


@dataclass(frozen=True)
class TextModelRun:
    """A finished `train_text_model_on_meld`: the saved model's dev metrics and its training."""

    out: Path
    metrics: dict[str, Any]
    best_epoch: int
    seconds: float


def train_text_model_on_meld(
    meld: Path,
    out: Path,
    config: TrainConfig,
    *,
    command: str,
    cache_dir: Path | None = None,
    say: Callable[[str], None] = print,
) -> TextModelRun:
    """Train on `meld`'s train split, select on dev, save into `out` with metrics and card.

    Args:
        meld: directory of MELD's train_sent_emo.csv and dev_sent_emo.csv.
        out: the model directory to write (config.json, weights, MODEL_CARD.md).
        config: the training settings.
        command: the command line the card records as the way to reproduce it.
        cache_dir: where encoded features are cached (None: no cache).
        say: where progress lines go.

    Raises:
        DataError: `out` exists and is not a directory, or the MELD CSVs are
            missing or malformed.
    """
    train_path = split_path(meld, "train")
    dev_path = split_path(meld, "dev")
    if out.exists() and not out.is_dir():
        raise DataError(f"{out}: exists and is not a directory (expected MODEL_DIR)")
    train = load_meld(train_path)
    dev = load_meld(dev_path)
    say(f"training on {train_path} ({len(train)} utterances), selecting on {dev_path}")
    result = train_text_model(train, dev, config, cache_dir=cache_dir)
    trained = result.model
    trained.save(out)
    reloaded = TextAffectModel.load(out, encoder=trained.encoder)
    report = evaluate_text_model(reloaded, dev, progress=False)
    metrics: dict[str, Any] = {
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
        "seed": config.seed,
    }
    reloaded.config = with_metrics(reloaded.config, metrics, training)
    reloaded.save(out)
    write_card(out, reloaded.config, report)
    return TextModelRun(out, metrics, result.best_epoch, result.seconds)


def write_card(out: Path, config: Any, report: ClassificationReport) -> Path:
    """`out`/MODEL_CARD.md of a text model from its config (with training facts) and report."""
    t = config.training
    tuned = (
        f"Top {config.tuned_layers} encoder layer(s) fine-tuned, stored here in float16; "
        "the rest frozen."
        if config.tuned_layers
        else "Encoder frozen (its packaged weights are used as they are)."
    )
    head = "MLP, " + str(config.hidden) + " hidden units" if config.hidden else "linear"
    model = bullets(
        [
            f"Encoder: `{config.encoder}`; features: hidden states {list(config.pool_layers)} "
            "each\n  mean-pooled over the utterance's tokens and L2-normalised, concatenated.",
            tuned,
            f"Head: {head},\n  dropout {config.dropout}: 7 MELD emotions (softmax) and "
            "(valence, arousal) (tanh).\n  The app's psychological reward is the circumplex "
            "expectation under the\n  emotion probabilities "
            "(`pepper_app.affect.circumplex.affect_reward`).",
            f"Dialogue context: {config.context} earlier utterance(s) as the second "
            "tokenizer segment.",
            f"Loss: cross-entropy{' (class-weighted)' if '--balance' in t['command'] else ''}\n"
            "  + 0.5 * MSE to the circumplex (valence, arousal) of the label.",
        ]
    )
    data = bullets(
        [
            "MELD (Poria et al. 2019, GPL-3.0; not distributed with this project):\n"
            f"  fit on `{t['train_file']}` ({t['train_n']} utterances), epoch selected by dev\n"
            f"  weighted-F1 on `{t['dev_file']}` ({t['dev_n']} utterances). Test split not used.",
            f"Seed {t['seed']}; best epoch {t['best_epoch']}; training took {t['seconds']} s "
            "on CPU.",
        ]
    )
    per_class = table(
        ("emotion", "F1", "support"),
        ((e, f"{report.per_class_f1[e]:.3f}", str(report.support[e])) for e in EMOTIONS),
    )
    history = table(
        ("epoch", "train loss", "dev weighted-F1", "dev accuracy"),
        (
            (
                str(h["epoch"]),
                f"{h['loss']:.4f}",
                f"{h['dev_weighted_f1']:.4f}",
                f"{h['dev_accuracy']:.4f}",
            )
            for h in t["history"]
        ),
    )
    scores = bullets(
        [
            f"weighted-F1 **{report.weighted_f1:.4f}**, accuracy {report.accuracy:.4f},\n"
            f"  macro-F1 {report.macro_f1:.4f}, n = {report.n}.",
            "Anchors (MELD test, text): bc-LSTM 0.564, EmoBERTa 0.656.",
            "The dev split selected the epoch, so dev figures are mildly optimistic; evaluate\n"
            "  the test split with `pepper-app affect eval --split test`.",
        ]
    )
    limits = (
        "Reads the emotion of short conversational English (sitcom dialogue domain) for\n"
        "the robot's psychological reward. Minority classes (fear, disgust) are weak; do\n"
        "not use for decisions about people."
    )
    return write_model_card(
        out,
        "Text affect model (MELD emotions + circumplex valence/arousal)",
        f"Trained {t['date']} by:\n\n```\n{t['command']}\n```",
        [
            CardSection("Model", model),
            CardSection("Data", data),
            CardSection(
                "Metrics (dev split, this saved model)", f"{scores}\n\n{per_class}\n\n{history}"
            ),
            CardSection("Intended use and limits", limits),
        ],
    )
