"""Tiny GPT-2 models built in the test (on the shared `tiny_tokenizer`), for the PPO tests.

Random weights and a 2-layer, 64-wide trunk keep every PPO step to milliseconds.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import pytest
import torch
from transformers import GPT2Config, GPT2LMHeadModel, PreTrainedTokenizerFast


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread() -> None:
    """Eight people share two cores: one thread per test avoids oversubscription."""
    torch.set_num_threads(1)


LMFactory = Callable[[int], tuple[GPT2LMHeadModel, GPT2LMHeadModel]]


@pytest.fixture
def tiny_lm(tiny_tokenizer: PreTrainedTokenizerFast) -> LMFactory:
    """make(seed) -> (policy, reference): identical random tiny GPT-2s."""

    def make(seed: int = 0) -> tuple[GPT2LMHeadModel, GPT2LMHeadModel]:
        torch.manual_seed(seed)
        config = GPT2Config(
            n_layer=2,
            n_embd=64,
            n_head=2,
            n_positions=128,
            vocab_size=len(tiny_tokenizer),
            bos_token_id=tiny_tokenizer.eos_token_id,
            eos_token_id=tiny_tokenizer.eos_token_id,
        )
        policy = GPT2LMHeadModel(config).eval()
        return policy, copy.deepcopy(policy)

    return make
