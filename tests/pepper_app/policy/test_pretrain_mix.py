"""The pre-training mix of PPO (PPO-ptx): its loss, what it does to training, the CLI, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from pepper_app.cli.main import main
from pepper_app.core.errors import ConfigError, DataError
from pepper_app.policy.ppo import PPOConfig, PPOTrainer, resolve_pad_id
from pepper_app.policy.pretrain_mix import PretrainMix, PretrainMixConfig, corpus_texts
from pepper_app.policy.prompting import format_prompt

from .conftest import FractionOfA

TEXTS = (
    "Topic: pets\nUser: my cat sleeps all day.\nRobot: Cats sleep a lot.<|endoftext|>",
    "Topic: food\nUser: I cooked soup today.\nRobot: Soup is good on a cold day.<|endoftext|>",
)


def _mix(tokenizer, coef: float = 1.0, batch: int = 4) -> PretrainMix:
    config = PretrainMixConfig(coef=coef, batch_size=batch)
    return PretrainMix(config, TEXTS, tokenizer, pad_id=resolve_pad_id(tokenizer), max_tokens=128)


@torch.no_grad()
def _corpus_nll(model, tokenizer) -> float:
    total = 0.0
    for text in TEXTS:
        ids = torch.tensor([tokenizer(text)["input_ids"]])
        total += float(model(input_ids=ids, labels=ids).loss)
    return total / len(TEXTS)


def test_the_loss_is_the_mean_next_token_loss_of_the_drawn_examples(tiny_lm, tiny_tokenizer):
    model, _ = tiny_lm(1)
    mix = PretrainMix(
        PretrainMixConfig(coef=1.0, batch_size=1),
        TEXTS[:1],
        tiny_tokenizer,
        pad_id=resolve_pad_id(tiny_tokenizer),
        max_tokens=128,
    )
    ids = torch.tensor([tiny_tokenizer(TEXTS[0])["input_ids"]])
    with torch.no_grad():
        logits = model(input_ids=ids).logits[0, :-1]
        by_hand = torch.nn.functional.cross_entropy(logits, ids[0, 1:])
        got = mix.loss(model, torch.Generator().manual_seed(0))
    assert float(got) == pytest.approx(float(by_hand), rel=1e-5)


def test_padding_never_counts_in_the_loss(tiny_lm, tiny_tokenizer):
    model, _ = tiny_lm(1)
    texts = [TEXTS[0][:30], TEXTS[1]]
    config = PretrainMixConfig(coef=1.0, batch_size=6)
    mix = PretrainMix(
        config, texts, tiny_tokenizer, pad_id=resolve_pad_id(tiny_tokenizer), max_tokens=128
    )
    assert len(mix.rows[0]) < len(mix.rows[1])
    picks = torch.randint(2, (6,), generator=torch.Generator().manual_seed(4)).tolist()
    assert set(picks) == {0, 1}
    total, tokens = 0.0, 0
    with torch.no_grad():
        for i in picks:
            ids = torch.tensor([mix.rows[i]])
            total += float(model(input_ids=ids, labels=ids).loss) * (ids.shape[1] - 1)
            tokens += ids.shape[1] - 1
        got = float(mix.loss(model, torch.Generator().manual_seed(4)))
    assert got == pytest.approx(total / tokens, rel=1e-4)


def _train(tiny_lm, tiny_tokenizer, mix: PretrainMix | None):
    policy, ref = tiny_lm(3)
    config = PPOConfig(
        batch_size=4, response_length=6, ppo_epochs=2, kl="fixed", beta=0.0, learning_rate=3e-3
    )
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, config, pretrain_mix=mix)
    prompts = [format_prompt("pets", "a cat, a hat.", "joy")]
    history = trainer.train(prompts, FractionOfA(), steps=6, progress=False)
    return history, policy, ref


def test_the_mix_keeps_the_policy_on_its_corpus_where_ppo_alone_does_not(tiny_lm, tiny_tokenizer):
    plain, plain_policy, ref = _train(tiny_lm, tiny_tokenizer, None)
    mixed, mixed_policy, _ = _train(tiny_lm, tiny_tokenizer, _mix(tiny_tokenizer))
    assert all("ptx_loss" not in s for s in plain)
    assert all(s["ptx_loss"] > 0.0 for s in mixed)
    before = _corpus_nll(ref, tiny_tokenizer)
    assert _corpus_nll(mixed_policy, tiny_tokenizer) < before - 0.5
    assert _corpus_nll(mixed_policy, tiny_tokenizer) < _corpus_nll(plain_policy, tiny_tokenizer)
    assert mixed[-1]["ptx_loss"] < mixed[0]["ptx_loss"]


def test_bad_settings_and_empty_input_are_refused(tiny_tokenizer):
    pad = resolve_pad_id(tiny_tokenizer)
    with pytest.raises(ConfigError, match="coef"):
        PretrainMix(PretrainMixConfig(coef=-0.5), TEXTS, tiny_tokenizer, pad_id=pad, max_tokens=9)
    with pytest.raises(ConfigError, match="coef"):
        PretrainMixConfig(coef=float("nan")).validate()
    with pytest.raises(ConfigError, match="batch_size"):
        PretrainMixConfig(coef=1.0, batch_size=0).validate()
    with pytest.raises(DataError, match="no corpus examples"):
        PretrainMix(PretrainMixConfig(coef=1.0), [], tiny_tokenizer, pad_id=pad, max_tokens=9)
    with pytest.raises(DataError, match="fewer than two tokens"):
        PretrainMix(PretrainMixConfig(coef=1.0), ["a"], tiny_tokenizer, pad_id=pad, max_tokens=9)


def test_corpus_texts_are_whole_training_examples():
    texts = corpus_texts("<|endoftext|>")
    assert len(texts) > 100
    assert all(t.endswith("<|endoftext|>") and "\nRobot:" in t for t in texts[:50])


def test_policy_train_records_the_mix_and_resume_keeps_it(
    tmp_path: Path, tiny_lm, tiny_tokenizer, capsys
):
    lm, _ = tiny_lm(0)
    lm.save_pretrained(tmp_path / "lm")
    tiny_tokenizer.save_pretrained(tmp_path / "lm")
    out = tmp_path / "run"
    common = ["--lm", str(tmp_path / "lm"), "--out", str(out), "--batch", "2", "--epochs", "1"]
    common += ["--response-length", "4", "--no-progress", "--json"]
    argv = ["policy", "train", "--steps", "1", "--ptx-coef", "0.5", "--ptx-batch", "3", *common]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    recorded = {"coef": 0.5, "batch_size": 3}
    assert summary["pretrain_mix"] == recorded and summary["ptx_loss_last"] > 0.0
    meta = json.loads((out / "checkpoint.json").read_text())
    assert meta["pretrain_mix"] == recorded
    assert "--ptx-coef 0.5 --ptx-batch 3" in meta["command"]
    assert "pre-training mix: on" in (out / "MODEL_CARD.md").read_text()

    assert main(["policy", "train", "--steps", "2", "--resume", *common]) == 0
    resumed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert resumed["steps"] == 2 and resumed["pretrain_mix"] == recorded
    assert resumed["ptx_loss_last"] > 0.0


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--ptx-coef", "-1"], "--ptx-coef -1.0: expected a number in [0, 100]"),
        (["--ptx-coef", "nan"], "--ptx-coef nan: expected a number in [0, 100]"),
        (["--ptx-batch", "0"], "--ptx-batch 0: expected an integer >= 1"),
    ],
)
def test_policy_train_refuses_bad_mix_flags(tmp_path: Path, capsys, flags, message):
    assert main(["policy", "train", "--out", str(tmp_path / "o"), *flags]) == 2
    assert message in capsys.readouterr().err
