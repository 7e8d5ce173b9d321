"""Settings and a toy reward for the PPO tests (the tiny GPT-2s come from `tests/conftest.py`)."""

from __future__ import annotations

from collections.abc import Sequence

import pytest
import torch


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread() -> None:
    """Eight people share two cores: one thread per test avoids oversubscription."""
    torch.set_num_threads(1)


class FractionOfA:
    """A toy reward: the fraction of a response's letters that are 'a' (0 without letters).

    Cheap and deterministic, and a tiny random model learns it within a few steps.
    """

    def score(self, texts: Sequence[str]) -> list[float]:
        out = []
        for t in texts:
            letters = [c for c in t if c.isalpha()]
            out.append(letters.count("a") / len(letters) if letters else 0.0)
        return out
