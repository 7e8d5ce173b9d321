"""A saved PPO run resumes into exactly the step it would have taken."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import pytest
import torch
from transformers import GPT2LMHeadModel

from pepper_app.core.errors import DataError
from pepper_app.policy.checkpoint import read_checkpoint, restore, save_checkpoint
from pepper_app.policy.ppo import PPOConfig, PPOTrainer


class _Letters:
    def score(self, texts):
        return [sum(c in "aeiou" for c in t) / max(1, len(t)) for t in texts]


CONFIG = PPOConfig(batch_size=8, response_length=8, learning_rate=1e-3, kl="adaptive", seed=5)
CONTEXTS = ["User: hi\nRobot:", "User: I love my cat!\nRobot:"]


def test_resume_gives_the_same_next_step(tmp_path: Path, tiny_lm, tiny_tokenizer) -> None:
    policy, ref = tiny_lm(4)
    pristine_ref = copy.deepcopy(ref)
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, CONFIG)
    trainer.train(CONTEXTS, _Letters(), steps=2, progress=False)
    save_checkpoint(trainer, tmp_path / "run", {"lm": "tiny"})
    expected = trainer.train(CONTEXTS, _Letters(), steps=1, progress=False)[0]

    ckpt = read_checkpoint(tmp_path / "run")
    assert ckpt.step == 2 and ckpt.meta["lm"] == "tiny"
    resumed_policy = GPT2LMHeadModel.from_pretrained(ckpt.policy_dir)
    resumed = PPOTrainer(resumed_policy, pristine_ref, tiny_tokenizer, CONFIG)
    restore(resumed, ckpt)
    got = resumed.train(CONTEXTS, _Letters(), steps=1, progress=False)[0]
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, rel=1e-5, abs=1e-7), key
    assert resumed.kl_ctl.value == pytest.approx(trainer.kl_ctl.value)


def test_saving_again_replaces_the_checkpoint(tmp_path: Path, tiny_lm, tiny_tokenizer) -> None:
    policy, ref = tiny_lm(0)
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, CONFIG)
    save_checkpoint(trainer, tmp_path / "run", {})
    trainer.train(CONTEXTS, _Letters(), steps=1, progress=False)
    save_checkpoint(trainer, tmp_path / "run", {})
    assert read_checkpoint(tmp_path / "run").step == 1
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [
        "checkpoint.json",
        "policy",
        "trainer.pt",
    ]


def test_reading_a_non_checkpoint_names_the_directory(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not a PPO checkpoint"):
        read_checkpoint(tmp_path)
    (tmp_path / "checkpoint.json").write_text("{nope")
    with pytest.raises(DataError, match="unreadable checkpoint metadata"):
        read_checkpoint(tmp_path)


def test_a_checkpoint_with_an_episode_horizon_resumes_with_the_same_beta_law(
    tmp_path: Path, tiny_lm, tiny_tokenizer
) -> None:
    """A checkpoint saved when the KL horizon counted episodes converts on resume.

    Its config's `kl_horizon` (episodes) and its controller state's `horizon` become
    updates by the batch size, and the next step is the step the run would have taken.
    """
    config = dataclasses.replace(CONFIG, kl_target=1e-3)  # beta moves every update
    policy, ref = tiny_lm(4)
    pristine_ref = copy.deepcopy(ref)
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, config)
    trainer.train(CONTEXTS, _Letters(), steps=2, progress=False)
    save_checkpoint(trainer, tmp_path / "run", {"lm": "tiny"})
    expected = trainer.train(CONTEXTS, _Letters(), steps=1, progress=False)[0]

    meta_file = tmp_path / "run" / "checkpoint.json"
    meta = json.loads(meta_file.read_text())
    horizon_episodes = meta["config"].pop("kl_horizon_updates") * config.batch_size
    meta["config"]["kl_horizon"] = horizon_episodes
    meta_file.write_text(json.dumps(meta))
    state = torch.load(tmp_path / "run" / "trainer.pt", weights_only=True)
    kl_state = state["kl_controller"]
    del kl_state["horizon_updates"]
    kl_state["horizon"] = horizon_episodes
    torch.save(state, tmp_path / "run" / "trainer.pt")

    ckpt = read_checkpoint(tmp_path / "run")
    resumed_config = PPOConfig.from_dict(ckpt.meta["config"])
    assert resumed_config == config
    resumed_policy = GPT2LMHeadModel.from_pretrained(ckpt.policy_dir)
    resumed = PPOTrainer(resumed_policy, pristine_ref, tiny_tokenizer, resumed_config)
    restore(resumed, ckpt)
    got = resumed.train(CONTEXTS, _Letters(), steps=1, progress=False)[0]
    assert got["beta"] == pytest.approx(expected["beta"], rel=1e-12)
    assert resumed.kl_ctl.value == pytest.approx(trainer.kl_ctl.value, rel=1e-9)
    assert resumed.kl_ctl.value != expected["beta"]
