"""Reward models: Algorithm 1's LM head learns emotions; both give r on the circumplex."""

from __future__ import annotations

from pathlib import Path

import pytest

from pepper_app.affect.meld import MeldUtterance
from pepper_app.affect.text import TextAffectModel
from pepper_app.core.errors import DataError
from pepper_app.policy.reward import LMRewardModel, MiniLMRewardModel

_JOY = ["a lovely day at the park!", "yes, a lovely cat.", "a lovely day, thanks!", "yes, lovely!"]
_SAD = ["it was a hard week.", "sorry, a hard week.", "I am sorry to hear that.", "sorry, hard."]


def _utterances(texts: list[str], emotion: str, sentiment: str, start: int) -> list[MeldUtterance]:
    return [
        MeldUtterance(
            row=start + i,
            text=t,
            speaker="Ross",
            emotion=emotion,
            sentiment=sentiment,
            dialogue_id=start + i,
            utterance_id=0,
        )
        for i, t in enumerate(texts)
    ]


def _split() -> tuple[list[MeldUtterance], list[MeldUtterance]]:
    joy = _utterances(_JOY, "joy", "positive", 0)
    sad = _utterances(_SAD, "sadness", "negative", 100)
    return joy[:3] + sad[:3], joy[3:] + sad[3:]


def test_lm_reward_head_learns_emotions_and_gives_signed_r(tiny_lm, tiny_tokenizer) -> None:
    lm, _ = tiny_lm(0)
    train, dev = _split()
    model, report = LMRewardModel.fit(lm, tiny_tokenizer, train * 4, dev, epochs=200)
    assert report.dev_weighted_f1 > 0.6
    assert report.n_train == 24
    joy_r, sad_r = model.score(["a lovely day at the park!", "it was a hard week."])
    assert joy_r > 0.3 > -0.3 > sad_r
    assert sad_r > -1.3 and joy_r < 1.3
    probs, va = model.predict(["a lovely day at the park!"])
    assert probs.shape == (1, 7) and va.shape == (1, 2)
    assert probs.sum().item() == pytest.approx(1.0, abs=1e-5)
    assert va[0, 0].item() > 0.0


def test_lm_reward_head_round_trips_and_checks_the_lm(tmp_path: Path, tiny_lm, tiny_tokenizer):
    lm, _ = tiny_lm(0)
    train, dev = _split()
    model, report = LMRewardModel.fit(lm, tiny_tokenizer, train, dev, epochs=20)
    model.save(tmp_path / "head", lm_name="tiny", report=report)
    again = LMRewardModel.load(tmp_path / "head", lm, tiny_tokenizer)
    texts = ["yes, a lovely cat.", "sorry, hard."]
    assert again.score(texts) == pytest.approx(model.score(texts), abs=1e-6)
    with pytest.raises(DataError, match="no LM reward head"):
        LMRewardModel.load(tmp_path / "nothing", lm, tiny_tokenizer)

    from transformers import GPT2Config, GPT2LMHeadModel

    wider = GPT2LMHeadModel(GPT2Config(n_layer=1, n_embd=32, n_head=2, vocab_size=300))
    with pytest.raises(DataError, match="hidden size 64"):
        LMRewardModel.load(tmp_path / "head", wider, tiny_tokenizer)


def test_lm_reward_fit_needs_both_splits(tiny_lm, tiny_tokenizer) -> None:
    with pytest.raises(DataError, match="train and dev"):
        LMRewardModel.fit(tiny_lm(0)[0], tiny_tokenizer, _split()[0], [])


def test_minilm_reward_ranks_happy_above_hostile() -> None:
    model = MiniLMRewardModel(TextAffectModel.load_default())
    happy, hostile = model.score(["I love this, what a wonderful day!", "I hate you, get lost."])
    assert happy > 0.0 > hostile
