"""Classification metrics for the emotion models (weighted-F1 is MELD's headline figure)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pepper_app.core.affect_types import EMOTIONS


@dataclass(frozen=True)
class ClassificationReport:
    """Scores of `n` predictions; `confusion[i, j]` counts true class i predicted as j."""

    n: int
    accuracy: float
    weighted_f1: float
    macro_f1: float
    per_class_f1: dict[str, float]
    support: dict[str, int]
    confusion: np.ndarray

    def to_dict(self) -> dict[str, object]:
        return {
            "n": self.n,
            "accuracy": self.accuracy,
            "weighted_f1": self.weighted_f1,
            "macro_f1": self.macro_f1,
            "per_class_f1": self.per_class_f1,
            "support": self.support,
        }


def classification_report(
    y_true: Sequence[int] | np.ndarray,
    y_pred: Sequence[int] | np.ndarray,
    labels: Sequence[str] = EMOTIONS,
) -> ClassificationReport:
    """Accuracy, per-class F1, support-weighted and macro F1, and the confusion matrix.

    Args:
        y_true: the true class indices into `labels`.
        y_pred: the predicted class indices, aligned with `y_true`.
        labels: the class names.

    Raises:
        ValueError: the vectors differ in shape, are not 1-D, or are empty.
    """
    t = np.asarray(y_true, dtype=np.int64)
    p = np.asarray(y_pred, dtype=np.int64)
    if t.shape != p.shape or t.ndim != 1 or len(t) == 0:
        raise ValueError(f"need two equal, non-empty label vectors, got {t.shape} and {p.shape}")
    k = len(labels)
    confusion = np.zeros((k, k), dtype=np.int64)
    np.add.at(confusion, (t, p), 1)
    tp = np.diag(confusion).astype(np.float64)
    predicted = confusion.sum(0).astype(np.float64)
    support = confusion.sum(1).astype(np.float64)
    precision = np.divide(tp, predicted, out=np.zeros(k), where=predicted > 0)
    recall = np.divide(tp, support, out=np.zeros(k), where=support > 0)
    denom = precision + recall
    f1 = np.divide(2 * precision * recall, denom, out=np.zeros(k), where=denom > 0)
    present = support > 0
    return ClassificationReport(
        n=len(t),
        accuracy=float(tp.sum() / len(t)),
        weighted_f1=float((f1 * support).sum() / support.sum()),
        macro_f1=float(f1[present].mean()),
        per_class_f1={name: float(f1[i]) for i, name in enumerate(labels)},
        support={name: int(support[i]) for i, name in enumerate(labels)},
        confusion=confusion,
    )


def plot_confusion(
    report: ClassificationReport, path: Path, title: str, labels: Sequence[str] = EMOTIONS
) -> None:
    """Row-normalised confusion matrix with counts, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = report.confusion
    rows = counts.sum(1, keepdims=True)
    norm = np.divide(counts, rows, out=np.zeros(counts.shape), where=rows > 0)
    fig, ax = plt.subplots(figsize=(7, 6))
    image = ax.imshow(norm, cmap="Blues", vmin=0.0, vmax=1.0)
    ax.set_xticks(range(len(labels)), labels, rotation=45, ha="right")
    ax.set_yticks(range(len(labels)), labels)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    for i in range(len(labels)):
        for j in range(len(labels)):
            ax.text(
                j,
                i,
                str(counts[i, j]),
                ha="center",
                va="center",
                color="white" if norm[i, j] > 0.5 else "black",
                fontsize=8,
            )
    ax.set_title(f"{title}\nweighted-F1 {report.weighted_f1:.3f}, accuracy {report.accuracy:.3f}")
    fig.colorbar(image, ax=ax, fraction=0.046, label="fraction of true class")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
