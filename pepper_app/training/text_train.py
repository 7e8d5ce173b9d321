"""Training the text affect model on MELD: train split to fit, dev split to select.

The encoder's lower layers stay frozen, so the token states entering the first
tuned layer are computed once (and cached on disk when a cache directory is
given); each epoch then runs only the tuned top layers and the head. The loss is
cross-entropy on the seven emotions (optionally class-weighted) plus MSE on the
circumplex (valence, arousal) of the label, surprise signed by MELD's Sentiment.
"""

from __future__ import annotations

import hashlib
import json
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from pepper_app.affect.circumplex import va
from pepper_app.affect.meld import MeldUtterance, dialogue_contexts
from pepper_app.affect.metrics import ClassificationReport, classification_report
from pepper_app.affect.text import (
    PACKAGED_ENCODER,
    EmotionHead,
    HeadConfig,
    SentenceEncoder,
    TextAffectModel,
    mean_pool,
    resolve_encoder,
)
from pepper_app.core.affect_types import EMOTIONS
from pepper_app.core.atomic import atomic_path
from pepper_app.core.errors import ConfigError


@dataclass(frozen=True)
class TrainConfig:
    """Settings of `pepper-app affect train`; `validate()` raises `ConfigError` per field.

    `tuned_layers` top encoder layers are fine-tuned (0: a frozen encoder and a
    head on cached features); `balance` weights classes by inverse frequency to
    `balance_power`; `va_weight` scales the valence/arousal loss beside the
    emotion loss.
    """

    encoder: str = PACKAGED_ENCODER
    context: int = 0
    tuned_layers: int = 0
    pool_layers: tuple[int, ...] = ()  # hidden states pooled; () = the last layer
    hidden: int = 256
    dropout: float = 0.1
    epochs: int = 30
    batch_size: int = 64
    lr_encoder: float = 1e-4
    lr_head: float = 1e-3
    weight_decay: float = 0.01
    va_weight: float = 0.5
    balance: bool = False
    balance_power: float = 0.5
    max_length: int = 128
    seed: int = 0

    def validate(self) -> None:
        checks = [
            ("context", self.context >= 0, ">= 0"),
            ("tuned_layers", self.tuned_layers >= 0, ">= 0"),
            ("hidden", self.hidden >= 0, ">= 0"),
            ("epochs", self.epochs >= 1, ">= 1"),
            ("batch_size", self.batch_size >= 1, ">= 1"),
            ("lr_encoder", self.lr_encoder > 0, "> 0"),
            ("lr_head", self.lr_head > 0, "> 0"),
            ("dropout", 0.0 <= self.dropout < 1.0, "in [0, 1)"),
            ("balance_power", 0.0 <= self.balance_power <= 1.0, "in [0, 1]"),
            ("max_length", self.max_length >= 8, ">= 8"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise ConfigError("affect train", name, getattr(self, name), expected)


@dataclass
class _Split:
    """What the trained part consumes, per utterance.

    Pooled features of a frozen encoder, or the token states entering the first
    tuned layer (one unpadded tensor per utterance).
    """

    states: list[torch.Tensor]
    segments: list[torch.Tensor]
    labels: torch.Tensor
    targets: torch.Tensor
    features: torch.Tensor | None = None

    def lengths(self) -> list[int]:
        if self.features is not None:
            return [1] * len(self.labels)
        return [s.shape[0] for s in self.states]


@dataclass(frozen=True)
class TrainResult:
    """The trained model, its dev report at the best epoch, and the per-epoch history."""

    model: TextAffectModel
    dev: ClassificationReport
    best_epoch: int
    history: list[dict[str, float]]
    seconds: float


def class_weights(labels: Sequence[int], power: float) -> torch.Tensor:
    """(n / (k * count)) ** power, normalised to mean 1 over the present classes."""
    counts = np.bincount(np.asarray(labels), minlength=len(EMOTIONS)).astype(np.float64)
    raw = np.where(counts > 0, (counts.sum() / (len(EMOTIONS) * np.maximum(counts, 1))) ** power, 0)
    raw = raw / raw[counts > 0].mean()
    return torch.tensor(raw, dtype=torch.float32)


def _cache_key(
    encoder: SentenceEncoder, utterances: Sequence[MeldUtterance], start: int, config: TrainConfig
) -> str:
    h = hashlib.sha256()
    h.update(str(encoder.model_dir.resolve()).encode())
    h.update((encoder.model_dir / "config.json").read_bytes())
    h.update(
        json.dumps(
            [start, config.context, config.max_length, config.tuned_layers, config.pool_layers]
        ).encode()
    )
    for u in utterances:
        h.update(f"{u.dialogue_id}\t{u.utterance_id}\t{u.text}\n".encode())
    return h.hexdigest()[:24]


def _prepare(
    encoder: SentenceEncoder,
    utterances: Sequence[MeldUtterance],
    start: int,
    config: TrainConfig,
    cache_dir: Path | None,
    desc: str,
) -> _Split:
    from tqdm import tqdm

    labels = torch.tensor([u.label for u in utterances])
    targets = torch.tensor([va(u.emotion, u.sentiment) for u in utterances], dtype=torch.float32)
    cache = None
    if cache_dir is not None:
        cache = cache_dir / f"{desc}-{_cache_key(encoder, utterances, start, config)}.pt"
        if cache.is_file():
            data = torch.load(cache, weights_only=True)
            return _Split(data["states"], data["segments"], labels, targets, data["features"])
    texts = [u.text for u in utterances]
    contexts = dialogue_contexts(utterances, config.context) if config.context > 0 else None
    if config.tuned_layers == 0:
        features = torch.from_numpy(
            encoder.features(
                texts, contexts, layers=config.pool_layers, progress=f"encoding {desc}"
            )
        )
        _save_cache(cache, {"states": [], "segments": [], "features": features})
        return _Split([], [], labels, targets, features)
    order = sorted(range(len(texts)), key=lambda i: len(texts[i]))
    states: list[torch.Tensor] = [torch.empty(0)] * len(texts)
    segments: list[torch.Tensor] = [torch.empty(0)] * len(texts)
    batch = 64
    for b in tqdm(range(0, len(order), batch), desc=f"encoding {desc}", unit="batch"):
        idx = order[b : b + batch]
        enc = encoder.tokenize(
            [texts[i] for i in idx], None if contexts is None else [contexts[i] for i in idx]
        )
        hidden = encoder.hidden_before(enc, start)
        for j, i in enumerate(idx):
            n = int(enc["attention_mask"][j].sum())
            states[i] = hidden[j, :n].to(torch.float16)
            segments[i] = enc["segment_mask"][j, :n].to(torch.bool)
    _save_cache(cache, {"states": states, "segments": segments, "features": None})
    return _Split(states, segments, labels, targets)


def _save_cache(cache: Path | None, data: dict[str, object]) -> None:
    """Best effort: a cache that cannot be written only costs time next run."""
    if cache is None:
        return
    try:
        with atomic_path(cache) as tmp:
            torch.save(data, tmp)
    except OSError:
        pass


def _batches(lengths: Sequence[int], size: int, rng: random.Random | None) -> list[list[int]]:
    """Length-bucketed batches (little padding); shuffled in order and membership when rng."""
    order = sorted(range(len(lengths)), key=lambda i: (lengths[i], rng.random() if rng else 0))
    batches = [order[i : i + size] for i in range(0, len(order), size)]
    if rng is not None:
        rng.shuffle(batches)
    return batches


def _collate(split: _Split, idx: Sequence[int]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    n = max(split.states[i].shape[0] for i in idx)
    dim = split.states[idx[0]].shape[1]
    hidden = torch.zeros(len(idx), n, dim)
    attention = torch.zeros(len(idx), n, dtype=torch.long)
    segment = torch.zeros(len(idx), n, dtype=torch.long)
    for j, i in enumerate(idx):
        k = split.states[i].shape[0]
        hidden[j, :k] = split.states[i].float()
        attention[j, :k] = 1
        segment[j, :k] = split.segments[i].long()
    return hidden, attention, segment


def _forward(
    encoder: SentenceEncoder,
    head: EmotionHead,
    split: _Split,
    idx: Sequence[int],
    start: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    if split.features is not None:
        pooled: tuple[torch.Tensor, torch.Tensor] = head(split.features[list(idx)])
        return pooled
    hidden, attention, segment = _collate(split, idx)
    if start < _num_layers(encoder):
        hidden = encoder.run_top(hidden, attention, start)
    result: tuple[torch.Tensor, torch.Tensor] = head(mean_pool(hidden, segment))
    return result


def _evaluate(
    encoder: SentenceEncoder, head: EmotionHead, split: _Split, start: int, batch_size: int
) -> ClassificationReport:
    encoder.model.eval()
    head.eval()
    preds = torch.zeros(len(split.labels), dtype=torch.long)
    with torch.inference_mode():
        for idx in _batches(split.lengths(), batch_size * 2, None):
            logits, _ = _forward(encoder, head, split, idx, start)
            preds[idx] = logits.argmax(-1)
    return classification_report(split.labels.numpy(), preds.numpy())


def train_text_model(
    train: Sequence[MeldUtterance],
    dev: Sequence[MeldUtterance],
    config: TrainConfig,
    *,
    cache_dir: Path | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> TrainResult:
    """Fit on `train`, keep the epoch with the best dev weighted-F1.

    Raises:
        ConfigError: `tuned_layers` exceeds the encoder's layers, or `pool_layers` is
            not just the last layer while layers are tuned.
    """
    from tqdm import tqdm

    config.validate()
    t0 = time.perf_counter()
    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
    encoder_dir = resolve_encoder(config.encoder)
    n_layers = int(
        json.loads((encoder_dir / "config.json").read_text(encoding="utf-8")).get(
            "num_hidden_layers", 0
        )
    )
    if config.tuned_layers > n_layers:
        raise ConfigError("affect train", "tuned_layers", config.tuned_layers, f"<= {n_layers}")
    start = n_layers - config.tuned_layers
    config = replace(config, pool_layers=tuple(config.pool_layers) or (n_layers,))
    if config.tuned_layers and tuple(config.pool_layers) != (n_layers,):
        raise ConfigError(
            "affect train",
            "pool_layers",
            list(config.pool_layers),
            f"[{n_layers}] (the last layer) when encoder layers are tuned",
        )
    encoder = SentenceEncoder(encoder_dir, max_length=config.max_length)
    train_split = _prepare(encoder, train, start, config, cache_dir, "train")
    dev_split = _prepare(encoder, dev, start, config, cache_dir, "dev")

    head = EmotionHead(encoder.dim * len(config.pool_layers), config.hidden, config.dropout)
    for p in encoder.model.parameters():
        p.requires_grad_(False)
    tuned: list[nn.Parameter] = []
    if config.tuned_layers:
        for layer in encoder.layers[start:]:
            for p in layer.parameters():
                p.requires_grad_(True)
                tuned.append(p)
    groups: list[dict[str, object]] = [{"params": list(head.parameters()), "lr": config.lr_head}]
    if tuned:
        groups.append({"params": tuned, "lr": config.lr_encoder})
    optimizer = torch.optim.AdamW(groups, weight_decay=config.weight_decay)
    steps_per_epoch = math.ceil(len(train) / config.batch_size)
    total = steps_per_epoch * config.epochs
    warmup = max(1, total // 10)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: min((s + 1) / warmup, max(0.0, (total - s) / max(1, total - warmup)))
    )
    weights = class_weights(
        train_split.labels.tolist(), config.balance_power if config.balance else 0.0
    )
    rng = random.Random(config.seed)
    lengths = train_split.lengths()
    best: tuple[float, int, dict[str, torch.Tensor]] | None = None
    history: list[dict[str, float]] = []
    for epoch in range(1, config.epochs + 1):
        encoder.model.train()
        head.train()
        running = 0.0
        bar = tqdm(
            _batches(lengths, config.batch_size, rng),
            desc=f"epoch {epoch}/{config.epochs}",
            unit="batch",
            disable=not progress,
        )
        for step, idx in enumerate(bar, 1):
            logits, va_pred = _forward(encoder, head, train_split, idx, start)
            loss = nn.functional.cross_entropy(
                logits, train_split.labels[idx], weight=weights
            ) + config.va_weight * nn.functional.mse_loss(va_pred, train_split.targets[idx])
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_([*head.parameters(), *tuned], 1.0)
            optimizer.step()
            scheduler.step()
            running += float(loss.detach())
            bar.set_postfix(loss=f"{running / step:.3f}")
        report = _evaluate(encoder, head, dev_split, start, config.batch_size)
        history.append(
            {
                "epoch": epoch,
                "loss": running / max(1, steps_per_epoch),
                "dev_weighted_f1": report.weighted_f1,
                "dev_accuracy": report.accuracy,
            }
        )
        log(
            f"epoch {epoch}: loss {running / steps_per_epoch:.4f}, dev weighted-F1 "
            f"{report.weighted_f1:.4f}, accuracy {report.accuracy:.4f}"
        )
        if best is None or report.weighted_f1 > best[0]:
            state = {f"head.{k}": v.detach().clone() for k, v in head.state_dict().items()}
            for i in range(start, n_layers):
                for k, v in encoder.layers[i].state_dict().items():
                    state[f"layer.{i}.{k}"] = v.detach().clone()
            best = (report.weighted_f1, epoch, state)
    assert best is not None
    head.load_state_dict({k[5:]: v for k, v in best[2].items() if k.startswith("head.")})
    for i in range(start, n_layers):
        prefix = f"layer.{i}."
        encoder.layers[i].load_state_dict(
            {k[len(prefix) :]: v for k, v in best[2].items() if k.startswith(prefix)}
        )
    for p in encoder.model.parameters():
        p.requires_grad_(False)
    encoder.model.eval()
    head_config = HeadConfig(
        encoder=config.encoder,
        dim=encoder.dim,
        hidden=config.hidden,
        dropout=config.dropout,
        context=config.context,
        tuned_layers=config.tuned_layers,
        pool_layers=tuple(config.pool_layers),
        max_length=config.max_length,
    )
    model = TextAffectModel(head_config, encoder, head, Path("."))
    dev_report = _evaluate(encoder, head, dev_split, start, config.batch_size)
    return TrainResult(model, dev_report, best[1], history, time.perf_counter() - t0)


def _num_layers(encoder: SentenceEncoder) -> int:
    return int(encoder.model.config.num_hidden_layers)


def with_metrics(
    config: HeadConfig, metrics: dict[str, object], training: dict[str, object]
) -> HeadConfig:
    """A copy of `config` carrying the metrics and training facts its model card shows."""
    return replace(config, metrics=dict(metrics), training=dict(training))
