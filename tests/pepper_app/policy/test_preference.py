"""The per-user preference model: learns a taste from reactions, ranks candidates, persists.

It reads a reply only through the text model's embedding: the checks below fail if
hand-picked cues, or anything of the simulator's, reach its features.
"""

from __future__ import annotations

import ast
import hashlib
import logging
import math
import re
from pathlib import Path

import numpy as np
import pytest

from pepper_app.core.errors import ConfigError, DataError
from pepper_app.policy.preference import (
    EMBED_SCALE,
    FEATURES_VERSION,
    PREFERENCE_FILE,
    PreferenceModel,
)

POLICY = Path(__file__).resolve().parents[3] / "pepper_app" / "policy"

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


def _letters_embed(texts: list[str]) -> np.ndarray:
    """A fake embedder that sees only the letters of a text (not its marks or spacing)."""
    rows = []
    for text in texts:
        letters = re.sub(r"[^a-z]", "", text.lower())
        digest = hashlib.sha256(letters.encode()).digest()
        rows.append(np.frombuffer(digest, dtype=np.uint8)[:16].astype(np.float64) - 127.5)
    return np.array(rows)


def test_the_features_are_the_embedding_alone() -> None:
    """No hand-picked cue: the features are the scaled embedding, of the
    embedder's dimension, so texts that differ only in length of punctuation, "?"
    or "!" (which the embedder here cannot see) get identical features."""
    model = PreferenceModel(_letters_embed)
    texts = ["Nice day today.", "Nice day today!!!", "Nice day today???", "Nice   day today"]
    phi = model.features(texts)
    assert phi.shape == (4, 16)
    emb = _letters_embed(texts)
    np.testing.assert_allclose(phi, EMBED_SCALE * emb)
    for row in phi[1:]:
        np.testing.assert_array_equal(row, phi[0])
    constant = PreferenceModel(lambda texts: np.ones((len(texts), 4)))
    for line in ("Nice day today", "Good food here", "Lovely book again"):
        constant.observe(line + ".", 0.1)
        constant.observe(line + "!!", -0.1)
        constant.observe(line + "?", 0.05)
    scores = constant.predict(["Quiet walk outside.", "Quiet walk outside!", "Why not?"])
    assert max(scores) - min(scores) == pytest.approx(0.0, abs=1e-12)  # nothing to tell apart


def test_the_features_do_not_depend_on_the_simulator(embed) -> None:
    """The features of a text are the same whatever the simulator would read off it:
    only the embedder decides them (fails if sim.taste / sim.appraisal readings are
    appended to, or mixed into, the feature vector)."""
    model = PreferenceModel(embed)
    texts = ["Wow, amazing! What do you love most about it?", "I see."]
    phi = model.features(texts)
    emb = np.asarray(embed(texts), dtype=np.float64)
    assert phi.shape == emb.shape
    np.testing.assert_allclose(phi, EMBED_SCALE * emb)


def _imported(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_the_policy_never_imports_the_simulator() -> None:
    """Nothing in pepper_app.policy (the preference model, the reward model, the
    ranking) may read the simulator's appraisal, tastes or personas."""
    files = sorted(POLICY.rglob("*.py"))
    assert any(f.name == "preference.py" for f in files)
    for path in files:
        bad = {n for n in _imported(path) if n == "sim" or n.startswith("sim.")}
        assert not bad, f"{path.relative_to(POLICY.parent.parent)} imports {sorted(bad)}"


def test_a_model_of_an_older_feature_version_is_ignored_with_a_warning(
    embed, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from safetensors.numpy import load_file, save_file

    model = _introvert(embed)
    model.save(tmp_path / "u")
    path = tmp_path / "u" / PREFERENCE_FILE
    data = load_file(str(path))
    data["version"] = np.array([2], dtype=np.int64)  # version 2: embedding + three style cues
    data["sum_x"] = np.concatenate([data["sum_x"], np.zeros(3)])
    save_file(data, str(path))
    restored = PreferenceModel(embed)
    with caplog.at_level(logging.WARNING, logger="pepper_app.policy.preference"):
        assert not restored.load(tmp_path / "u")
    assert restored.n == 0 and not restored.ready
    assert f"feature version 2, this app reads version {FEATURES_VERSION}" in caplog.text
    assert "learnt afresh" in caplog.text
    del data["version"]
    save_file(data, str(path))
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="pepper_app.policy.preference"):
        assert not PreferenceModel(embed).load(tmp_path / "u")
    assert "feature version 1" in caplog.text


def test_a_model_from_another_embedder_is_a_data_error(embed, tmp_path: Path) -> None:
    model = _introvert(embed)
    model.save(tmp_path / "u")
    small = PreferenceModel(lambda texts: np.ones((len(texts), 8)))
    with pytest.raises(DataError, match="dimension 384, this embedder gives 8"):
        small.load(tmp_path / "u")


def test_it_learns_simulated_people_s_tastes_from_noisy_reactions(embed) -> None:
    """People whose hidden tastes (`sim.taste`) the model is never shown: from 100
    noisy reactions each, its predictions on unseen lines follow each person's
    appraisal better than chance; with the reactions shuffled, not."""
    from sim.appraisal import appraise
    from sim.personas import PERSONAS
    from sim.utterances import UtteranceBank

    rng = np.random.default_rng(0)
    bank = [line.text for line in UtteranceBank.load().lines]
    styled = [
        f"{opening} {line}"
        for opening, line in zip(
            rng.choice(OPENINGS, size=len(bank)), rng.permutation(bank), strict=True
        )
    ]
    lines = [*bank[::2], *styled[::2]]
    rows = np.asarray(embed(lines), dtype=np.float64)
    cached = dict(zip(lines, rows, strict=True))

    def lookup(texts: list[str]) -> np.ndarray:
        return np.array([cached[t] for t in texts])

    corr: dict[bool, list[float]] = {False: [], True: []}
    for k, persona in enumerate(PERSONAS.values()):
        taste = persona.draw_taste(np.random.default_rng(k))
        order = rng.permutation(len(lines))
        train, test = [lines[i] for i in order[:100]], [lines[i] for i in order[100:300]]
        true = {t: appraise(t, taste, None)[0] for t in [*train, *test]}
        for shuffled in (False, True):
            model = PreferenceModel(lookup)
            scores = [true[t] + rng.normal(0.0, 0.05) for t in train]
            if shuffled:
                scores = list(rng.permutation(scores))
            for text, score in zip(train, scores, strict=True):
                model.observe(text, score)
            predicted = model.predict(test)
            corr[shuffled].append(np.corrcoef(predicted, [true[t] for t in test])[0, 1])
    assert np.mean(corr[False]) > 0.25
    assert np.mean(corr[True]) < np.mean(corr[False]) - 0.15


OPENINGS = (
    "I see.",
    "Fair point.",
    "Wow, how wonderful!",
    "I'm sorry, that sounds hard.",
    "Did you know that 90 percent of people agree?",
    "Haha, that's funny.",
    "Certainly, I appreciate that.",
    "Yeah, cool stuff.",
    "I love that, my favourite thing too!",
    "What do you think about it?",
)
