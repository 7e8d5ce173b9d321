"""The coherence term of the PPO training score: known cases, weight 0, the trainer and the CLI."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
import torch

from pepper_app.cli.main import main
from pepper_app.core.dialogue import DialogueTurn
from pepper_app.core.errors import ConfigError
from pepper_app.policy.coherence_reward import (
    RELEVANCE_CAP,
    CoherenceReward,
    CoherenceRewardConfig,
    prompt_parts,
)
from pepper_app.policy.ppo import PPOConfig, PPOTrainer
from pepper_app.policy.prompting import format_prompt

from .conftest import FractionOfA


def _words(texts: Sequence[str]) -> np.ndarray:
    """A bag-of-words 'encoder' over a fixed vocabulary, so cosines are known by hand."""
    vocab = ("cat", "ill", "week", "park", "sun", "hello")
    rows = np.asarray([[float(w in t.lower()) for w in vocab] + [1.0] for t in texts])
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def test_prompt_parts_reads_the_last_user_line_and_the_mood() -> None:
    history = (DialogueTurn("robot", "Any pets?"), DialogueTurn("user", "A dog, once."))
    prompt = format_prompt("pets", "My cat has been ill all week.", "sadness", history)
    assert prompt_parts(prompt) == ("My cat has been ill all week.", "sadness")
    assert prompt_parts("[topic: x] [mood: bliss]\nUser: hi\nRobot:") == ("hi", "neutral")
    assert prompt_parts("Robot:") == ("", "neutral")


def test_a_sympathy_to_joy_reply_gets_the_penalty(text_model) -> None:
    def emotions(texts: Sequence[str]) -> np.ndarray:
        return text_model.predict_arrays(list(texts))[0]

    term = CoherenceReward(
        CoherenceRewardConfig(weight=2.0, relevance=0.0, congruence=1.0),
        emotions=emotions,
        encode=_words,
    )
    joy = format_prompt("outdoors", "The sun is out and I'm off to the park!", "joy")
    sad = format_prompt("pets", "My cat has been ill all week.", "sadness")
    prompts = [joy, joy, joy, sad, sad]
    replies = [
        "Oh no, I'm so sorry, that sounds hard.",  # sympathy to joy, by its phrases
        "My heart breaks hearing that.",  # sympathy to joy, as the text model reads it
        "How wonderful, enjoy the sunshine!",
        "How wonderful, fantastic news!",  # cheer to sadness
        "I'm so sorry your cat is ill.",
    ]
    _, fits = term.parts(prompts, replies)
    assert fits == [False, False, True, False, True]
    assert term.bonus(prompts, replies) == [-2.0, -2.0, 0.0, -2.0, 0.0]


def test_relevance_is_the_capped_cosine_to_what_was_said() -> None:
    term = CoherenceReward(
        CoherenceRewardConfig(weight=1.0, relevance=2.0, congruence=0.0), encode=_words
    )
    sad = format_prompt("pets", "My cat has been ill all week.", "sadness")
    replies = ["Is your cat eating?", "Hello there.", "My cat has been ill all week.", "  "]
    cosines, _ = term.parts([sad] * 4, replies)
    # "cat ill week" + bias vs "cat" + bias: (1 + 1) / (2 * sqrt(2)).
    # "cat" shared with "cat ill week": 2 / (2 * sqrt 2) = 0.71, above the cap.
    assert cosines[0] == RELEVANCE_CAP
    assert cosines[1] == pytest.approx(1.0 / (2.0 * np.sqrt(2.0)))
    assert cosines[2] == RELEVANCE_CAP  # parroting earns no more than the cap
    assert cosines[3] == 0.0  # a blank reply has no similarity
    assert term.bonus([sad] * 4, replies) == pytest.approx([2.0 * c for c in cosines])


def test_the_cap_bites_only_above_it() -> None:
    term = CoherenceReward(
        CoherenceRewardConfig(weight=1.0, relevance=1.0, congruence=0.0), encode=_words
    )
    prompt = format_prompt("pets", "cat ill week park sun hello", "neutral")
    cosines, _ = term.parts([prompt], ["Nothing in common."])
    assert cosines[0] == pytest.approx(1.0 / np.sqrt(7.0))
    assert cosines[0] < RELEVANCE_CAP


def test_weight_zero_is_off_and_bad_weights_are_refused() -> None:
    def boom(texts: Sequence[str]) -> np.ndarray:
        raise AssertionError("an inactive term must not encode")

    off = CoherenceReward(CoherenceRewardConfig(weight=0.0), encode=boom, emotions=boom)
    sad = format_prompt("pets", "My cat has been ill all week.", "sadness")
    assert off.bonus([sad], ["How wonderful!"]) == [0.0]
    with pytest.raises(ConfigError, match="weight"):
        CoherenceReward(CoherenceRewardConfig(weight=-1.0), encode=_words)
    with pytest.raises(ValueError, match="2 prompts but 1 responses"):
        CoherenceReward(CoherenceRewardConfig(weight=1.0), encode=_words).parts([sad, sad], ["x"])
    config = CoherenceRewardConfig(weight=2.0, relevance=0.5, congruence=3.0)
    assert CoherenceRewardConfig.from_dict(config.to_dict()) == config
    assert CoherenceRewardConfig.from_dict(None) == CoherenceRewardConfig()


def _train(tiny_lm, tiny_tokenizer, bonus) -> tuple[list[dict[str, float]], torch.nn.Module]:
    policy, ref = tiny_lm(5)
    config = PPOConfig(batch_size=4, response_length=6, ppo_epochs=1, kl="fixed", beta=0.05)
    trainer = PPOTrainer(policy, ref, tiny_tokenizer, config)
    prompts = [format_prompt("pets", "a cat, a hat.", "joy")]
    history = trainer.train(prompts, FractionOfA(), steps=3, progress=False, bonus=bonus)
    return history, policy


def test_weight_zero_reproduces_the_old_reward_exactly(tiny_lm, tiny_tokenizer) -> None:
    old, old_policy = _train(tiny_lm, tiny_tokenizer, None)
    off = CoherenceReward(CoherenceRewardConfig(weight=0.0), encode=_words)
    new, new_policy = _train(tiny_lm, tiny_tokenizer, off.bonus)
    for a, b in zip(old, new, strict=True):
        assert a["reward"] == b["reward"] and a["kl"] == b["kl"]
        assert b["bonus"] == 0.0 and b["psych_reward"] == pytest.approx(b["reward"])
    for p, q in zip(old_policy.parameters(), new_policy.parameters(), strict=True):
        assert torch.equal(p, q)


def test_the_trainer_adds_the_term_and_keeps_the_parts_apart(tiny_lm, tiny_tokenizer) -> None:
    history, _ = _train(tiny_lm, tiny_tokenizer, lambda queries, responses: [-1.0] * len(queries))
    for stats in history:
        assert stats["bonus"] == -1.0
        assert stats["reward"] == pytest.approx(stats["psych_reward"] - 1.0)


def test_policy_train_records_the_term_and_resume_keeps_it(
    tmp_path: Path, tiny_lm, tiny_tokenizer, capsys
) -> None:
    lm, _ = tiny_lm(0)
    lm.save_pretrained(tmp_path / "lm")
    tiny_tokenizer.save_pretrained(tmp_path / "lm")
    out = tmp_path / "run"
    common = ["--lm", str(tmp_path / "lm"), "--out", str(out), "--batch", "2", "--epochs", "1"]
    common += ["--response-length", "4", "--no-progress", "--json"]
    argv = ["policy", "train", "--steps", "1", "--coherence-weight", "2", *common]
    assert main([*argv, "--coherence-congruence", "1.5"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    recorded = {"weight": 2.0, "relevance": 1.0, "congruence": 1.5, "relevance_cap": RELEVANCE_CAP}
    assert summary["coherence_reward"] == recorded
    assert summary["reward_last"] == pytest.approx(
        summary["psych_reward_last"] + summary["bonus_last"]
    )
    meta = json.loads((out / "checkpoint.json").read_text())
    assert meta["coherence_reward"] == recorded
    assert "--coherence-weight 2.0" in meta["command"]
    card = (out / "MODEL_CARD.md").read_text()
    assert "coherence term: on" in card and "1.5 * [stance does not fit the mood]" in card

    assert main(["policy", "train", "--steps", "2", "--resume", *common]) == 0
    resumed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert resumed["steps"] == 2 and resumed["coherence_reward"] == recorded


def test_policy_train_refuses_a_negative_coherence_weight(tmp_path: Path, capsys) -> None:
    args = ["policy", "train", "--out", str(tmp_path / "o"), "--coherence-weight", "-1"]
    assert main(args) == 2
    assert "--coherence-weight -1.0: expected a number in [0, 100]" in capsys.readouterr().err
