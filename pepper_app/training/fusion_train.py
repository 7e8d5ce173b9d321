"""Train and evaluate the feature- and model-level fusion on simulator data.

    python -m pepper_app.training.fusion_train --out pepper_app/affect/models/fusion

Samples come from the simulator's generator (`sim.dataset.generate_samples`,
imported only by `main`, the one place this module touches the simulator): a
training set and a held-out set drawn with another seed (different individuals
with their own neutral faces and voices). Each set streams through a fresh
`MultimodalEstimator`, so per-user baselines build up as they would in a
session. Both networks train with modality dropout, so they keep working when a
modality is missing. The evaluation reports every single modality (its own
estimator, and the model-level network given that modality alone) beside the
three fusions: emotion accuracy, macro-F1 and valence/arousal MAE; it writes
the weights, `metrics.json`, a bar chart and the model card.
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from pepper_app.affect.base import TurnObservations
from pepper_app.affect.config import AffectConfig
from pepper_app.affect.factory import MultimodalEstimator, TextModel, load_text_model
from pepper_app.affect.fusion import (
    DEFAULT_MODEL_DIR,
    DecisionFusion,
    FeatureFusionNet,
    LearnedFusion,
    encode,
)
from pepper_app.affect.modality import ModalityReading
from pepper_app.core.affect_types import EMOTIONS, Affect
from pepper_app.core.atomic import write_text
from pepper_app.core.model_card import CardSection, table, write_model_card

log = logging.getLogger(__name__)

Readings = dict[str, ModalityReading]


class Sample(Protocol):
    """What training needs of a sample (`sim.dataset.MultimodalSample` has it)."""

    @property
    def person_id(self) -> str: ...
    @property
    def emotion(self) -> str: ...
    @property
    def valence(self) -> float: ...
    @property
    def arousal(self) -> float: ...
    @property
    def text(self) -> str: ...
    @property
    def face(self) -> Sequence[Any]: ...
    @property
    def body(self) -> Sequence[Any]: ...
    @property
    def voice(self) -> Sequence[Any]: ...


class PrecomputedText:
    """Text affect looked up from one batched pass of a real text model over a corpus."""

    def __init__(self, model: TextModel, texts: Sequence[str], batch: int = 64) -> None:
        unique = sorted(set(texts))
        self._by_text: dict[str, Affect] = {}
        for i in tqdm(range(0, len(unique), batch), desc="text affect", leave=False):
            chunk = unique[i : i + batch]
            self._by_text.update(zip(chunk, model.predict(chunk), strict=True))

    def predict(
        self, texts: Sequence[str], contexts: Sequence[Sequence[str]] | None = None
    ) -> list[Affect]:
        return [self._by_text[t] for t in texts]


def stream_readings(
    samples: Sequence[Sample], modalities: Sequence[str], text_model: TextModel | None
) -> list[Readings]:
    """Each sample's modality readings, through a fresh estimator in sample order."""
    config = AffectConfig(modalities=tuple(modalities))
    estimator = MultimodalEstimator(config, DecisionFusion(), text_model=text_model)
    out = []
    for s in tqdm(samples, desc="modality readings", leave=False):
        obs = TurnObservations(
            text=s.text, face=s.face, body=s.body, voice=s.voice, user_id=s.person_id
        )
        out.append(estimator.read(obs))
    return out


@dataclass(frozen=True)
class Targets:
    """The true emotion index and (valence, arousal) of each sample, row-aligned."""

    emotion: np.ndarray
    va: np.ndarray

    @staticmethod
    def of(samples: Sequence[Sample]) -> Targets:
        return Targets(
            emotion=np.array([EMOTIONS.index(s.emotion) for s in samples]),
            va=np.array([[s.valence, s.arousal] for s in samples], dtype=np.float32),
        )

    def subset(self, index: np.ndarray) -> Targets:
        return Targets(self.emotion[index], self.va[index])


def scores(predicted: Sequence[Affect | None], targets: Targets) -> dict[str, float]:
    """Accuracy, macro-F1 and valence/arousal MAE; a missing estimate counts as neutral."""
    affects = [a if a is not None else Affect.neutral() for a in predicted]
    guess = np.array([EMOTIONS.index(a.emotion) for a in affects])
    va = np.array([[a.valence, a.arousal] for a in affects])
    f1s = []
    for k in range(len(EMOTIONS)):
        tp = float(np.sum((guess == k) & (targets.emotion == k)))
        fp = float(np.sum((guess == k) & (targets.emotion != k)))
        fn = float(np.sum((guess != k) & (targets.emotion == k)))
        f1s.append(0.0 if tp == 0 else 2 * tp / (2 * tp + fp + fn))
    mae = np.abs(va - targets.va).mean(axis=0)
    return {
        "accuracy": float(np.mean(guess == targets.emotion)),
        "macro_f1": float(np.mean(f1s)),
        "valence_mae": float(mae[0]),
        "arousal_mae": float(mae[1]),
        "va_mae": float(mae.mean()),
        "coverage": float(np.mean([a is not None for a in predicted])),
    }


def fit_trust(
    readings: Sequence[Readings],
    targets: Targets,
    modalities: Sequence[str],
    *,
    steps: int = 300,
) -> DecisionFusion:
    """Decision-level trust fitted on training data.

    The weights of each modality for (probabilities, valence, arousal) are
    optimised through the decision rule itself (confidence x trust weighted
    average): Brier score plus the valence and arousal MSE of the fused
    estimate. Each dimension is then scaled so its most trusted modality gets 1.
    """
    n = len(readings)
    present = torch.zeros(len(modalities), n)
    probs = torch.zeros(len(modalities), n, len(EMOTIONS))
    va = torch.zeros(len(modalities), n, 2)
    for j, m in enumerate(modalities):
        for i, r in enumerate(readings):
            if m in r:
                a = r[m].affect
                present[j, i] = a.confidence
                probs[j, i] = torch.tensor(a.probs)
                va[j, i] = torch.tensor([a.valence, a.arousal])
    onehot = torch.eye(len(EMOTIONS))[torch.from_numpy(targets.emotion)]
    truth = torch.from_numpy(targets.va)
    logits = torch.zeros(len(modalities), 3, requires_grad=True)
    optimiser = torch.optim.Adam([logits], lr=0.05)
    for _ in range(steps):
        weight = nn.functional.softplus(logits)[:, None, :] * present[:, :, None]  # (m, n, 3)
        total = weight.sum(dim=0) + 1e-6
        fused_p = (weight[:, :, :1] * probs).sum(dim=0) / total[:, :1]
        fused_va = (weight[:, :, 1:] * va).sum(dim=0) / total[:, 1:]
        loss = ((fused_p - onehot) ** 2).sum(dim=1).mean() + ((fused_va - truth) ** 2).mean() * 2
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    fitted = nn.functional.softplus(logits.detach())
    fitted = fitted / fitted.max(dim=0).values
    trust = {m: tuple(float(x) for x in fitted[j]) for j, m in enumerate(modalities)}
    return DecisionFusion(trust)  # type: ignore[arg-type]


def fit_decision(
    train: Sequence[Readings],
    train_targets: Targets,
    val: Sequence[Readings],
    val_targets: Targets,
    modalities: Sequence[str],
    *,
    epochs: int,
    seed: int,
) -> DecisionFusion:
    """Fit the decision fusion: one calibrator per modality, then the trust in each.

    Each calibrator is a small MLP from the modality's own features and estimate to
    (emotion, V, A); the trust is then fitted on their calibrated estimates. A
    modality without training or validation readings gets no calibrator.
    """
    calibration: dict[str, FeatureFusionNet] = {}
    for m in modalities:
        fit = np.array([i for i, r in enumerate(train) if m in r], dtype=np.int64)
        held = np.array([i for i, r in enumerate(val) if m in r], dtype=np.int64)
        if len(fit) == 0 or len(held) == 0:
            continue
        fusion, _ = train_fusion(
            "feature",
            [train[i] for i in fit],
            train_targets.subset(fit),
            [val[i] for i in held],
            val_targets.subset(held),
            (m,),
            epochs=epochs,
            seed=seed,
            modality_dropout=0.0,
        )
        calibration[m] = fusion.net  # type: ignore[assignment]
    recalibrate = DecisionFusion(calibration=calibration).calibrated
    calibrated = [{m: recalibrate(m, r) for m, r in turn.items()} for turn in train]
    return DecisionFusion(fit_trust(calibrated, train_targets, modalities).trust, calibration)


def _drop_modalities(mask: torch.Tensor, p: float, generator: torch.Generator) -> torch.Tensor:
    keep = (torch.rand(mask.shape, generator=generator) >= p).float() * mask
    empty = keep.sum(dim=1) == 0
    if empty.any():
        # Keep one present modality at random where dropout removed them all.
        noise = torch.rand(mask.shape, generator=generator) * mask
        pick = torch.zeros_like(mask).scatter_(1, noise.argmax(dim=1, keepdim=True), 1.0)
        keep[empty] = (pick * mask)[empty]
    return keep


def train_fusion(
    kind: str,
    train: Sequence[Readings],
    train_targets: Targets,
    val: Sequence[Readings],
    val_targets: Targets,
    modalities: Sequence[str],
    *,
    epochs: int = 60,
    seed: int = 0,
    modality_dropout: float = 0.3,
    lr: float = 3e-3,
    batch: int = 256,
) -> tuple[LearnedFusion, list[dict[str, float]]]:
    """Train one learned fusion; keep the epoch with the lowest validation loss."""
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    fusion = LearnedFusion.create(kind, modalities)
    net = fusion.net
    inputs, mask = encode(train, modalities)
    val_inputs, val_mask = encode(val, modalities)
    y = torch.from_numpy(train_targets.emotion)
    va = torch.from_numpy(train_targets.va)
    val_y = torch.from_numpy(val_targets.emotion)
    val_va = torch.from_numpy(val_targets.va)
    optimiser = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, epochs)
    ce, mse = nn.CrossEntropyLoss(), nn.MSELoss()

    def loss_of(
        logits: torch.Tensor, pred_va: torch.Tensor, yy: torch.Tensor, vv: torch.Tensor
    ) -> torch.Tensor:
        result: torch.Tensor = ce(logits, yy) + 2.0 * mse(pred_va, vv)
        return result

    best: tuple[float, dict[str, torch.Tensor]] = (float("inf"), {})
    history = []
    for epoch in tqdm(range(epochs), desc=f"{kind}-level fusion", leave=False):
        net.train()
        order = torch.randperm(len(train), generator=generator)
        total = 0.0
        for start in range(0, len(train), batch):
            idx = order[start : start + batch]
            m = _drop_modalities(mask[idx], modality_dropout, generator)
            logits, pred_va = net({k: v[idx] for k, v in inputs.items()}, m)
            loss = loss_of(logits, pred_va, y[idx], va[idx])
            optimiser.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            optimiser.step()
            total += float(loss.detach()) * len(idx)
        schedule.step()
        net.eval()
        with torch.inference_mode():
            val_logits, val_pred = net(val_inputs, val_mask)
            val_loss = float(loss_of(val_logits, val_pred, val_y, val_va))
        history.append({"epoch": epoch, "train_loss": total / len(train), "val_loss": val_loss})
        if val_loss < best[0]:
            best = (val_loss, {k: v.detach().clone() for k, v in net.state_dict().items()})
    net.load_state_dict(best[1])
    net.eval()
    return fusion, history


def _predict(fusion: Callable[[Readings], Affect], readings: Sequence[Readings]) -> list[Affect]:
    return [fusion(r) for r in readings]


def evaluate(
    fusions: Mapping[str, LearnedFusion],
    decision: DecisionFusion,
    readings: Sequence[Readings],
    targets: Targets,
    modalities: Sequence[str],
    uncalibrated: DecisionFusion | None = None,
) -> dict[str, dict[str, float]]:
    """Every single modality beside every fusion, on the same held-out samples."""
    results: dict[str, dict[str, float]] = {}
    for m in modalities:
        own = [r[m].affect if m in r else None for r in readings]
        results[f"{m} alone"] = scores(own, targets)
        if "model" in fusions:
            alone = [fusions["model"].fuse({m: r[m]}) if m in r else None for r in readings]
            results[f"{m} alone (model-level net)"] = scores(alone, targets)
        if m in decision.calibration:
            own = [decision.calibrated(m, r[m]).affect if m in r else None for r in readings]
            results[f"{m} alone (calibrated)"] = scores(own, targets)
    results["decision fusion (default trust)"] = scores(
        _predict(DecisionFusion().fuse, readings), targets
    )
    if uncalibrated is not None:
        results["decision fusion (uncalibrated)"] = scores(
            _predict(uncalibrated.fuse, readings), targets
        )
    results["decision fusion"] = scores(_predict(decision.fuse, readings), targets)
    for kind, fusion in fusions.items():
        results[f"{kind} fusion"] = scores(_predict(fusion.fuse, readings), targets)
    if "text" in modalities:
        no_text = [{m: x for m, x in r.items() if m != "text"} for r in readings]
        results["decision fusion, no text"] = scores(_predict(decision.fuse, no_text), targets)
        for kind, fusion in fusions.items():
            results[f"{kind} fusion, no text"] = scores(_predict(fusion.fuse, no_text), targets)
    return results


def best_single(
    results: Mapping[str, Mapping[str, float]], metric: str, lower: bool
) -> tuple[str, float]:
    """The best single-modality row of `results` by `metric` (lowest when `lower`)."""
    singles = {k: v[metric] for k, v in results.items() if " alone" in k}
    name = (min if lower else max)(singles, key=singles.__getitem__)
    return name, singles[name]


def plot(results: Mapping[str, Mapping[str, float]], path: Path) -> None:
    """Bar charts of each method's emotion accuracy and V/A MAE into the PNG `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(1, 2, figsize=(12, 0.35 * len(names) + 1.5), sharey=True)
    for ax, metric, label in (
        (axes[0], "accuracy", "emotion accuracy (higher is better)"),
        (axes[1], "va_mae", "valence/arousal MAE (lower is better)"),
    ):
        values = [results[n][metric] for n in names]
        colours = ["tab:orange" if "fusion" in n else "tab:blue" for n in names]
        ax.barh(names, values, color=colours)
        ax.set_xlabel(label)
        ax.invert_yaxis()
    fig.suptitle("Affect fusion vs single modalities, simulator held-out set")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def record(
    path: Path,
    histories: Mapping[str, Sequence[Mapping[str, float]]],
    results: Mapping[str, Mapping[str, float]],
) -> None:
    """Training curves (one tick per epoch) and the held-out scores as a rerun recording."""
    from pepper_app.record.recording import Viz

    with Viz(path, recording_id="fusion-train", application_id="pepper-app-fusion") as viz:
        for kind, history in histories.items():
            for row in history:
                viz.set_time(float(row["epoch"]), int(row["epoch"]))
                viz.log_scalar(f"fusion/{kind}/train_loss", row["train_loss"])
                viz.log_scalar(f"fusion/{kind}/val_loss", row["val_loss"])
        viz.set_time(0.0, 0)
        for name, r in results.items():
            key = name.replace(" ", "_").replace("(", "").replace(")", "").replace(",", "")
            viz.log_scalar(f"eval/{key}/va_mae", r["va_mae"])
            viz.log_scalar(f"eval/{key}/accuracy", r["accuracy"])


def _card(
    out: Path, summary: Mapping[str, Any], results: Mapping[str, Mapping[str, float]]
) -> None:
    va_name, va_best = summary["best_single_va"]
    acc_name, acc_best = summary["best_single_acc"]
    rows = table(
        ("method", "accuracy", "macro-F1", "valence MAE", "arousal MAE", "V/A MAE"),
        (
            (
                name,
                *(
                    f"{r[key]:.3f}"
                    for key in ("accuracy", "macro_f1", "valence_mae", "arousal_mae", "va_mae")
                ),
            )
            for name, r in results.items()
        ),
    )
    lead = f"""Trained by `pepper_app.training.fusion_train` on the simulator's multimodal samples.

- Command: `{summary["command"]}`
- Data: `sim.dataset.generate_samples` - {summary["n_train"]} training samples (seed
  {summary["seed"]}, {summary["n_val"]} of them held back for model selection) and
  {summary["n_test"]} held-out samples (seed {summary["test_seed"]}: other individuals,
  each with their own neutral face and voice); personas: {", ".join(summary["personas"])}.
- Modalities: {", ".join(summary["modalities"])}. Text affect: {summary["text_model"]}.
- Inputs per modality: its normalised features (per-user baseline removed) and its own
  estimate (7 probabilities, valence, arousal, confidence), plus a presence mask.
- feature: masked concatenation -> MLP (2 x 64, GELU). model: one token per modality
  (linear projection + learned modality embedding) and a summary token, 2-layer
  transformer encoder (width 32, 4 heads), missing modalities masked out of attention.
- Training: AdamW lr 3e-3, cosine schedule, {summary["epochs"]} epochs, modality dropout 0.3,
  loss = cross-entropy + 2 * MSE(valence, arousal); the epoch with the lowest validation
  loss is kept. {summary["train_seconds"]:.0f} s on {summary["machine"]}.
- decision (the default fusion): each modality's estimate recalibrated by a small MLP of
  its own (features and estimate -> emotion, valence, arousal; 2 x 64, GELU, trained as
  above without modality dropout; `decision.safetensors`), then a confidence x trust
  weighted average, the trust of each calibrated modality for (probabilities, valence,
  arousal) fitted through the decision rule on the same training split (`decision.json`).

"X alone" is that modality's own estimator; "X alone (calibrated)" is it after its
calibrator, the decision the default fusion weighs; "X alone (model-level net)" is the
trained model-level fusion given only that modality. "decision fusion (uncalibrated)" is
the same rule over the raw estimates with trust fitted to them; "(default trust)" uses the
hand-set table of `pepper_app.affect.fusion.TRUST`."""
    results_body = f"""{rows}

Best single modality (V/A MAE): {va_name} at {va_best:.3f};
best single modality (accuracy): {acc_name} at {acc_best:.3f}."""
    limits = """Simulated people only: the simulator's generative model decides how informative each
modality is, so these figures say the fusion works as designed, not how it does on real
people. Retrain when the text model or a feature extractor changes (its inputs shift)."""
    write_model_card(
        out,
        "Affect fusion (decision-, feature- and model-level)",
        lead,
        [CardSection("Held-out results", results_body), CardSection("Limits", limits)],
    )


def run(
    samples_fn: Callable[[int, int], Sequence[Sample]],
    *,
    out: Path,
    n_per_persona: int,
    n_test_per_persona: int,
    epochs: int,
    seed: int,
    modalities: Sequence[str],
    personas: Sequence[str],
    command: str,
    recording: Path | None = None,
) -> dict[str, Any]:
    """Generate, stream, train both fusions, evaluate, write everything under `out`."""
    train_samples = samples_fn(n_per_persona, seed)
    test_samples = samples_fn(n_test_per_persona, seed + 1000)
    text_model: TextModel | None = None
    text_name = "not used"
    if "text" in modalities:
        loaded = load_text_model(AffectConfig())
        if loaded is None:
            modalities = [m for m in modalities if m != "text"]
            text_name = "unavailable when trained (text left out)"
        else:
            text_name = "TextAffectModel.load_default() (pepper_app/affect/models/text)"
            texts = [s.text for s in (*train_samples, *test_samples)]
            text_model = PrecomputedText(loaded, texts)
    train_readings = stream_readings(train_samples, modalities, text_model)
    test_readings = stream_readings(test_samples, modalities, text_model)
    targets = Targets.of(train_samples)
    test_targets = Targets.of(test_samples)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(train_samples))
    n_val = len(order) // 6
    val_idx, fit_idx = order[:n_val], order[n_val:]

    fit, fit_targets = [train_readings[i] for i in fit_idx], targets.subset(fit_idx)
    val, val_targets = [train_readings[i] for i in val_idx], targets.subset(val_idx)

    started = time.perf_counter()
    fusions: dict[str, LearnedFusion] = {}
    histories = {}
    for kind in ("feature", "model"):
        fusion, history = train_fusion(
            kind, fit, fit_targets, val, val_targets, modalities, epochs=epochs, seed=seed
        )
        fusion.info["trained_on"] = {
            "n": len(fit_idx),
            "seed": seed,
            "modalities": list(modalities),
        }
        fusions[kind] = fusion
        histories[kind] = history
    train_seconds = time.perf_counter() - started

    decision = fit_decision(
        fit, fit_targets, val, val_targets, modalities, epochs=epochs, seed=seed
    )
    uncalibrated = fit_trust(fit, fit_targets, modalities)
    results = evaluate(
        fusions, decision, test_readings, test_targets, modalities, uncalibrated=uncalibrated
    )
    out.mkdir(parents=True, exist_ok=True)
    for fusion in fusions.values():
        fusion.save(out)
    decision.save(out, {"fitted_on": {"n": len(fit_idx), "seed": seed}})
    summary: dict[str, Any] = {
        "command": command,
        "seed": seed,
        "test_seed": seed + 1000,
        "n_train": len(train_samples),
        "n_val": int(n_val),
        "n_test": len(test_samples),
        "personas": list(personas),
        "modalities": list(modalities),
        "text_model": text_name,
        "epochs": epochs,
        "train_seconds": train_seconds,
        "machine": f"{platform.machine()} CPU, {torch.get_num_threads()} threads",
        "best_single_va": best_single(results, "va_mae", lower=True),
        "best_single_acc": best_single(results, "accuracy", lower=False),
    }
    write_text(
        out / "metrics.json",
        json.dumps({"summary": summary, "results": results, "history": histories}, indent=1) + "\n",
    )
    plot(results, out / "fusion_eval.png")
    _card(out, summary, results)
    if recording is not None:
        record(recording, histories, results)
    return {"summary": summary, "results": results}


def main(argv: Sequence[str] | None = None) -> int:
    """Fit and compare the fusions on simulated samples, writing the model dir; exit code."""
    parser = argparse.ArgumentParser(
        prog="python -m pepper_app.training.fusion_train", description=__doc__
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_MODEL_DIR)
    parser.add_argument("--n-per-persona", type=int, default=800)
    parser.add_argument("--n-test-per-persona", type=int, default=300)
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-text", action="store_true", help="train without the text modality")
    parser.add_argument("--json", action="store_true", help="end with a one-line JSON summary")
    parser.add_argument("--record", type=Path, help="also write a rerun recording (.rrd)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (tiny nets)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    torch.set_num_threads(args.threads)
    from sim.dataset import generate_samples
    from sim.personas import PERSONAS

    modalities = ["face", "body", "voice"] if args.no_text else ["text", "face", "body", "voice"]
    command = "python -m pepper_app.training.fusion_train " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    report = run(
        lambda n, seed: generate_samples(n, seed),
        out=args.out,
        n_per_persona=args.n_per_persona,
        n_test_per_persona=args.n_test_per_persona,
        epochs=args.epochs,
        seed=args.seed,
        modalities=modalities,
        personas=list(PERSONAS),
        command=command.strip(),
        recording=args.record,
    )
    results = report["results"]
    width = max(len(k) for k in results)
    print(f"{'method':<{width}}  accuracy  macro_f1  valence_mae  arousal_mae  va_mae")
    for name, r in results.items():
        print(
            f"{name:<{width}}  {r['accuracy']:8.3f}  {r['macro_f1']:8.3f}  {r['valence_mae']:11.3f}"
            f"  {r['arousal_mae']:11.3f}  {r['va_mae']:6.3f}"
        )
    if args.json:
        best_name, best_va = report["summary"]["best_single_va"]
        print(
            json.dumps(
                {
                    "best_single": best_name,
                    "best_single_va_mae": best_va,
                    "model_va_mae": results["model fusion"]["va_mae"],
                    "feature_va_mae": results["feature fusion"]["va_mae"],
                    "decision_va_mae": results["decision fusion"]["va_mae"],
                    "model_accuracy": results["model fusion"]["accuracy"],
                    "out": str(args.out),
                }
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
