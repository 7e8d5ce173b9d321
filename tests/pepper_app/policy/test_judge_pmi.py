"""Judge-LM PMI: the arithmetic, a planted judge whose answer is known, the real judge briefly."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import torch
from transformers import GPT2Config, GPT2LMHeadModel, PreTrainedTokenizerFast

from pepper_app.policy import quality, smollm2

VOCAB = 8
KEY, YES, OTHER = 1, 2, 3
P_YES = 0.9


class PlantedJudge(torch.nn.Module):
    """P(next = YES) = P_YES once KEY has occurred in the sequence, else every token 1/VOCAB."""

    def __init__(self) -> None:
        super().__init__()
        self.anchor = torch.nn.Parameter(torch.zeros(1))  # something for .parameters()

    def logits(self, input_ids: torch.Tensor) -> torch.Tensor:
        seen = torch.cumsum((input_ids == KEY).long(), dim=1) > 0
        logits = torch.zeros((*input_ids.shape, VOCAB))
        boost = math.log(P_YES * (VOCAB - 1) / (1.0 - P_YES))
        logits[..., YES] = torch.where(seen, boost, 0.0)
        return logits

    def forward(self, input_ids: torch.Tensor, attention_mask: Any = None) -> Any:
        return type("Out", (), {"logits": self.logits(input_ids)})()


class PlantedJudgeKeeping(PlantedJudge):
    """The same judge with transformers' `logits_to_keep` (the last k positions only)."""

    def forward(  # type: ignore[override]
        self, input_ids: torch.Tensor, attention_mask: Any = None, logits_to_keep: int = 0
    ) -> Any:
        logits = self.logits(input_ids)
        return type(
            "Out", (), {"logits": logits[:, -logits_to_keep:] if logits_to_keep else logits}
        )()


class WordTokenizer:
    """'key' -> KEY, 'yes' -> YES, any other word -> OTHER; no chat template, no bos."""

    chat_template = None
    bos_token_id = None
    pad_token_id = 0

    def __call__(self, text: str, add_special_tokens: bool = False) -> dict[str, list[int]]:
        ids = {"key": KEY, "yes": YES}
        return {"input_ids": [ids.get(w, OTHER) for w in text.split()]}


def test_normalised_puts_re_paired_at_zero_and_human_at_one() -> None:
    assert quality.normalised(0.62, 0.10, 0.62) == pytest.approx(1.0)
    assert quality.normalised(0.10, 0.10, 0.62) == pytest.approx(0.0)
    # the shipped policy of issue 22: below a random human reply
    assert quality.normalised(0.07, 0.10, 0.62) == pytest.approx(-0.03 / 0.52)
    assert quality.normalised(0.36, 0.10, 0.62) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="equal"):
        quality.normalised(0.3, 0.2, 0.2)


def test_pmi_is_the_mean_per_token_difference() -> None:
    # pair 1: +3 nats over 3 tokens; pair 2: -1 nat over 1 token -> mean(1, -1) = 0
    assert quality.pmi([-3.0, -5.0], [-6.0, -4.0], [3, 1]) == pytest.approx(0.0)
    assert quality.pmi([-2.0], [-4.0], [4]) == pytest.approx(0.5)
    scores = quality.JudgeScores((-2.0, -1.0), (-4.0, -1.0), (2, 2))
    assert scores.pmi() == pytest.approx(0.5)
    assert scores.perplexity() == pytest.approx(math.exp(3.0 / 4))
    assert scores.repaired([-4.0, -1.0]).pmi() == pytest.approx(0.0)
    with pytest.raises(ValueError, match="as many"):
        quality.pmi([1.0], [1.0, 2.0], [1])
    with pytest.raises(ValueError, match="at least one scored token"):
        quality.pmi([1.0], [1.0], [0])


@pytest.mark.parametrize("n", [2, 3, 7, 150])
def test_a_derangement_moves_every_item_and_is_seeded(n: int) -> None:
    other = quality.derangement(n, seed=3)
    assert sorted(other.tolist()) == list(range(n))
    assert all(other[i] != i for i in range(n))
    assert np.array_equal(other, quality.derangement(n, seed=3))
    with pytest.raises(ValueError):
        quality.derangement(1)


@pytest.mark.parametrize("judge", [PlantedJudge, PlantedJudgeKeeping])
def test_reply_logprobs_under_a_planted_judge(judge: type[PlantedJudge]) -> None:
    rows = [
        ([KEY, OTHER], [YES]),
        ([OTHER], [YES]),
        ([KEY], [YES, OTHER]),
        ([OTHER, OTHER, OTHER], [OTHER]),
    ]
    got = quality.reply_logprobs(judge(), rows, batch_size=3)
    rest = (1.0 - P_YES) / (VOCAB - 1)
    expected = [
        math.log(P_YES),
        math.log(1 / VOCAB),
        math.log(P_YES) + math.log(rest),
        math.log(1 / VOCAB),
    ]
    assert got == pytest.approx(expected, abs=1e-5)
    with pytest.raises(ValueError, match="context ids"):
        quality.reply_logprobs(judge(), [([], [YES])])


def test_planted_judge_pmi_normalises_to_known_values() -> None:
    tokenizer, model = WordTokenizer(), PlantedJudge()
    users = ["the key word", "nothing here"]
    human = quality.judge_scores(model, tokenizer, users, ["yes", "no"])
    # "Person A: ... Person B:" holds KEY only for the first utterance
    assert human.pmi() == pytest.approx(math.log(P_YES * VOCAB) / 2, abs=1e-5)
    other = quality.derangement(2)  # the swap
    shuffled = human.repaired(
        quality.conditional_logprobs(model, tokenizer, [users[i] for i in other], ["yes", "no"])
    )
    rest = (1.0 - P_YES) / (VOCAB - 1)
    assert shuffled.pmi() == pytest.approx(math.log(rest * VOCAB) / 2, abs=1e-5)
    # a policy that says "yes" where the key was said and "no" elsewhere is the human
    same = quality.judge_scores(model, tokenizer, users, ["yes", "no"]).pmi()
    assert quality.normalised(same, shuffled.pmi(), human.pmi()) == pytest.approx(1.0)
    # one that says the re-paired replies scores 0
    swapped = quality.judge_scores(model, tokenizer, users, ["no", "yes"]).pmi()
    assert quality.normalised(swapped, shuffled.pmi(), human.pmi()) == pytest.approx(0.0, abs=1e-6)


def test_a_uniform_judge_sees_no_mutual_information(
    tiny_tokenizer: PreTrainedTokenizerFast,
) -> None:
    config = GPT2Config(
        n_layer=1, n_embd=16, n_head=2, n_positions=128, vocab_size=len(tiny_tokenizer)
    )
    model = GPT2LMHeadModel(config).eval()
    with torch.no_grad():
        model.lm_head.weight.zero_()
    users, replies = ["I passed my exam!", "It rained all day."], ["Well done!", "What a shame."]
    context, alone, _ = quality.judge_rows(tiny_tokenizer, users[0], replies[0])
    assert alone[0] == context[0] == tiny_tokenizer.bos_token_id and len(alone) < len(context)
    scores = quality.judge_scores(model, tiny_tokenizer, users, replies)
    assert scores.pmi() == pytest.approx(0.0, abs=1e-5)
    assert scores.perplexity() == pytest.approx(len(tiny_tokenizer), rel=1e-4)
    assert scores.tokens == tuple(
        len(quality.judge_rows(tiny_tokenizer, u, r)[2])
        for u, r in zip(users, replies, strict=True)
    )


PAIRS = [
    ("What's your name?", "My name is Anna."),
    ("Where do you live?", "I live in a small flat in Leeds."),
    ("How old is your daughter?", "She turned six last week."),
    ("What time does the train leave?", "It leaves at half past nine."),
    ("Do you like coffee or tea?", "Tea, with a little milk."),
    ("My grandmother died yesterday.", "I'm so sorry for your loss."),
    ("I passed my driving test!", "Congratulations, that's brilliant!"),
    ("Can you pass me the salt?", "Sure, here you are."),
]


@pytest.mark.skipif(
    not smollm2.available(), reason=f"the SmolLM2 judge is not installed ({smollm2.INSTALL_HINT})"
)
def test_the_smollm2_judge_finds_true_replies_more_informative_than_re_paired_ones() -> None:
    model, tokenizer = smollm2.load("cpu")
    users, replies = [u for u, _ in PAIRS], [r for _, r in PAIRS]
    human = quality.judge_scores(model, tokenizer, users, replies)
    other = quality.derangement(len(PAIRS), seed=0)
    shuffled = human.repaired(
        quality.conditional_logprobs(model, tokenizer, [users[i] for i in other], replies)
    )
    assert human.pmi() > shuffled.pmi() + 0.2
    # the chat format: the reply is scored after the assistant header, without the utterance
    context, alone, reply = quality.judge_rows(tokenizer, users[0], replies[0])
    assert context[: len(alone) - 3] == alone[: len(alone) - 3] and len(context) > len(alone)
    assert "Anna" in tokenizer.decode(reply)
