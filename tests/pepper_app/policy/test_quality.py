"""The dialogue-quality metrics on hand-made cases whose answers are known."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest
import torch
from transformers import GPT2Config, GPT2LMHeadModel, PreTrainedTokenizerFast

from pepper_app.core.affect_types import EMOTIONS
from pepper_app.policy import quality
from pepper_app.policy.coherence import CoherenceTerm


def _probs(**mass: float) -> list[float]:
    return [mass.get(e, 0.0) for e in EMOTIONS]


def test_sympathy_to_joy_is_incongruent_and_cheer_to_joy_is_not() -> None:
    sympathy = quality.stance("I can see why that annoys you.")
    assert sympathy == "sympathy"
    assert not quality.congruent("joy", sympathy)
    assert quality.congruent("joy", quality.stance("That's great to hear!"))
    assert quality.congruent("sadness", sympathy)


def test_cheering_at_sadness_is_incongruent() -> None:
    assert not quality.congruent("sadness", quality.stance("How lovely! Brilliant!"))
    assert not quality.congruent("fear", "cheer")


def test_mixed_stance_fits_no_strong_emotion() -> None:
    mixed = quality.stance("I'm sorry to hear that. That sounds wonderful!")
    assert mixed == "mixed"
    assert not any(quality.congruent(e, mixed) for e in ("joy", "sadness", "neutral"))


def test_without_phrases_the_emotion_model_reading_decides() -> None:
    text = "Do you cry at films?"
    assert quality.stance(text) == "neutral"
    assert quality.stance(text, _probs(sadness=0.5, fear=0.2, neutral=0.3)) == "sympathy"
    assert quality.stance(text, _probs(joy=0.4, surprise=0.3, neutral=0.3)) == "cheer"
    assert quality.stance(text, _probs(joy=0.3, sadness=0.3, neutral=0.4)) == "neutral"
    assert quality.stance("So sorry.", _probs(joy=1.0)) == "sympathy"


def test_bad_emotion_and_bad_probabilities_are_refused() -> None:
    with pytest.raises(ValueError, match="not one of"):
        quality.congruent("glee", "cheer")
    with pytest.raises(ValueError, match="7 probabilities"):
        quality.stance("Okay.", [1.0])


def test_distinct_and_repetition_on_counted_sets() -> None:
    assert quality.distinct_n(["a b c", "a b d"], 2) == pytest.approx(3 / 4)
    assert quality.distinct_n(["a b", "a b"], 1) == pytest.approx(2 / 4)
    assert quality.distinct_n(["one"], 2) == 0.0
    assert quality.repetition(["Hi there.", "hi, there!", "Bye."]) == pytest.approx(1 / 3)
    assert quality.repetition([]) == 0.0
    with pytest.raises(ValueError):
        quality.distinct_n(["a"], 0)


def test_a_reply_identical_to_its_utterance_beats_shuffled_replies() -> None:
    rng = np.random.default_rng(3)
    users = rng.normal(size=(20, 16))
    same = quality.relevance(users, users.copy(), seed=1)
    assert same.paired == pytest.approx(1.0)
    assert same.shuffled < 0.5
    assert same.margin > 0.5


def test_replies_unrelated_to_their_utterances_have_no_margin() -> None:
    users = np.eye(6)
    replies = np.roll(np.eye(6), 1, axis=0)  # each reply matches the next utterance
    rel = quality.relevance(users, replies, seed=0)
    assert rel.paired == pytest.approx(0.0)
    assert rel.margin <= 0.0
    with pytest.raises(ValueError, match="two pairs"):
        quality.relevance(users[:1], replies[:1])
    with pytest.raises(ValueError, match="differ"):
        quality.relevance(users, replies[:, :3])


def _uniform_lm(tokenizer: PreTrainedTokenizerFast) -> GPT2LMHeadModel:
    config = GPT2Config(n_layer=1, n_embd=16, n_head=2, n_positions=128, vocab_size=len(tokenizer))
    model = GPT2LMHeadModel(config).eval()
    with torch.no_grad():
        model.lm_head.weight.zero_()  # tied to the input embeddings: every logit is 0
    return model


def test_judge_perplexity_of_a_uniform_model_is_its_vocabulary_size(
    tiny_tokenizer: PreTrainedTokenizerFast,
) -> None:
    model = _uniform_lm(tiny_tokenizer)
    ppl = quality.judge_perplexity(
        model, tiny_tokenizer, ["I just got back from Lisbon!", "a cat"], ["How lovely.", "Nice."]
    )
    assert ppl == pytest.approx(len(tiny_tokenizer), rel=1e-4)


def test_judge_perplexity_prefers_the_reply_the_judge_was_fit_on(
    tiny_tokenizer: PreTrainedTokenizerFast, tiny_lm
) -> None:
    model, _ = tiny_lm(0)
    model.train()
    context, reply = quality.judge_pairs(tiny_tokenizer, "a hard week", "I am sorry.", "")
    ids = torch.tensor([context + reply])
    optim = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(30):
        loss = model(input_ids=ids, labels=ids).loss
        optim.zero_grad()
        loss.backward()
        optim.step()
    model.eval()
    fit = quality.judge_perplexity(model, tiny_tokenizer, ["a hard week"], ["I am sorry."])
    other = quality.judge_perplexity(model, tiny_tokenizer, ["a hard week"], ["dog fish park."])
    assert fit < 2.0 < other
    with pytest.raises(ValueError):
        quality.judge_perplexity(model, tiny_tokenizer, ["a"], [])


def test_percentile() -> None:
    assert quality.percentile([1.0, 2.0, 3.0, 4.0], 50) == pytest.approx(2.5)
    assert math.isnan(quality.percentile([], 95))


def test_coherence_term_prefers_the_relevant_congruent_fluent_candidate() -> None:
    vectors = {
        "snow": [1.0, 0.0, 0.0],
        "Snow days are the best!": [0.9, 0.1, 0.0],
        "I can see why that annoys you.": [0.0, 1.0, 0.0],
        "Many people change careers.": [0.0, 0.0, 1.0],
    }

    def encode(texts: Sequence[str]) -> np.ndarray:
        rows = np.asarray([vectors[t] for t in texts])
        return rows / np.linalg.norm(rows, axis=1, keepdims=True)

    joy = _probs(joy=1.0)
    term = CoherenceTerm(relevance_weight=1.0, congruence_weight=1.0, encode=encode)
    candidates = list(vectors)[1:]
    bonus = term.bonus("snow", joy, candidates)
    assert int(np.argmax(bonus)) == 0
    assert bonus[1] == pytest.approx(-1.0)  # irrelevant and sympathy to joy
    assert bonus[2] == pytest.approx(0.0)
    # expected under the person's emotion distribution: sympathy fits anger, not joy
    unsure = term.bonus("snow", _probs(joy=0.25, anger=0.75), candidates)
    assert unsure[1] == pytest.approx(0.75 - 0.25)
    assert term.bonus("snow", None, candidates)[1] == pytest.approx(-1.0)  # neutral: sympathy
    fluent = CoherenceTerm(
        relevance_weight=0.0, congruence_weight=0.0, fluency_weight=2.0, encode=encode
    )
    assert fluent.bonus("snow", joy, candidates, [-0.5, -1.0, -3.0]) == [-1.0, -2.0, -6.0]
    off = CoherenceTerm(relevance_weight=0.0, congruence_weight=0.0, encode=encode)
    assert not off.active
    assert off.bonus("snow", joy, candidates) == [0.0, 0.0, 0.0]
