"""One person's taste: which of several candidate responses they will react to best.

Online PPO takes one reaction per turn and moves even the tiny embedded model
slowly (within a session its style barely shifts, even with a noiseless score),
while a linear model on sentence embeddings learns a person's taste from a
handful of reactions. So with `[policy] candidates` > 1 the GPT policy samples several
responses and, once this model has seen `min_samples` reactions of the current
user, speaks the one it predicts they will like best (until then the global
reward model ranks them); PPO keeps adapting the generator underneath.

The model is ridge regression of the Learn score on a learned reading of the
reply: phi(text) = EMBED_SCALE * the text model's sentence embedding of it
(MiniLM, L2-normalised), and nothing else. There are no hand-picked cues: the
word count, "?" and "!" counts of feature version 2 are gone, because they were
chosen to match what the simulator's appraisal read (`sim.appraisal` then
counted the same marks) and so showed nothing about people; which directions of
the embedding matter to a person is learnt from their reactions alone
(tests/pepper_app/policy/test_preference.py checks that the features are a
function of the embedding alone and that `pepper_app.policy` never imports the
simulator). It is solved in closed form from sufficient statistics (n, sums,
X^T X, X^T y): an update is O(d^2), nothing is replayed, and the state saved per
user is just those statistics. A model saved under another feature version is
ignored with a warning (the user's taste is learnt afresh); the measured gain
of the ranking is in README.md ("Personalisation") and CHANGELOG.md.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from safetensors import SafetensorError
from safetensors.numpy import load_file, save_file

from pepper_app.core.atomic import atomic_path
from pepper_app.core.errors import ConfigError, DataError

log = logging.getLogger(__name__)

Embedder = Callable[[Sequence[str]], np.ndarray]
PREFERENCE_FILE = "preference.safetensors"
MIN_SAMPLES = 6
RIDGE = 1.0
EMBED_SCALE = 1.0
FEATURES_VERSION = 3


class PreferenceModel:
    """Ridge regression of a user's reaction score on response embeddings alone."""

    def __init__(
        self, embed: Embedder, *, ridge: float = RIDGE, min_samples: int = MIN_SAMPLES
    ) -> None:
        if not ridge > 0:
            raise ConfigError("PreferenceModel", "ridge", ridge, "a number > 0")
        if min_samples < 2:
            raise ConfigError("PreferenceModel", "min_samples", min_samples, "an integer >= 2")
        self._embed = embed
        self.ridge = ridge
        self.min_samples = min_samples
        self._dim: int | None = None
        self.reset()

    def empty_like(self) -> PreferenceModel:
        """A new model with this one's embedder and settings, holding no reactions."""
        return PreferenceModel(self._embed, ridge=self.ridge, min_samples=self.min_samples)

    def reset(self) -> None:
        """Forget everything (a user seen for the first time)."""
        self.n = 0
        self._sum_x: np.ndarray | None = None
        self._sum_y = 0.0
        self._xx: np.ndarray | None = None
        self._xy: np.ndarray | None = None
        self._w: np.ndarray | None = None

    @property
    def ready(self) -> bool:
        """Enough reactions seen to rank by this user's taste."""
        return self.n >= self.min_samples

    def features(self, texts: Sequence[str]) -> np.ndarray:
        """(n, dim) float64: EMBED_SCALE * each text's sentence embedding, as embedded.

        The embedder's vectors are taken as given (the text model's are L2-normalised).

        A function of the embedding alone: two texts the embedder maps to the
        same vector get the same features, whatever their length or punctuation.

        Raises:
            ValueError: the embedder returned a shape other than (n, dim).
        """
        emb = np.asarray(self._embed(list(texts)), dtype=np.float64)
        if emb.ndim != 2 or emb.shape[0] != len(texts):
            raise ValueError(f"embedder returned shape {emb.shape} for {len(texts)} texts")
        return EMBED_SCALE * emb

    def observe(self, text: str, score: float) -> None:
        """Add one (response, reaction score) pair; non-finite scores are ignored."""
        if not text.strip() or not math.isfinite(score):
            return
        (x,) = self.features([text])
        if self._xx is None:
            self._dim = x.shape[0]
            self._sum_x = np.zeros(self._dim)
            self._xx = np.zeros((self._dim, self._dim))
            self._xy = np.zeros(self._dim)
        assert self._sum_x is not None and self._xy is not None
        self.n += 1
        self._sum_x += x
        self._sum_y += score
        self._xx += np.outer(x, x)
        self._xy += score * x
        self._w = None

    def _weights(self) -> tuple[np.ndarray, np.ndarray, float]:
        assert self._xx is not None and self._sum_x is not None and self._xy is not None
        mean_x = self._sum_x / self.n
        mean_y = self._sum_y / self.n
        if self._w is None:
            sxx = self._xx - self.n * np.outer(mean_x, mean_x)
            sxy = self._xy - self.n * mean_x * mean_y
            self._w = np.linalg.solve(sxx + self.ridge * np.eye(sxx.shape[0]), sxy)
        return self._w, mean_x, mean_y

    def predict(self, texts: Sequence[str]) -> list[float]:
        """The score this user is predicted to give each text; ValueError before `ready`."""
        if not self.ready:
            raise ValueError(
                f"preference model has {self.n} reactions: ranking needs >= {self.min_samples}"
            )
        w, mean_x, mean_y = self._weights()
        return [float(v) for v in mean_y + (self.features(texts) - mean_x) @ w]

    def save(self, directory: Path) -> None:
        """Write the sufficient statistics to `directory/preference.safetensors`."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        tensors = {
            "version": np.array([FEATURES_VERSION], dtype=np.int64),
            "n": np.array([self.n], dtype=np.int64),
            "sum_y": np.array([self._sum_y]),
        }
        if self._xx is not None:
            assert self._sum_x is not None and self._xy is not None
            tensors.update({"sum_x": self._sum_x, "xx": self._xx, "xy": self._xy})
        with atomic_path(directory / PREFERENCE_FILE) as tmp:
            save_file(tensors, str(tmp))

    def load(self, directory: Path) -> bool:
        """Restore what `save` wrote; False (and reset) when `directory` holds none.

        A model of another feature version (one learnt on other features, e.g.
        version 2's style cues) is ignored with a warning: False, and the user's
        taste is learnt afresh (the next save replaces it).

        Raises:
            DataError: the saved model is unreadable, incomplete, or of another
                embedding dimension.
        """
        path = Path(directory) / PREFERENCE_FILE
        self.reset()
        if not path.is_file():
            return False
        try:
            data = load_file(str(path))
            version = int(data["version"][0]) if "version" in data else 1
            n = int(data["n"][0])
            sum_y = float(data["sum_y"][0])
        except (OSError, ValueError, KeyError, SafetensorError) as exc:
            raise DataError(f"{path}: unreadable preference model ({exc})") from exc
        if version != FEATURES_VERSION:
            log.warning(
                "%s: preference model of feature version %d, this app reads version %d: "
                "ignored, this user's taste is learnt afresh",
                path,
                version,
                FEATURES_VERSION,
            )
            return False
        if n > 0:
            missing = {"sum_x", "xx", "xy"} - set(data)
            if missing:
                raise DataError(f"{path}: preference model lacks {', '.join(sorted(missing))}")
            dim = data["sum_x"].shape[0]
            if data["xx"].shape != (dim, dim) or data["xy"].shape != (dim,):
                raise DataError(f"{path}: preference model arrays do not fit together")
            expected = self._dim or self.features(["Hello."]).shape[1]
            if dim != expected:
                raise DataError(
                    f"{path}: preference model of dimension {dim}, this embedder gives "
                    f"{expected}: it was learnt with another text model"
                )
            self._sum_x, self._xx, self._xy = data["sum_x"], data["xx"], data["xy"]
            self._dim = dim
        self.n, self._sum_y = n, sum_y
        return True
