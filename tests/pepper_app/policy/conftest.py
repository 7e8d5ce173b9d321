"""Settings for the PPO tests (the tiny GPT-2s they train come from `tests/conftest.py`)."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread() -> None:
    """Eight people share two cores: one thread per test avoids oversubscription."""
    torch.set_num_threads(1)
