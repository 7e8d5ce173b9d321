"""PPO through LoRA adapters on a real (tiny, random) Gemma 3: the path of a pretrained base.

The model is `Gemma3ForCausalLM` itself, 2 layers and 32 wide over the 300-token
test tokenizer, so every part that gemma-3-270m goes through (sliding-window
attention, the scaled embedding, peft's Gemma targets, the merge) runs here in
milliseconds.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from transformers import Gemma3ForCausalLM, Gemma3TextConfig, GPT2Config, GPT2LMHeadModel

from pepper_app.cli.main import main
from pepper_app.core.errors import ConfigError, DataError
from pepper_app.policy.adapters import (
    AdapterDisabled,
    load_lora,
    merged_state_dict,
    resolve_mode,
    save_merged,
    wrap_lora,
)
from pepper_app.policy.checkpoint import read_checkpoint, restore, save_checkpoint
from pepper_app.policy.lm import load_lm
from pepper_app.policy.logprobs import token_logprobs
from pepper_app.policy.online import MIN_SAMPLES, OnlineLearner
from pepper_app.policy.ppo import PPOConfig, PPOTrainer
from pepper_app.policy.sampling import Decoding, process_logits

from .conftest import FractionOfA

CONTEXTS = ["User: hi\nRobot:", "User: I love my cat!\nRobot:", "User: a bad day.\nRobot:"]
CONFIG = PPOConfig(batch_size=4, response_length=6, ppo_epochs=2, learning_rate=1e-2, seed=3)


def _gemma(tokenizer, seed: int = 0, softcap: float | None = None) -> Gemma3ForCausalLM:
    torch.manual_seed(seed)
    config = Gemma3TextConfig(
        vocab_size=len(tokenizer) + 1,
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=2,
        num_attention_heads=2,
        num_key_value_heads=1,
        head_dim=16,
        max_position_embeddings=256,
        sliding_window=8,
        layer_types=["sliding_attention", "full_attention"],
        final_logit_softcapping=softcap,
        pad_token_id=len(tokenizer),
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
    )
    return Gemma3ForCausalLM(config).eval()


@pytest.fixture
def gemma_dir(tmp_path: Path, tiny_tokenizer) -> Path:
    """A tiny Gemma 3 saved as a model directory with its tokenizer (pad added by load_lm)."""
    path = tmp_path / "tiny-gemma"
    _gemma(tiny_tokenizer).save_pretrained(path)
    tiny_tokenizer.save_pretrained(path)
    return path


def _perturb_adapters(model: torch.nn.Module, seed: int = 1) -> None:
    """Give the zero-initialised LoRA B matrices values, as training would."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if "lora_B" in name:
                p.copy_(0.3 * torch.randn(p.shape, generator=generator))


def _weights(model: torch.nn.Module, lora: bool) -> dict[str, torch.Tensor]:
    return {n: p.detach().clone() for n, p in model.named_parameters() if ("lora_" in n) == lora}


@pytest.mark.parametrize("kind", ["gemma-softcap", "gemma", "gpt2"])
def test_chunked_log_probs_equal_the_full_computation(tiny_tokenizer, kind) -> None:
    if kind == "gpt2":
        torch.manual_seed(0)
        model = GPT2LMHeadModel(
            GPT2Config(n_layer=1, n_embd=32, n_head=2, vocab_size=len(tiny_tokenizer))
        ).eval()
    else:
        model = _gemma(tiny_tokenizer, softcap=5.0 if kind == "gemma-softcap" else None)
    decoding = Decoding(pad_id=3, stops=torch.zeros(1), max_new_tokens=4, temperature=0.7)
    ids = torch.randint(0, len(tiny_tokenizer), (3, 9), generator=torch.Generator().manual_seed(0))
    out = model(input_ids=ids, output_hidden_states=True)
    hidden = out.hidden_states[-1][:, :-1]
    targets = ids[:, 1:]
    full = torch.log_softmax(process_logits(out.logits[:, :-1], decoding), dim=-1)
    expected = full.gather(-1, targets.unsqueeze(-1)).squeeze(-1)
    expected_entropy = -(full.exp() * full).sum(-1)

    def transform(x: torch.Tensor) -> torch.Tensor:
        return process_logits(x, decoding)

    # A chunk of 5 rows: 24 positions span five chunks, the last one short.
    got, entropy = token_logprobs(
        model, hidden, targets, transform, entropy=True, chunk_elements=5 * len(tiny_tokenizer)
    )
    assert entropy is not None
    assert torch.allclose(got, expected, atol=1e-5)
    assert torch.allclose(entropy, expected_entropy, atol=1e-4)
    # The checkpointed chunks give the gradient of the full logits computed from `hidden`.
    logits = model.get_output_embeddings()(hidden)
    cap = model.config.get_text_config().to_dict().get("final_logit_softcapping")
    if cap is not None:
        logits = torch.tanh(logits / cap) * cap
    logp = torch.log_softmax(process_logits(logits, decoding), dim=-1)
    picked = logp.gather(-1, targets.unsqueeze(-1)).squeeze(-1)
    assert torch.allclose(picked, expected, atol=1e-5)
    (grad_full,) = torch.autograd.grad(picked.sum(), hidden, retain_graph=True)
    (grad_chunked,) = torch.autograd.grad(got.sum(), hidden)
    assert torch.allclose(grad_full, grad_chunked, atol=1e-5)


def test_the_reference_is_the_base_with_the_adapters_off(tiny_tokenizer) -> None:
    base = _gemma(tiny_tokenizer)
    ids = torch.tensor([[5, 6, 7, 8, 9]])
    before = base(input_ids=ids).logits
    policy = wrap_lora(base)
    _perturb_adapters(policy)
    reference = AdapterDisabled(policy)
    assert torch.equal(reference(input_ids=ids).logits, before)
    assert not torch.allclose(policy(input_ids=ids).logits, before, atol=1e-3)
    # Its parameters are the policy's: the trainer must not freeze the adapters.
    PPOTrainer(policy, reference, tiny_tokenizer, CONFIG)
    assert any(p.requires_grad for n, p in policy.named_parameters() if "lora_" in n)
    with pytest.raises(ConfigError, match="a peft LoRA model"):
        AdapterDisabled(base.model)


def test_lora_ppo_learns_on_the_adapters_only(tiny_tokenizer) -> None:
    policy = wrap_lora(_gemma(tiny_tokenizer))
    trainer = PPOTrainer(policy, AdapterDisabled(policy), tiny_tokenizer, CONFIG)
    base_before, lora_before = _weights(policy, False), _weights(policy, True)
    probe = trainer.sampler.from_text(CONTEXTS[:2], ["a cat.", "a day!"], trainer.device)
    ref_before = trainer.ref_logprobs(probe)
    history = trainer.train(CONTEXTS, FractionOfA(), steps=3, progress=False)
    assert all(torch.equal(base_before[n], p) for n, p in _weights(policy, False).items())
    assert any(not torch.equal(lora_before[n], p) for n, p in _weights(policy, True).items())
    assert torch.equal(trainer.ref_logprobs(probe), ref_before)
    assert history[-1]["kl"] != 0.0 and all(h["beta"] > 0 for h in history)


def test_merge_writes_a_model_directory_that_computes_the_adapted_policy(
    tmp_path: Path, tiny_tokenizer
) -> None:
    policy = wrap_lora(_gemma(tiny_tokenizer))
    _perturb_adapters(policy)
    ids = torch.tensor([[5, 6, 7, 8, 9, 10]])
    adapted = policy(input_ids=ids).logits
    weights_before = {n: p.detach().clone() for n, p in policy.named_parameters()}
    save_merged(policy, tiny_tokenizer, tmp_path / "merged")
    merged = load_lm(tmp_path / "merged", device="cpu")
    assert torch.allclose(merged.model(input_ids=ids).logits, adapted, atol=1e-5)
    assert not any("lora" in k for k in merged_state_dict(policy))
    # Out of place: the training model and its adapters are as they were.
    assert all(torch.equal(weights_before[n], p) for n, p in policy.named_parameters())
    config = json.loads((tmp_path / "merged" / "config.json").read_text())
    assert "quantization_config" not in config
    with pytest.raises(ConfigError, match="a peft LoRA model"):
        save_merged(policy.get_base_model(), tiny_tokenizer, tmp_path / "x")


def test_a_lora_checkpoint_resumes_into_the_same_next_step(tmp_path: Path, gemma_dir) -> None:
    def trainer_on(base) -> PPOTrainer:
        policy = wrap_lora(base.model)
        return PPOTrainer(policy, AdapterDisabled(policy), base.tokenizer, CONFIG)

    first = load_lm(gemma_dir, device="cpu")
    trainer = trainer_on(first)
    trainer.train(CONTEXTS, FractionOfA(), steps=2, progress=False)
    save_checkpoint(trainer, tmp_path / "run", {"lm": str(gemma_dir)})
    expected = trainer.train(CONTEXTS, FractionOfA(), steps=1, progress=False)[0]

    ckpt = read_checkpoint(tmp_path / "run")
    assert ckpt.meta["adapter"] == "lora" and ckpt.adapter_dir is not None
    assert (ckpt.policy_dir / "config.json").is_file()
    again = load_lm(gemma_dir, device="cpu")
    policy = load_lora(again.model, ckpt.adapter_dir, trainable=True)
    resumed = PPOTrainer(policy, AdapterDisabled(policy), again.tokenizer, CONFIG)
    restore(resumed, ckpt)
    got = resumed.train(CONTEXTS, FractionOfA(), steps=1, progress=False)[0]
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, rel=1e-4, abs=1e-6), key

    (ckpt.adapter_dir / "adapter_config.json").unlink()
    with pytest.raises(DataError, match="without its adapter/"):
        read_checkpoint(tmp_path / "run")
    with pytest.raises(DataError, match="no LoRA adapter"):
        load_lora(again.model, tmp_path / "nowhere", trainable=False)


def test_train_and_eval_a_lora_policy_from_the_command_line(
    tmp_path: Path, gemma_dir, capsys
) -> None:
    out = tmp_path / "run"
    common = ["--lm", str(gemma_dir), "--adapter", "lora", "--reward", "minilm", "--out", str(out)]
    common += ["--batch", "4", "--epochs", "1", "--response-length", "5", "--no-progress"]
    assert main(["policy", "train", "--steps", "2", "--kl", "fixed", "--beta", "0.1", *common]) == 0
    assert main(["policy", "train", "--steps", "3", "--resume", "--json", *common]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["steps"] == 3 and summary["beta"] == pytest.approx(0.1)
    meta = json.loads((out / "checkpoint.json").read_text())
    assert meta["adapter"] == "lora" and "--adapter lora" in meta["command"]
    card = (out / "MODEL_CARD.md").read_text()
    assert "LoRA adapters (rank 8" in card and "--lm OUT/policy" in card
    assert "Gemma Terms of Use" in card and "prompted fewshot" in card
    live = load_lm(out / "policy", device="cpu")
    assert live.model.config.model_type == "gemma3_text"

    args = ["policy", "eval", "--model", str(out), "--n", "4", "--batch", "2", "--json"]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["n"] == 4 and result["kl"] != 0.0
    with pytest.raises(SystemExit) as exit_info:
        main(["policy", "train", "--out", str(tmp_path / "o"), "--adapter", "qlora"])
    assert exit_info.value.code == 2
    assert "--adapter: invalid choice: 'qlora'" in capsys.readouterr().err


def test_online_learning_on_gemma_keeps_a_small_adapter_per_user(
    tmp_path: Path, tiny_tokenizer
) -> None:
    model = _gemma(tiny_tokenizer)
    config = PPOConfig.online(learning_rate=1e-2, ppo_epochs=1, seed=0)
    learner = OnlineLearner(model, None, tiny_tokenizer, config=config, adapter="lora")
    base = _weights(learner.model, False)
    for i in range(MIN_SAMPLES):
        stats = learner.step(CONTEXTS[i % 3], ["a cat.", "a dog!"][i % 2], [1.0, -1.0][i % 2])
    assert stats.updated
    assert all(torch.equal(base[n], p) for n, p in _weights(learner.model, False).items())
    learner.save(tmp_path / "alice")
    saved = (tmp_path / "alice" / "weights.safetensors").stat().st_size
    assert saved < 0.2 * sum(p.numel() * 4 for p in base.values())
    merged = learner.export_merged(tmp_path / "alice-merged")
    assert (merged / "config.json").is_file()
    with pytest.raises(ConfigError, match="ref_model"):
        OnlineLearner(_gemma(tiny_tokenizer), None, tiny_tokenizer, config=config, adapter="full")
    with pytest.raises(ConfigError, match="'auto', 'full' or 'lora'"):
        resolve_mode("qlora", 10)


def test_the_pretraining_loss_on_gemma_is_the_models_own(tiny_tokenizer) -> None:
    from pepper_app.policy.ppo import resolve_pad_id
    from pepper_app.policy.pretrain_mix import PretrainMix, PretrainMixConfig

    model = _gemma(tiny_tokenizer, softcap=5.0)
    mix = PretrainMix(
        PretrainMixConfig(coef=1.0, batch_size=1),
        ["User: hi\nRobot: a cat, a hat."],
        tiny_tokenizer,
        pad_id=resolve_pad_id(tiny_tokenizer),
        max_tokens=64,
    )
    ids = torch.tensor([mix.rows[0]])
    with torch.no_grad():
        expected = float(model(input_ids=ids, labels=ids).loss)
        got = float(mix.loss(model, torch.Generator().manual_seed(0)))
    assert got == pytest.approx(expected, rel=1e-5)


def test_a_cut_query_keeps_its_bos_and_contexts_come_in_the_live_style(gemma_dir) -> None:
    from pepper_app.core.errors import UsageError
    from pepper_app.policy.contexts import load_contexts
    from pepper_app.policy.ppo import Sampler
    from pepper_app.policy.prompting import FEWSHOT_PREFIX
    from pepper_app.training.ppo_eval import _user_line
    from pepper_app.training.ppo_train import context_style

    lm = load_lm(gemma_dir, device="cpu")
    assert context_style(lm) == "fewshot"
    prompts = load_contexts("corpus", held_out=True, style="fewshot")
    assert all(p.startswith(FEWSHOT_PREFIX) and p.endswith("\nPepper:") for p in prompts)
    assert (
        _user_line(prompts[0])
        == load_contexts("corpus", held_out=True)[0].split("User:")[-1].split("\n")[0].strip()
    )

    # A tokenizer that starts every text with bos (as Gemma's): the cut keeps bos.
    class BosFirst:
        def __init__(self, inner) -> None:
            self.inner = inner

        def __getattr__(self, name: str):
            return getattr(self.inner, name)

        def __len__(self) -> int:
            return len(self.inner)

        def __call__(self, text: str, **kwargs):
            return {"input_ids": [self.inner.bos_token_id, *self.inner(text)["input_ids"]]}

    tokenizer = BosFirst(lm.tokenizer)
    sampler = Sampler(tokenizer, PPOConfig(query_length=12), vocab_size=len(tokenizer))
    full = tokenizer(prompts[0])["input_ids"]
    assert len(full) > 12
    assert sampler.query_rows([prompts[0]]) == [[tokenizer.bos_token_id, *full[-11:]]]
    plain = Sampler(lm.tokenizer, PPOConfig(query_length=12), vocab_size=len(tokenizer))
    assert plain.query_rows([prompts[0]]) == [lm.tokenizer(prompts[0])["input_ids"][-12:]]
    with pytest.raises(UsageError, match="prompt style 'chat'"):
        load_contexts("corpus", held_out=True, style="chat")


def test_an_lm_reward_head_reads_the_frozen_base_of_a_lora_policy(tiny_tokenizer) -> None:
    from pepper_app.affect.meld import MeldUtterance
    from pepper_app.policy.reward import LMRewardModel

    def said(i: int, text: str, emotion: str) -> MeldUtterance:
        sentiment = "positive" if emotion == "joy" else "negative"
        return MeldUtterance(i, text, "Joey", emotion, sentiment, i, 0)

    train = [said(0, "a lovely day!", "joy"), said(1, "a hard week.", "sadness")]
    base = _gemma(tiny_tokenizer)
    policy = wrap_lora(base)
    reference = AdapterDisabled(policy)
    head, _ = LMRewardModel.fit(reference, tiny_tokenizer, train, train, epochs=2)
    before = head.score(["a lovely day!", "a hard week."])
    _perturb_adapters(policy)
    assert head.score(["a lovely day!", "a hard week."]) == pytest.approx(before, abs=1e-6)
