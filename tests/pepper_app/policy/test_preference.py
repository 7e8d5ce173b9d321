"""The per-user preference model: learns a taste from reactions, ranks candidates, persists."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pepper_app.core.errors import ConfigError, DataError
from pepper_app.policy.preference import PREFERENCE_FILE, PreferenceModel

CALM = [
    "I see.",
    "That is nice.",
    "Books are quiet company.",
    "A calm evening sounds good.",
    "Tea helps.",
    "I understand.",
    "Rain is soothing.",
]
GUSHING = [
    "Wow, that is amazing!!! I love it so much!",
    "Fantastic! Brilliant! What an incredible, wonderful day that must have been!",
    "Awesome!!! Tell me everything, this is so exciting!",
    "Oh wow, I am so excited, that is the best thing ever!",
    "Incredible! Amazing! I absolutely love hearing about it!",
    "That is wonderful, wonderful news, how fantastic!!!",
]


@pytest.fixture(scope="module")
def embed(text_model):
    return text_model.embed


def _introvert(embed) -> PreferenceModel:
    """Reactions of a person who likes calm, short remarks and dislikes gushing."""
    model = PreferenceModel(embed)
    for calm, gush in zip(CALM[:5], GUSHING[:5], strict=True):
        model.observe(calm, 0.15)
        model.observe(gush, -0.2)
    return model


def test_ranks_unseen_responses_by_the_learnt_taste(embed) -> None:
    model = _introvert(embed)
    assert model.ready and model.n == 10
    calm, gush = model.predict([CALM[6], GUSHING[5]])
    assert calm > 0.0 > gush


def test_the_opposite_reactions_give_the_opposite_ranking(embed) -> None:
    model = PreferenceModel(embed)
    for calm, gush in zip(CALM[:5], GUSHING[:5], strict=True):
        model.observe(calm, -0.2)
        model.observe(gush, 0.2)
    calm, gush = model.predict([CALM[6], GUSHING[5]])
    assert gush > calm


def test_not_ready_before_min_samples_and_bad_scores_ignored(embed) -> None:
    model = PreferenceModel(embed, min_samples=3)
    model.observe("Nice.", 0.1)
    model.observe("Good.", math.nan)
    model.observe("   ", 0.4)
    assert model.n == 1 and not model.ready
    with pytest.raises(ValueError, match="1 reactions: ranking needs >= 3"):
        model.predict(["Hello."])


@pytest.mark.parametrize(
    ("field", "kwargs"), [("ridge", {"ridge": 0}), ("min_samples", {"min_samples": 1})]
)
def test_bad_settings_are_refused(embed, field: str, kwargs: dict) -> None:
    with pytest.raises(ConfigError, match=field):
        PreferenceModel(embed, **kwargs)


def test_save_and_load_round_trip(embed, tmp_path: Path) -> None:
    model = _introvert(embed)
    model.save(tmp_path / "u")
    restored = PreferenceModel(embed)
    assert restored.load(tmp_path / "u")
    texts = [CALM[6], GUSHING[5], "Hello there."]
    assert restored.n == model.n
    np.testing.assert_allclose(restored.predict(texts), model.predict(texts))
    assert not restored.load(tmp_path / "nobody")
    assert restored.n == 0 and not restored.ready


def test_a_broken_file_is_a_data_error(embed, tmp_path: Path) -> None:
    (tmp_path / PREFERENCE_FILE).write_bytes(b"not safetensors")
    with pytest.raises(DataError, match="unreadable preference model"):
        PreferenceModel(embed).load(tmp_path)


def test_style_cues_are_learnt_when_the_embedding_says_nothing() -> None:
    """With an embedder that gives every text the same vector and lines of equal length,
    the exclamation and question marks alone must carry a person's taste."""
    model = PreferenceModel(lambda texts: np.ones((len(texts), 4)) / 2.0)
    for line in ("Nice day today", "Good food here", "Lovely book again"):
        model.observe(line + ".", 0.1)
        model.observe(line + "!!", -0.1)
        model.observe(line + "?", 0.05)
    calm, gush, asked = model.predict(["Quiet walk outside.", "Quiet walk outside!", "Why not?"])
    assert calm > asked > gush


def test_a_model_from_another_feature_set_or_embedder_is_a_data_error(
    embed, tmp_path: Path
) -> None:
    model = _introvert(embed)
    model.save(tmp_path / "u")
    small = PreferenceModel(lambda texts: np.zeros((len(texts), 8)))
    with pytest.raises(DataError, match="dimension 387, this embedder gives 11"):
        small.load(tmp_path / "u")
    from safetensors.numpy import load_file, save_file

    data = load_file(str(tmp_path / "u" / PREFERENCE_FILE))
    del data["version"]
    save_file(data, str(tmp_path / "u" / PREFERENCE_FILE))
    with pytest.raises(DataError, match="feature version 1, this app reads version 2"):
        PreferenceModel(embed).load(tmp_path / "u")
