"""Fixtures shared by every test package: a virtual clock, seeded randomness, a
child process that takes SIGINT, the shipped text model (loaded once per run), a
tiny byte-level tokenizer trained here and tiny random GPT-2s on it (nothing downloaded)."""

from __future__ import annotations

import os
import random
import signal
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from pepper_app.core.clock import VirtualClock

# The suite runs the GPT policy on the embedded tiny model unless a test names
# another LM (`[policy] lm`, `--lm`): the default base, gemma-3-270m, has its own
# tests (tests/pepper_app/policy/test_gemma*.py). Subprocesses inherit this.
os.environ.setdefault("PEPPER_APP_LM", "tiny")

if TYPE_CHECKING:
    from transformers import GPT2LMHeadModel, PreTrainedTokenizerFast

    from pepper_app.affect.text import TextAffectModel

EOS = "<|endoftext|>"
TOKENIZER_TEXT = [
    "Robot: Shall we talk about travel? User: I just got back from Lisbon!",
    "Robot: What a lovely day. User: yes, a lovely day at the park.",
    "Robot: Do you have a pet? User: a cat and a dog, and a fish.",
    "Robot: I am sorry to hear that. User: thanks, it was a hard week.",
]

LMFactory = Callable[[int], tuple["GPT2LMHeadModel", "GPT2LMHeadModel"]]


# Hypothesis profiles for the fuzz tests: "ci" (moderate, derandomized, a deadline per
# example) unless HYPOTHESIS_PROFILE=soak asks for ten times more, with random seeds.
settings.register_profile(
    "ci",
    max_examples=60,
    deadline=2000,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,
)
settings.register_profile(
    "soak",
    max_examples=600,
    deadline=5000,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture(autouse=True)
def _seeded() -> None:
    random.seed(0)
    np.random.seed(0)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="session")
def interruptible() -> Callable[[], None]:
    """A `preexec_fn` for children the test stops with SIGINT (Ctrl-C).

    A shell starts a background job with SIGINT ignored, a child inherits that,
    and Python then installs no KeyboardInterrupt handler: under a CI job run in
    the background the Ctrl-C tests' children ignored the signal.
    """
    return _default_sigint


@pytest.fixture(scope="session")
def text_model() -> TextAffectModel:
    """The shipped MiniLM text emotion model, loaded once for the whole run (read-only)."""
    from pepper_app.affect.text import TextAffectModel

    return TextAffectModel.load_default()


@pytest.fixture(scope="session")
def tiny_tokenizer() -> PreTrainedTokenizerFast:
    """A 300-token byte-level BPE tokenizer with `<|endoftext|>` as BOS/EOS (no pad)."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=300,
        special_tokens=[EOS],
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tok.train_from_iterator(TOKENIZER_TEXT * 4, trainer=trainer)
    return PreTrainedTokenizerFast(tokenizer_object=tok, eos_token=EOS, bos_token=EOS)


@pytest.fixture(scope="session")
def tiny_lm(tiny_tokenizer: PreTrainedTokenizerFast) -> LMFactory:
    """make(seed) -> (policy, reference): identical random tiny GPT-2s, fresh per call.

    Random weights and a 2-layer, 64-wide trunk keep every PPO step to milliseconds.
    """
    import copy

    import torch
    from transformers import GPT2Config, GPT2LMHeadModel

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
