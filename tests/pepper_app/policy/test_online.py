"""OnlineLearner: gating at 8 samples, per-user adapters kept apart, save/load."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from pepper_app.core.errors import ConfigError, DataError
from pepper_app.policy.online import MIN_SAMPLES, OnlineLearner
from pepper_app.policy.ppo import PPOConfig

QUERY = "[topic: pets] [mood: joy]\nUser: I love my cat!\nRobot:"


def _weights(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {n: p.detach().clone() for n, p in model.named_parameters()}


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _learner(tiny_lm, tiny_tokenizer, adapter: str = "full") -> OnlineLearner:
    policy, ref = tiny_lm(0)
    config = PPOConfig.online(learning_rate=1e-3, ppo_epochs=1, seed=0)
    return OnlineLearner(policy, ref, tiny_tokenizer, config=config, adapter=adapter)


def _feed(learner: OnlineLearner, responses: list[str], scores: list[float]) -> None:
    for i in range(MIN_SAMPLES):
        learner.step(QUERY, responses[i % len(responses)], scores[i % len(scores)])


def test_no_update_until_the_buffer_holds_eight(tiny_lm, tiny_tokenizer) -> None:
    learner = _learner(tiny_lm, tiny_tokenizer)
    base = _weights(learner.model)
    for i in range(MIN_SAMPLES - 1):
        stats = learner.step(QUERY, "a cat.", 1.0)
        assert not stats.updated
        assert stats.buffer_size == i + 1
    assert _same(base, _weights(learner.model))
    stats = learner.step(QUERY, "a dog!", -1.0)
    assert stats.updated and stats.buffer_size == MIN_SAMPLES
    assert stats.beta == pytest.approx(PPOConfig.online().beta)
    assert not _same(base, _weights(learner.model))


def test_buffer_is_bounded_and_skips_unusable_turns(tiny_lm, tiny_tokenizer) -> None:
    learner = _learner(tiny_lm, tiny_tokenizer)
    assert not learner.step(QUERY, "   ", 1.0).updated
    assert not learner.step(QUERY, "hi.", float("nan")).updated
    assert len(learner.buffer) == 0
    learner.buffer.extend([(QUERY, "a cat.", 0.5)] * 15)
    assert learner.step(QUERY, "a dog.", 0.5).updated
    assert learner.step(QUERY, "a dog.", 0.5).buffer_size == 16
    assert len(learner.buffer) == 16


@pytest.mark.parametrize("adapter", ["full", "lora"])
def test_user_adapters_are_kept_apart(tmp_path: Path, tiny_lm, tiny_tokenizer, adapter) -> None:
    learner = _learner(tiny_lm, tiny_tokenizer, adapter)
    base = _weights(learner.model)
    _feed(learner, ["a cat.", "a dog!"], [1.0, -1.0])
    learner.save(tmp_path / "alice")
    alice = _weights(learner.model)

    learner.reset()
    assert _same(base, _weights(learner.model))
    _feed(learner, ["thanks, it was a hard week."], [0.8])
    learner.save(tmp_path / "bob")
    bob = _weights(learner.model)
    assert not _same(alice, bob)

    learner.load(tmp_path / "alice")
    assert _same(alice, _weights(learner.model))
    _feed(learner, ["a fish."], [1.0])
    assert not _same(alice, _weights(learner.model))

    learner.load(tmp_path / "bob")
    assert _same(bob, _weights(learner.model))
    assert len(learner.buffer) == MIN_SAMPLES


def test_lora_adapter_leaves_the_base_weights_alone(tmp_path: Path, tiny_lm, tiny_tokenizer):
    learner = _learner(tiny_lm, tiny_tokenizer, "lora")
    base = {n: p for n, p in _weights(learner.model).items() if "lora_" not in n}
    _feed(learner, ["a cat."], [1.0])
    after = {n: p for n, p in _weights(learner.model).items() if "lora_" not in n}
    assert _same(base, after)
    learner.save(tmp_path / "u")
    full = _learner(tiny_lm, tiny_tokenizer, "full")
    with pytest.raises(DataError, match="mode 'lora'"):
        full.load(tmp_path / "u")


def test_full_mode_trains_only_the_top_blocks_and_the_final_norm(
    tmp_path: Path, tiny_lm, tiny_tokenizer
):
    policy, ref = tiny_lm(0)
    config = PPOConfig.online(learning_rate=1e-3, ppo_epochs=1, seed=0)
    learner = OnlineLearner(policy, ref, tiny_tokenizer, config=config, top_blocks=1)
    base = _weights(learner.model)
    _feed(learner, ["a cat.", "a dog!"], [1.0, -1.0])
    after = _weights(learner.model)
    changed = {n for n in base if not torch.equal(base[n], after[n])}
    assert changed and all(n.startswith(("transformer.h.1.", "transformer.ln_f.")) for n in changed)
    assert any(n.startswith("transformer.h.1.") for n in changed)
    learner.save(tmp_path / "u")
    saved = load_file(str(tmp_path / "u" / "weights.safetensors"))
    assert set(saved) == {
        n for n in base if n.startswith(("transformer.h.1.", "transformer.ln_f."))
    }
    with pytest.raises(ConfigError, match="top_blocks"):
        OnlineLearner(*tiny_lm(0), tiny_tokenizer, config=config, top_blocks=0)


def test_a_frozen_copy_of_the_reference_still_learns(tiny_lm, tiny_tokenizer) -> None:
    _, ref = tiny_lm(0)
    ref.requires_grad_(False)
    frozen_copy = copy.deepcopy(ref)
    learner = OnlineLearner(frozen_copy, ref, tiny_tokenizer, config=PPOConfig.online())
    base = _weights(learner.model)
    _feed(learner, ["a cat."], [1.0])
    assert not _same(base, _weights(learner.model))


def test_loading_a_missing_or_bad_adapter_is_a_clear_error(tmp_path: Path, tiny_lm, tiny_tokenizer):
    learner = _learner(tiny_lm, tiny_tokenizer)
    with pytest.raises(DataError, match="no saved user adapter"):
        learner.load(tmp_path / "nobody")
    learner.save(tmp_path / "ann")
    (tmp_path / "ann" / "weights.safetensors").write_bytes(b"truncated")
    with pytest.raises(DataError, match="unreadable user adapter"):
        learner.load(tmp_path / "ann")
    with pytest.raises(ConfigError, match="buffer_size"):
        OnlineLearner(*tiny_lm(0), tiny_tokenizer, config=PPOConfig.online(), buffer_size=4)


def test_reference_log_probs_are_computed_once_per_sample(tiny_lm, tiny_tokenizer) -> None:
    learner = _learner(tiny_lm, tiny_tokenizer)
    seen: list[int] = []
    compute = learner.trainer.ref_logprobs

    def counting(rollout):
        seen.append(rollout.input_ids.shape[0])
        return compute(rollout)

    learner.trainer.ref_logprobs = counting  # type: ignore[method-assign]
    responses = ["a cat.", "a dog!", "the cat sat.", "a bird?"]
    _feed(learner, responses, [1.0, -1.0])
    learner.step(QUERY, "my dog runs.", 0.5)
    assert seen == [MIN_SAMPLES, 1]
    queries, texts, _ = zip(*learner.buffer, strict=True)
    rollout = learner.trainer.sampler.from_text(list(queries), list(texts), learner.trainer.device)
    cached = learner._ref_logprobs(rollout)
    fresh = compute(rollout) * rollout.response_mask
    assert torch.allclose(cached, fresh, atol=1e-5)
