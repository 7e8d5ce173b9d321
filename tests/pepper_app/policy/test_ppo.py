"""PPO pieces on hand-computed cases, and short seeded runs that must learn."""

from __future__ import annotations

import math

import pytest
import torch

from pepper_app.core.errors import ConfigError, DataError
from pepper_app.policy.ppo import (
    PPOConfig,
    PPOTrainer,
    gae,
    per_token_rewards,
    policy_loss,
    response_text_as_sampled,
    value_loss,
    whiten,
)

from .conftest import FractionOfA


def test_gae_by_hand() -> None:
    rewards = torch.tensor([[1.0, 2.0]])
    values = torch.tensor([[0.5, 1.0]])
    mask = torch.ones(1, 2)
    adv, ret = gae(rewards, values, mask, gamma=1.0, lam=0.5)
    # t=1: delta = 2 + 0 - 1 = 1; t=0: delta = 1 + 1 - 0.5 = 1.5, A0 = 1.5 + 0.5 * 1
    assert adv.tolist() == [[2.0, 1.0]]
    assert ret.tolist() == [[2.5, 2.0]]
    adv95, _ = gae(rewards, values, mask, gamma=1.0, lam=0.95)
    assert adv95[0, 0].item() == pytest.approx(1.5 + 0.95)


def test_gae_ignores_tokens_after_the_end() -> None:
    rewards = torch.tensor([[1.0, 5.0, 7.0]])
    values = torch.tensor([[0.5, 9.0, 9.0]])
    mask = torch.tensor([[1.0, 0.0, 0.0]])
    adv, ret = gae(rewards, values, mask, gamma=1.0, lam=0.95)
    assert adv.tolist() == [[0.5, 0.0, 0.0]]
    assert ret[0, 0].item() == pytest.approx(1.0)


def test_whiten_by_hand() -> None:
    x = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    out = whiten(x, torch.ones_like(x))
    expected = [(v - 2.5) / math.sqrt(1.25 + 1e-8) for v in (1, 2, 3, 4)]
    assert out[0].tolist() == pytest.approx(expected, abs=1e-6)
    masked = whiten(torch.tensor([[1.0, 2.0, 3.0, 100.0]]), torch.tensor([[1.0, 1.0, 1.0, 0.0]]))
    s = math.sqrt(2.0 / 3.0)
    assert masked[0].tolist() == pytest.approx([-1 / s, 0.0, 1 / s, 0.0], abs=1e-5)
    kept = whiten(x, torch.ones_like(x), shift_mean=False)
    assert kept.mean().item() == pytest.approx(2.5, abs=1e-6)


def test_per_token_reward_puts_score_at_last_real_token() -> None:
    logp = torch.tensor([[-1.0, -2.0, -3.0], [-1.0, -1.0, -1.0]])
    ref = torch.tensor([[-1.5, -2.0, -1.0], [-1.0, -2.0, -1.0]])
    mask = torch.tensor([[1.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
    rewards, kl = per_token_rewards(logp, ref, mask, torch.tensor([2.0, -1.0]), beta=0.5)
    assert kl.tolist() == [[0.5, 0.0, 0.0], [0.0, 1.0, 0.0]]
    assert rewards.tolist() == [[-0.25, 2.0, 0.0], [0.0, -0.5, -1.0]]


def test_clipped_policy_loss_by_hand() -> None:
    old = torch.tensor([[-1.0, -1.0]])
    new = old + math.log(1.5)
    adv = torch.tensor([[1.0, -1.0]])
    loss, clipfrac = policy_loss(new, old, adv, torch.ones(1, 2), cliprange=0.2)
    # token 0: max(-1.5, -1.2) = -1.2 (clipped); token 1: max(1.5, 1.2) = 1.5
    assert loss.item() == pytest.approx((-1.2 + 1.5) / 2)
    assert clipfrac.item() == pytest.approx(0.5)


def test_clipped_value_loss_by_hand() -> None:
    values = torch.tensor([[2.0, 1.1]])
    old = torch.tensor([[1.0, 1.0]])
    returns = torch.tensor([[3.0, 1.0]])
    loss, clipfrac = value_loss(values, old, returns, torch.ones(1, 2), cliprange_value=0.2)
    # token 0: clipped 1.2 -> 3.24 > 1.0; token 1: within range -> 0.01
    assert loss.item() == pytest.approx(0.5 * (3.24 + 0.01) / 2)
    assert clipfrac.item() == pytest.approx(0.5)


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match="minibatches"):
        PPOConfig(batch_size=4, minibatches=8).validate()
    with pytest.raises(ConfigError, match="kl"):
        PPOConfig(kl="sometimes").validate()  # type: ignore[arg-type]


def test_pad_is_never_sampled_even_when_the_model_wants_it(tiny_lm, tiny_tokenizer) -> None:
    policy, ref = tiny_lm(0)
    pad = tiny_tokenizer.eos_token_id
    with torch.no_grad():
        policy.transformer.ln_f.weight.zero_()
        policy.transformer.ln_f.bias.fill_(1.0)
        policy.transformer.wte.weight[pad] = 50.0
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, PPOConfig(batch_size=8, response_length=8))
    rollout = trainer.rollout(["Robot: hello"] * 8)
    assert pad not in rollout.response_ids.tolist()[0]
    assert not (rollout.response_ids == pad).any()


def test_responses_are_masked_after_their_sentence_end(tiny_lm, tiny_tokenizer) -> None:
    policy, ref = tiny_lm(1)
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, PPOConfig(batch_size=16, response_length=12))
    rollout = trainer.rollout(["Robot: Do you have a pet? User:"] * 16)
    ends = trainer.sampler._ends[rollout.response_ids]
    mask = rollout.response_mask
    for row_ends, row_mask in zip(ends.tolist(), mask.tolist(), strict=True):
        first = row_ends.index(True) if True in row_ends else len(row_ends) - 1
        assert row_mask == [1.0] * (first + 1) + [0.0] * (len(row_mask) - first - 1)
    assert any(m.sum() < mask.shape[1] for m in mask)


@pytest.mark.parametrize(
    ("sentence", "line", "ends"),
    [
        (True, True, ["a cat.", " yes!", "\n"]),
        (False, True, ["\n"]),
        (False, False, []),
    ],
)
def test_what_ends_a_response_follows_the_config(
    tiny_lm, tiny_tokenizer, sentence: bool, line: bool, ends: list[str]
) -> None:
    """A whole reply (`policy train --whole-reply`) still ends at a line break: the next turn.

    (This tokenizer's eos is also its pad, which is never sampled, so eos is no probe.)
    """
    policy, ref = tiny_lm(0)
    config = PPOConfig(batch_size=1, stop_at_sentence_end=sentence, stop_at_line_break=line)
    table = PPOTrainer(policy, ref, tiny_tokenizer, config).sampler._ends
    probes = ["a cat.", " yes!", "\n", " cat"]
    for probe in probes:
        last = tiny_tokenizer(probe)["input_ids"][-1]
        assert bool(table[last]) == (probe in ends), probe


def test_first_update_starts_at_zero_kl_and_moves_the_policy(tiny_lm, tiny_tokenizer) -> None:
    policy, ref = tiny_lm(2)
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, PPOConfig(batch_size=8, learning_rate=1e-3))
    before = [p.clone() for p in policy.parameters()]
    stats = trainer.step(["User: hi\nRobot:"] * 8, ["a cat.", "a dog!"] * 4, [1.0, -1.0] * 4)
    assert stats["kl"] == pytest.approx(0.0, abs=1e-6)
    assert stats["approxkl"] > 0.0
    assert any(not torch.equal(a, b) for a, b in zip(before, policy.parameters(), strict=True))
    assert all(torch.equal(a, b) for a, b in zip(before, ref.parameters(), strict=True))
    second = trainer.step(["User: hi\nRobot:"] * 8, ["a cat.", "a dog!"] * 4, [1.0, -1.0] * 4)
    assert second["kl"] != 0.0


def test_given_text_is_encoded_as_the_lm_sampled_it(tiny_lm, tiny_tokenizer) -> None:
    """A stripped spoken response must map back to the sampled tokens (leading space)."""
    policy, ref = tiny_lm(0)
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, PPOConfig(batch_size=1))
    query = "User: do you have a pet?\nRobot:"
    joint = tiny_tokenizer(query + " a cat.")["input_ids"]
    prefix = tiny_tokenizer(query)["input_ids"]
    assert joint[: len(prefix)] == prefix
    rollout = trainer.sampler.from_text([query], ["a cat."], trainer.device)
    assert rollout.response_ids[0].tolist() == joint[len(prefix) :]
    assert response_text_as_sampled(query, "a cat.") == " a cat."
    assert response_text_as_sampled("User: hi\nRobot: ", "a cat.") == "a cat."


def test_step_rejects_mismatched_or_empty_input(tiny_lm, tiny_tokenizer) -> None:
    policy, ref = tiny_lm(0)
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, PPOConfig(batch_size=2))
    with pytest.raises(DataError, match="2 queries but 1 scores"):
        trainer.step(["a", "b"], ["x", "y"], [1.0])
    with pytest.raises(DataError, match="response 1"):
        trainer.step(["a", "b"], ["x", ""], [1.0, 0.0])
    with pytest.raises(DataError, match="finite"):
        trainer.step(["a", "b"], ["x", "y"], [1.0, float("nan")])


def test_short_training_run_raises_a_toy_reward(tiny_lm, tiny_tokenizer) -> None:
    policy, ref = tiny_lm(3)
    config = PPOConfig(
        batch_size=16,
        response_length=8,
        learning_rate=3e-3,
        kl="fixed",
        beta=0.01,
        stop_at_sentence_end=False,
        stop_at_line_break=False,
        seed=3,
    )
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, config)
    history = trainer.train(["User: hi\nRobot:"], FractionOfA(), steps=30, progress=False)
    first = sum(h["reward"] for h in history[:5]) / 5
    last = sum(h["reward"] for h in history[-5:]) / 5
    assert last > first + 0.2
    assert history[-1]["kl"] > 0.0


@pytest.mark.parametrize(("target", "rises"), [(1e-3, True), (50.0, False)])
def test_adaptive_beta_follows_the_measured_kl_in_a_short_run(
    tiny_lm, tiny_tokenizer, target: float, rises: bool
) -> None:
    """Real PPO updates at the default horizon drive beta by each update's own KL.

    Every update multiplies beta by 1 + clip(KL/target - 1, +-0.2) / 10 with the KL
    that update measured. Target 1e-3 nats: the policy drifts past it after the
    first update (which sees KL 0), so over 16 updates beta rises by at least 25%
    (0.98 * 1.02^15 = 1.32 at most); target 50 nats is never reached, so beta falls
    at the clip, 0.98 per update (0.72x over the run).
    """
    policy, ref = tiny_lm(3)
    config = PPOConfig(
        batch_size=16,
        response_length=8,
        learning_rate=3e-3,
        kl="adaptive",
        beta=0.1,
        kl_target=target,
        stop_at_sentence_end=False,
        stop_at_line_break=False,
        seed=3,
    )
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, config)
    history = trainer.train(["User: hi\nRobot:"], FractionOfA(), steps=16, progress=False)
    betas = [h["beta"] for h in history] + [trainer.kl_ctl.value]
    kls = [h["kl"] for h in history]
    for kl, before, after in zip(kls, betas, betas[1:], strict=False):
        error = min(max(kl / target - 1.0, -0.2), 0.2)
        assert after == pytest.approx(before * (1 + error / 10), rel=1e-9)
    if rises:
        assert betas[-1] >= 1.25 * betas[0], kls
    else:
        assert betas[-1] == pytest.approx(0.1 * 0.98**16, rel=1e-9)


def test_an_empty_response_scores_the_penalty_and_is_never_read() -> None:
    from pepper_app.policy.ppo import EMPTY_RESPONSE_SCORE, Rollout, score_rollout

    read: list[list[str]] = []

    class Recording(FractionOfA):
        def score(self, texts):
            read.append(list(texts))
            return super().score(texts)

    rollout = Rollout(
        input_ids=torch.zeros((3, 2), dtype=torch.long),
        attention_mask=torch.ones((3, 2), dtype=torch.long),
        query_length=1,
        response_mask=torch.ones((3, 1)),
        queries=["q0", "q1", "q2"],
        responses=["a cat.", "  ", "banana!"],
    )
    scores, bonus = score_rollout(rollout, Recording(), lambda q, r: [len(x) for x in q])
    assert read == [["a cat.", "banana!"]]
    assert scores == pytest.approx([0.5, EMPTY_RESPONSE_SCORE, 0.5])
    assert bonus == [2.0, 0.0, 2.0]
    assert score_rollout(rollout, Recording(), None)[1] is None


def test_window_ci_pools_the_episodes_of_the_steps() -> None:
    from pepper_app.training.ppo_train import window_ci95

    # Steps of scores [0, 2] and [1, 3]: the four episodes' sample variance is 5/3.
    steps = [
        {"reward": 1.0, "reward_sd": math.sqrt(2.0)},
        {"reward": 2.0, "reward_sd": math.sqrt(2)},
    ]
    assert window_ci95(steps, batch=2) == pytest.approx(1.96 * math.sqrt(5.0 / 3.0 / 4.0))
    assert math.isnan(window_ci95([{"reward": 1.0}], batch=8))
    assert math.isnan(window_ci95(steps[:1], batch=1))
