"""The GPT policy's ranking in tune with the person: the lexicon-backed reading, the reward share.

The dev set (`ranking_dev_lines.txt`) is what the ranking was tuned on; it must
stay apart from the held-out display lines of `benchmarks/clear_lines.json`.
The last test samples the default base (gemma-3-270m through CTranslate2) with
the live MiniLM ranking.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pepper_app.core.affect_types import EMOTIONS
from pepper_app.policy.coherence import (
    LEXICON_SHARE,
    CoherenceTerm,
    fits,
    person_reading,
)
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.ct2_engine import Ct2Engine
from pepper_app.policy.gpt import CT2_SAMPLING, GptPolicy, _coherence_term, _SharedReading
from pepper_app.policy.lm import LoadedLM
from pepper_app.policy.prompting import FEWSHOT_EXAMPLES
from pepper_app.policy.quality import stance
from pepper_app.policy.responder import text_affect_reader

ROOT = Path(__file__).resolve().parents[3]
DEV_LINES = Path(__file__).with_name("ranking_dev_lines.txt")


def _dev_lines() -> list[tuple[str, str]]:
    rows = []
    for line in DEV_LINES.read_text(encoding="utf-8").splitlines():
        if line and not line.startswith("#"):
            emotion, text = line.split("\t")
            rows.append((emotion, text))
    return rows


def _probs(**mass: float) -> list[float]:
    return [mass.get(e, 0.0) for e in EMOTIONS]


def _key(text: str) -> str:
    return " ".join(text.lower().split())


def test_the_dev_set_covers_every_emotion_and_none_of_the_held_out_lines() -> None:
    rows = _dev_lines()
    assert len(rows) >= 40
    assert {e for e, _ in rows} == set(EMOTIONS)
    assert len({_key(t) for _, t in rows}) == len(rows)
    clear = json.loads((ROOT / "benchmarks" / "clear_lines.json").read_text(encoding="utf-8"))
    held_out = {_key(line["text"]) for line in clear["lines"]}
    shown = {_key(said) for _, said, _ in FEWSHOT_EXAMPLES}
    assert len(held_out) >= 40
    assert not held_out & {_key(t) for _, t in rows}
    assert not shown & {_key(t) for _, t in rows}


def test_the_lexicon_moves_half_the_reading_onto_the_emotion_it_finds() -> None:
    reading = person_reading("My grandfather passed away on Sunday.", _probs(neutral=1.0))
    assert reading["sadness"] == pytest.approx(LEXICON_SHARE)
    assert reading["neutral"] == pytest.approx(1.0 - LEXICON_SHARE)
    assert sum(reading.values()) == pytest.approx(1.0)
    # no affect at all: the lexicon still reads the words
    assert person_reading("I'm so scared.", None)["fear"] == pytest.approx(LEXICON_SHARE)
    # no emotion word (a question, a plain remark): the model's reading as it is
    assert person_reading("Do you like music?", _probs(joy=2.0, neutral=2.0)) == {
        "joy": 0.5,
        "neutral": 0.5,
    }


def test_fits_is_sympathy_for_distress_and_cheer_for_joy() -> None:
    assert fits("sadness", "sympathy") and fits("disgust", "sympathy")
    assert fits("joy", "cheer") and fits("surprise", "cheer")
    assert not fits("sadness", "neutral") and not fits("fear", "cheer")
    assert not fits("joy", "sympathy") and not fits("neutral", "neutral")
    assert not fits("anger", "mixed")


def test_the_reward_share_is_the_reading_off_the_negative_emotions() -> None:
    term = CoherenceTerm(relevance_weight=0.0, congruence_weight=3.0)
    assert term.reward_share("Do you like music?", _probs(joy=0.7, neutral=0.3)) == 1.0
    assert term.reward_share("Do you like music?", _probs(sadness=0.6, neutral=0.4)) == (
        pytest.approx(0.4)
    )
    # "funeral" is a sadness word: half the neutral reading moves to sadness
    assert term.reward_share("I was at a funeral.", _probs(neutral=1.0)) == pytest.approx(0.5)
    off = CoherenceTerm(relevance_weight=1.0, congruence_weight=0.0)
    assert off.reward_share("I was at a funeral.", _probs(sadness=1.0)) == 1.0


def test_sympathy_outranks_a_neutral_reply_to_a_sad_line_the_model_reads_as_neutral() -> None:
    term = CoherenceTerm(relevance_weight=0.0, congruence_weight=3.0)
    line = "My grandfather passed away on Sunday."
    bonus = term.bonus(line, _probs(neutral=1.0), ["I'm so sorry.", "It was easy.", "Yay!"])
    # sympathy: +3 * 0.5 (fits sadness) - 3 * 0.5 (faults neutral); neutral: 0; cheer: -1.5
    assert bonus == pytest.approx([0.0, 0.0, -1.5])
    sad = term.bonus(line, _probs(sadness=0.4, neutral=0.6), ["I'm so sorry.", "It was easy."])
    assert sad[0] > sad[1]


@pytest.fixture(scope="module")
def ranked(gemma_lm: LoadedLM, gemma_engine: Ct2Engine) -> tuple[GptPolicy, _SharedReading]:
    """gemma-3-270m with the live ranking: MiniLM reward, coherence term (never late)."""
    from pepper_app.policy.reward import MiniLMRewardModel

    reading = _SharedReading(MiniLMRewardModel().model)
    policy = GptPolicy(
        gemma_lm,
        seed=0,
        candidates=PolicyConfig().candidates,
        max_new_tokens=CT2_SAMPLING.max_new_tokens,
        scorer=reading.reward,
        personalise=False,
        coherence=_coherence_term(PolicyConfig(), reading),
        coherence_budget_s=None,
        engine=gemma_engine,
    )
    return policy, reading


def test_the_default_policy_does_not_cheer_a_lonely_birthday(
    ranked: tuple[GptPolicy, _SharedReading],
) -> None:
    from pepper_app.core.dialogue import PolicyContext

    policy, reading = ranked
    line = "Nobody came to my birthday party."  # a dev line the text model reads as neutral
    affect = text_affect_reader(reading.model)(line, [])
    ctx = PolicyContext(user_id="cli", topic="family", user_text=line, affect=affect)
    policy.reseed(0)
    response = policy.respond(ctx)
    texts = [response.text, *(t for t, _ in response.alternatives)]
    stances = [
        stance(t, p.tolist()) for t, p in zip(texts, reading.probabilities(texts), strict=True)
    ]
    assert "cheer" in stances[1:]  # the draw holds cheer, which the reward alone would pick
    assert stances[0] != "cheer"
