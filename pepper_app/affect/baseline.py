"""Each user's own neutral: the reference a face, body or voice is read against.

A resting face differs from person to person (some mouths turn down at rest,
some voices sit an octave higher), so features are read as deviations from the
user's baseline, not from a population average. The baseline is the median of
the user's first `frames` frames, shrunk toward the population prior while few
frames have been seen, then frozen: an interaction that drifts (the user grows
happier) must not drag the reference along with it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def weighted_median(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Column-wise median of (n, d) `values` where row i counts `weights[i]` times."""
    order = np.argsort(values, axis=0)
    sorted_values = np.take_along_axis(values, order, axis=0)
    cumulative = np.cumsum(weights[order], axis=0)
    half = cumulative[-1] / 2.0
    index = np.argmax(cumulative >= half, axis=0)
    result: np.ndarray = sorted_values[index, np.arange(values.shape[1])]
    return result


class NeutralBaseline:
    """Per-user neutral feature vector from the first frames, with a population prior.

    Each frame counts by its `amount` (1 by default; a voice clip counts its
    seconds of speech), and the baseline freezes once `frames` worth is seen.
    """

    def __init__(
        self, prior: Sequence[float], *, frames: float = 30, prior_weight: float = 5.0
    ) -> None:
        if frames <= 0:
            raise ValueError(f"baseline frames must be > 0, got {frames}")
        self.prior = np.asarray(prior, dtype=np.float64)
        self.frames = frames
        self.prior_weight = prior_weight
        self._seen: dict[str, list[tuple[np.ndarray, float]]] = {}
        self._frozen: dict[str, np.ndarray] = {}

    def _median(self, seen: list[tuple[np.ndarray, float]]) -> np.ndarray:
        values = np.stack([v for v, _ in seen])
        return weighted_median(values, np.array([w for _, w in seen]))

    def baseline(self, user_id: str) -> np.ndarray:
        """The user's current neutral (the prior for a user never seen)."""
        frozen = self._frozen.get(user_id)
        if frozen is not None:
            return frozen
        seen = self._seen.get(user_id)
        if not seen:
            return self.prior.copy()
        n = float(sum(w for _, w in seen))
        weighted_sum: np.ndarray = n * self._median(seen) + self.prior_weight * self.prior
        blended: np.ndarray = weighted_sum / (n + self.prior_weight)
        return blended

    def absorb(self, user_id: str, vectors: np.ndarray, amounts: np.ndarray | None = None) -> None:
        """Add frames (n, d) to the user's baseline until it holds `frames` worth of them."""
        if user_id in self._frozen or vectors.size == 0:
            return
        weights = np.ones(len(vectors)) if amounts is None else np.asarray(amounts, dtype=float)
        seen = self._seen.setdefault(user_id, [])
        total = sum(w for _, w in seen)
        for row, weight in zip(vectors, weights, strict=True):
            if total >= self.frames:
                break
            if weight > 0:
                seen.append((np.asarray(row, dtype=np.float64), float(weight)))
                total += float(weight)
        if total >= self.frames:
            self._frozen[user_id] = self._median(seen)
            del self._seen[user_id]

    def frames_seen(self, user_id: str) -> float:
        if user_id in self._frozen:
            return self.frames
        return sum(w for _, w in self._seen.get(user_id, ()))

    def reset(self, user_id: str) -> None:
        self._seen.pop(user_id, None)
        self._frozen.pop(user_id, None)
