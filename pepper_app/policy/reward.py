"""Reward models: the psychological reward r of a response text, read off the circumplex.

- `LMRewardModel` is the paper's Algorithm 1: a linear head on the LM's pooled
  (mean over tokens) last hidden state predicting the 7 MELD emotions and (V, A),
  trained with cross-entropy + MSE on MELD train, dev for model selection. r is
  the expectation of the circumplex reward under the predicted emotion
  probabilities, surprise signed by the predicted valence.
- `MiniLMRewardModel` wraps the affect package's text model (all-MiniLM-L6-v2
  embeddings and a trained emotion head): the stronger default.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from pepper_app.affect.circumplex import expected_reward, va
from pepper_app.core.affect_types import EMOTIONS
from pepper_app.core.atomic import atomic_path, write_text
from pepper_app.core.errors import DataError

if TYPE_CHECKING:
    from pepper_app.affect.meld import MeldUtterance
    from pepper_app.affect.text import TextAffectModel

HEAD_FILE = "head.safetensors"
META_FILE = "reward_head.json"
N_OUT = len(EMOTIONS) + 2  # 7 emotion logits, then valence and arousal


class RewardModel(Protocol):
    """Scores candidate texts by the psychological reward they are expected to earn."""

    def score(self, texts: Sequence[str]) -> list[float]:
        """The psychological reward r in [-1.2, 1.2] of each text."""
        ...


class MiniLMRewardModel:
    """r from the affect package's MiniLM text model (imported lazily: it is heavy)."""

    def __init__(self, model: TextAffectModel | None = None) -> None:
        if model is None:
            from pepper_app.affect.text import TextAffectModel

            model = TextAffectModel.load_default()
        self.model = model

    def score(self, texts: Sequence[str]) -> list[float]:
        from pepper_app.affect.circumplex import affect_reward

        return [affect_reward(a) for a in self.model.predict(list(texts))]


class RewardHead(nn.Module):
    """Standardise the pooled features, then one linear map to 7 logits + (V, A)."""

    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, hidden_size: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(hidden_size))
        self.register_buffer("std", torch.ones(hidden_size))
        self.linear = nn.Linear(hidden_size, N_OUT)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        result: torch.Tensor = self.linear((features - self.mean) / self.std)
        return result


@dataclass(frozen=True)
class FitReport:
    """How fitting the reward head went: the best dev epoch and its scores."""

    epochs: int
    best_epoch: int
    dev_weighted_f1: float
    dev_accuracy: float
    dev_va_mse: float
    n_train: int
    n_dev: int


def _targets(utterances: Sequence[MeldUtterance]) -> tuple[torch.Tensor, torch.Tensor]:
    labels = torch.tensor([EMOTIONS.index(u.emotion) for u in utterances], dtype=torch.long)
    va_targets = torch.tensor([va(u.emotion, u.sentiment) for u in utterances])
    return labels, va_targets.float()


def _weighted_f1(labels: np.ndarray, preds: np.ndarray) -> float:
    from sklearn.metrics import f1_score

    return float(f1_score(labels, preds, average="weighted", zero_division=0))


class LMRewardModel:
    """Algorithm 1: the LM's pooled sentence embedding -> emotions and (V, A) -> r."""

    def __init__(
        self, lm: nn.Module, tokenizer: Any, head: RewardHead, *, max_tokens: int = 64
    ) -> None:
        self.lm: Any = lm
        self.tokenizer = tokenizer
        self.head = head
        self.max_tokens = max_tokens
        self.device = next(lm.parameters()).device
        self.head.to(self.device)

    @staticmethod
    def _hidden_size(lm: Any) -> int:
        return int(lm.config.hidden_size)

    @torch.no_grad()
    def embed(self, texts: Sequence[str], batch_size: int = 64) -> torch.Tensor:
        """Mean of the last hidden state over each text's tokens, (N, hidden)."""
        pad = self.tokenizer.pad_token_id
        if pad is None:
            pad = self.tokenizer.eos_token_id or 0
        out = []
        for start in range(0, len(texts), batch_size):
            rows = []
            for text in texts[start : start + batch_size]:
                ids = self.tokenizer(text, add_special_tokens=False)["input_ids"]
                rows.append(ids[: self.max_tokens] or [pad])
            width = max(len(r) for r in rows)
            ids_t = torch.full((len(rows), width), pad, dtype=torch.long)
            mask = torch.zeros((len(rows), width), dtype=torch.long)
            for i, r in enumerate(rows):
                ids_t[i, : len(r)] = torch.tensor(r)
                mask[i, : len(r)] = 1
            ids_t, mask = ids_t.to(self.device), mask.to(self.device)
            hidden = self.lm(
                input_ids=ids_t,
                attention_mask=mask,
                output_hidden_states=True,
                logits_to_keep=1,
            ).hidden_states[-1]
            m = mask.unsqueeze(-1).to(hidden.dtype)
            out.append(((hidden * m).sum(1) / m.sum(1)).float())
        return torch.cat(out) if out else torch.zeros((0, self._hidden_size(self.lm)))

    @torch.no_grad()
    def predict(self, texts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        """(emotion probabilities (N, 7), (valence, arousal) (N, 2))."""
        out = self.head(self.embed(texts))
        return torch.softmax(out[:, : len(EMOTIONS)], dim=-1), out[:, len(EMOTIONS) :]

    def score(self, texts: Sequence[str]) -> list[float]:
        if not texts:
            return []
        probs, va_pred = self.predict(texts)
        return [
            expected_reward(p.tolist(), surprise_sign=1.0 if v >= 0 else -1.0)
            for p, v in zip(probs, va_pred[:, 0].tolist(), strict=True)
        ]

    @classmethod
    def fit(
        cls,
        lm: nn.Module,
        tokenizer: Any,
        train: Sequence[MeldUtterance],
        dev: Sequence[MeldUtterance],
        *,
        epochs: int = 300,
        learning_rate: float = 1e-2,
        va_weight: float = 1.0,
        seed: int = 0,
    ) -> tuple[LMRewardModel, FitReport]:
        """Train the head (LM frozen) with CE + MSE; keep the epoch with the best dev F1.

        Raises:
            DataError: the train or dev split is empty.
        """
        if not train or not dev:
            raise DataError("LM reward model: MELD train and dev splits must both be non-empty")
        head = RewardHead(cls._hidden_size(lm))
        model = cls(lm, tokenizer, head)
        x_train, x_dev = model.embed([u.text for u in train]), model.embed([u.text for u in dev])
        y_train, va_train = (t.to(model.device) for t in _targets(train))
        y_dev, va_dev = _targets(dev)
        head.mean.copy_(x_train.mean(0))
        head.std.copy_(x_train.std(0).clamp(min=1e-6))
        torch.manual_seed(seed)
        nn.init.normal_(head.linear.weight, std=0.01)
        nn.init.zeros_(head.linear.bias)
        optim = torch.optim.Adam(head.parameters(), lr=learning_rate, weight_decay=1e-4)
        n_emo = len(EMOTIONS)
        best = (-math.inf, 0, 0.0, 0.0)
        best_state = {k: v.clone() for k, v in head.state_dict().items()}
        for epoch in range(1, epochs + 1):
            out = head(x_train)
            loss = nn.functional.cross_entropy(out[:, :n_emo], y_train)
            loss = loss + va_weight * nn.functional.mse_loss(out[:, n_emo:], va_train)
            optim.zero_grad()
            loss.backward()
            optim.step()
            if epoch % 10 == 0 or epoch == epochs:
                with torch.no_grad():
                    dev_out = head(x_dev).cpu()
                preds = dev_out[:, :n_emo].argmax(1).numpy()
                f1 = _weighted_f1(y_dev.numpy(), preds)
                if f1 > best[0]:
                    acc = float((preds == y_dev.numpy()).mean())
                    mse = float(nn.functional.mse_loss(dev_out[:, n_emo:], va_dev))
                    best = (f1, epoch, acc, mse)
                    best_state = {k: v.clone() for k, v in head.state_dict().items()}
        head.load_state_dict(best_state)
        report = FitReport(
            epochs=epochs,
            best_epoch=best[1],
            dev_weighted_f1=best[0],
            dev_accuracy=best[2],
            dev_va_mse=best[3],
            n_train=len(train),
            n_dev=len(dev),
        )
        return model, report

    def save(self, path: Path, *, lm_name: str, report: FitReport | None = None) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().cpu().contiguous() for k, v in self.head.state_dict().items()}
        with atomic_path(path / HEAD_FILE) as tmp:
            save_file(state, str(tmp))
        meta: dict[str, Any] = {
            "lm": lm_name,
            "hidden_size": self._hidden_size(self.lm),
            "outputs": [*EMOTIONS, "valence", "arousal"],
            "max_tokens": self.max_tokens,
        }
        if report is not None:
            meta["fit"] = report.__dict__
        write_text(path / META_FILE, json.dumps(meta, indent=1))

    @classmethod
    def load(cls, path: Path, lm: nn.Module, tokenizer: Any) -> LMRewardModel:
        """The reward head saved in `path`, on `lm` (which must be the LM it was trained on).

        Raises:
            DataError: `path` holds no head; its metadata is not a UTF-8 JSON object
                (or nests too deep); its weights do not load (truncated, damaged,
                another shape); or the head's hidden size is not `lm`'s.
        """
        path = Path(path)
        if not (path / HEAD_FILE).is_file() or not (path / META_FILE).is_file():
            raise DataError(
                f"{path}: no LM reward head ({HEAD_FILE} and {META_FILE} expected); "
                "train one with `pepper-app policy train --reward lm --meld DIR`"
            )
        try:
            meta = json.loads((path / META_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError, RecursionError) as exc:
            # ValueError: not UTF-8, not JSON, or an int past the digit limit.
            reason = "nested too deep" if isinstance(exc, RecursionError) else str(exc)
            raise DataError(
                f"{path / META_FILE}: unreadable reward-head metadata ({reason}); expected "
                "the UTF-8 JSON object `policy train --reward lm` writes"
            ) from exc
        if not isinstance(meta, dict):
            raise DataError(f"{path / META_FILE}: a JSON {type(meta).__name__}: expected an object")
        max_tokens = meta.get("max_tokens", 64)
        if isinstance(max_tokens, bool) or not isinstance(max_tokens, int) or max_tokens < 1:
            raise DataError(
                f"{path / META_FILE}: max_tokens = {max_tokens!r}: expected a whole number >= 1"
            )
        hidden = cls._hidden_size(lm)
        if meta.get("hidden_size") != hidden:
            raise DataError(
                f"{path}: reward head was trained on an LM with hidden size "
                f"{meta.get('hidden_size')} ({meta.get('lm')}); this LM has {hidden}"
            )
        head = RewardHead(hidden)
        try:
            head.load_state_dict(load_file(str(path / HEAD_FILE)))
        except (OSError, ValueError, RuntimeError, SafetensorError) as exc:
            # RuntimeError: load_state_dict's missing/unexpected keys or wrong shapes.
            raise DataError(
                f"{path / HEAD_FILE}: cannot load the reward head ({type(exc).__name__}: {exc})"
            ) from exc
        return cls(lm, tokenizer, head, max_tokens=max_tokens)
