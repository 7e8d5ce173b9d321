"""The GPT policy's coherence ranking term: fluency log-probs, and what the ranking picks."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from pepper_app.core.affect_types import EMOTIONS, Affect, FusedAffect
from pepper_app.core.dialogue import PolicyContext
from pepper_app.policy.coherence import CoherenceTerm
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.gpt import GptPolicy, _coherence_term
from pepper_app.policy.lm import load_lm


@pytest.fixture
def policy(tmp_path: Path, tiny_lm, tiny_tokenizer) -> GptPolicy:
    model, _ = tiny_lm(0)
    model.save_pretrained(tmp_path / "lm")
    tiny_tokenizer.save_pretrained(tmp_path / "lm")
    return GptPolicy(load_lm(tmp_path / "lm", device="cpu"), candidates=3, personalise=False)


def test_candidate_logprobs_equal_a_full_pass_per_candidate(policy: GptPolicy) -> None:
    ctx = PolicyContext(user_id="u", topic="travel", user_text="I just got back from Lisbon!")
    _, ids = policy.prompt_ids(ctx)
    texts = ["a lovely day.", "a cat and a dog, and a fish.", "yes"]
    fast = policy.candidate_logprobs(ids, texts)
    tokenizer, model = policy.lm.tokenizer, policy.lm.model
    eos = tokenizer.eos_token_id
    for text, got in zip(texts, fast, strict=True):
        row = tokenizer(" " + text, add_special_tokens=False)["input_ids"] + [eos]
        with torch.no_grad():
            logits = model(input_ids=torch.tensor([ids + row])).logits[0]
        logp = torch.log_softmax(logits.float(), dim=-1)
        want = sum(float(logp[len(ids) - 1 + j, t]) for j, t in enumerate(row)) / len(row)
        assert got == pytest.approx(want, abs=1e-4)
    assert policy.candidate_logprobs(ids, []) == []


def _sad(user_text: str) -> PolicyContext:
    probs = tuple(1.0 if e == "sadness" else 0.0 for e in EMOTIONS)
    affect = FusedAffect(fused=Affect(probs, -0.6, -0.3, 1.0, "label"))
    return PolicyContext(user_id="u", topic="pets", user_text=user_text, affect=affect)


def test_the_ranking_term_turns_the_choice_from_cheer_to_comfort(policy: GptPolicy) -> None:
    cheer, comfort = "Brilliant! How lovely!", "I'm so sorry about your cat."
    policy.sample = lambda prompt_ids, n: [cheer, comfort]  # type: ignore[method-assign]
    policy.scorer = lambda texts: [1.0 if t == cheer else -0.5 for t in texts]
    ctx = _sad("My cat has been ill all week.")
    assert policy.respond(ctx).text == cheer  # the psychological reward alone likes cheer

    def encode(texts: Sequence[str]) -> np.ndarray:
        return np.asarray([[1.0, float("cat" in t)] for t in texts]) / np.sqrt(2.0)

    policy.coherence = CoherenceTerm(relevance_weight=1.0, congruence_weight=3.0, encode=encode)
    response = policy.respond(ctx)
    assert response.text == comfort
    assert response.predicted_reward == pytest.approx(-0.5)  # still the reward, not the bonus
    assert response.alternatives[0][0] == cheer


def test_all_zero_weights_or_one_candidate_switch_the_term_off() -> None:
    off = PolicyConfig(relevance_weight=0.0, congruence_weight=0.0, fluency_weight=0.0)
    assert _coherence_term(off, None) is None
    assert _coherence_term(PolicyConfig(candidates=1), None) is None
    term = _coherence_term(PolicyConfig(), None)
    assert term is not None and term.congruence_weight == PolicyConfig().congruence_weight


def test_a_late_turn_keeps_only_the_congruence_part(policy: GptPolicy) -> None:
    cheer, comfort = "Brilliant! How lovely!", "I'm so sorry about your cat."
    policy.sample = lambda prompt_ids, n: [cheer, comfort]  # type: ignore[method-assign]
    policy.scorer = lambda texts: [1.0 if t == cheer else -0.5 for t in texts]
    encoded: list[Sequence[str]] = []

    def encode(texts: Sequence[str]) -> np.ndarray:
        encoded.append(texts)
        return np.ones((len(texts), 2)) / np.sqrt(2.0)

    policy.coherence = CoherenceTerm(
        relevance_weight=1.0, congruence_weight=3.0, fluency_weight=1.0, encode=encode
    )
    policy.coherence_budget_s = 0.0  # every turn is late
    response = policy.respond(_sad("My cat has been ill all week."))
    assert response.text == comfort and response.extras["coherence_late"] == 1.0
    assert encoded == []
    policy.coherence_budget_s = None
    assert policy.respond(_sad("My cat is ill.")).extras["coherence_late"] == 0.0
    assert len(encoded) == 1


def test_a_grief_line_read_as_neutral_gets_sympathy_not_the_cheer_the_reward_likes(
    policy: GptPolicy,
) -> None:
    cheer, comfort = "How wonderful, what a day!", "That's so sad."
    policy.sample = lambda prompt_ids, n: [cheer, comfort]  # type: ignore[method-assign]
    policy.scorer = lambda texts: [0.95 if t == cheer else -0.85 for t in texts]
    neutral = tuple(1.0 if e == "neutral" else 0.0 for e in EMOTIONS)
    affect = FusedAffect(fused=Affect(neutral, 0.0, 0.0, 0.6, "text"))
    ctx = PolicyContext(
        user_id="u", topic="family", user_text="My grandfather passed away.", affect=affect
    )
    policy.coherence = CoherenceTerm(relevance_weight=0.0, congruence_weight=3.0)
    response = policy.respond(ctx)
    assert response.text == comfort
    assert response.predicted_reward == pytest.approx(-0.85)
    # a line without a sadness word, read as neutral: the reward's cheer stands
    assert policy.respond(replace(ctx, user_text="We went to the park.")).text == cheer
