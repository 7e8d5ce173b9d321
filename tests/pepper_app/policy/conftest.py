"""Settings and a toy reward for the PPO tests (the tiny GPT-2s come from `tests/conftest.py`).

`gemma_lm` is gemma-3-270m, the default base, loaded once per session from the
user's model cache (`pepper_app.policy.gemma`): the first run on a machine
converts it from the wheel, every later run (and CI on the same machine) reuses
that conversion.
"""

from __future__ import annotations

from collections.abc import Sequence

import pytest
import torch

from pepper_app.policy.ct2_engine import Ct2Engine, gemma_ct2_dir, stop_token_ids
from pepper_app.policy.lm import GEMMA3, LoadedLM, load_lm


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


@pytest.fixture(scope="session")
def gemma_lm() -> LoadedLM:
    """gemma-3-270m for torch use, shared by every test of the session."""
    return load_lm(GEMMA3, device="cpu")


@pytest.fixture(scope="session")
def gemma_engine(gemma_lm: LoadedLM) -> Ct2Engine:
    """The CTranslate2 int8 export of gemma-3-270m (from the user cache), one per session."""
    return Ct2Engine(gemma_ct2_dir(), gemma_lm.tokenizer, stop_token_ids(gemma_lm.tokenizer))
