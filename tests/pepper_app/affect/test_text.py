"""The text affect model on real MiniLM embeddings: encoder, a short training, the shipped head."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pepper_app.affect.circumplex import affect_reward
from pepper_app.affect.meld import MeldUtterance
from pepper_app.affect.text import (
    HeadConfig,
    SentenceEncoder,
    TextAffectModel,
    default_model_dir,
    packaged_encoder_dir,
)
from pepper_app.core.affect_types import EMOTIONS
from pepper_app.core.errors import ConfigError, DataError
from pepper_app.training.text_train import TrainConfig, class_weights, train_text_model

SENTENCES = {
    "neutral": ["The meeting is at three.", "I put the keys on the table.", "It is Tuesday."],
    "joy": ["I am so happy for you!", "This is wonderful, I love it!", "Yay, we won!"],
    "surprise": ["Wait, what? Really?", "Oh my God, no way!", "You did what?!"],
    "anger": ["Get out of my apartment!", "I am furious with you!", "How dare you!"],
    "sadness": ["I miss her so much.", "I feel so alone tonight.", "He left me, it hurts."],
    "disgust": ["Ew, that is gross.", "That smell is revolting.", "Yuck, disgusting!"],
    "fear": ["I am scared, someone is here.", "Please don't hurt me!", "I'm terrified."],
}


def tiny_meld() -> list[MeldUtterance]:
    out = []
    for d, (emotion, texts) in enumerate(SENTENCES.items()):
        for u, text in enumerate(texts):
            sentiment = {"neutral": "neutral", "joy": "positive", "surprise": "positive"}.get(
                emotion, "negative"
            )
            out.append(MeldUtterance(len(out) + 1, text, "A", emotion, sentiment, d, u))
    return out


@pytest.fixture(scope="module")
def encoder() -> SentenceEncoder:
    return SentenceEncoder(packaged_encoder_dir())


def test_packaged_encoder_is_found_offline() -> None:
    path = packaged_encoder_dir()
    assert (path / "config.json").is_file()
    assert (path / "model.safetensors").is_file()


def test_embeddings_are_unit_384d_and_semantic(encoder: SentenceEncoder) -> None:
    emb = encoder.encode(["I am so happy today", "I feel great joy", "The train leaves at noon"])
    assert emb.shape == (3, 384)
    np.testing.assert_allclose(np.linalg.norm(emb, axis=1), 1.0, atol=1e-5)
    assert emb[0] @ emb[1] > emb[0] @ emb[2] + 0.2


def test_multi_layer_features_are_unit_blocks(encoder: SentenceEncoder) -> None:
    feats = encoder.features(["Oh no!", "Great news, everyone."], layers=(4, 5, 6))
    assert feats.shape == (2, 3 * 384)
    blocks = feats.reshape(2, 3, 384)
    np.testing.assert_allclose(np.linalg.norm(blocks, axis=-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(
        blocks[:, 2], encoder.encode(["Oh no!", "Great news, everyone."]), atol=1e-5
    )
    with pytest.raises(ValueError, match="pooling layers"):
        encoder.features(["x"], layers=(7,))


def test_embedding_does_not_depend_on_batch_mates(encoder: SentenceEncoder) -> None:
    alone = encoder.encode(["Hi."])
    batched = encoder.encode(["Hi.", "A much longer sentence that forces a lot of padding here."])
    np.testing.assert_allclose(alone[0], batched[0], atol=1e-5)


def test_context_informs_but_pooling_covers_the_utterance(encoder: SentenceEncoder) -> None:
    plain = encoder.encode(["Really?"], [()])
    with_context = encoder.encode(["Really?"], [("You won the lottery!",)])
    assert not np.allclose(plain, with_context, atol=1e-3)
    assert float(plain[0] @ with_context[0]) > 0.5
    enc = encoder.tokenize(["Really?"], [("You won the lottery!",)])
    assert int(enc["segment_mask"].sum()) < int(enc["attention_mask"].sum())


def test_class_weights_favour_rare_classes() -> None:
    labels = [0] * 80 + [1] * 20 + [6] * 5
    w = class_weights(labels, 0.5)
    assert w[6] > w[1] > w[0] > 0
    assert float(w[[0, 1, 6]].mean()) == pytest.approx(1.0)
    assert class_weights(labels, 0.0)[[0, 1, 6]].tolist() == [1.0, 1.0, 1.0]


def test_short_training_learns_and_round_trips(tmp_path: Path) -> None:
    data = tiny_meld()
    config = TrainConfig(
        tuned_layers=1,
        context=1,
        epochs=6,
        batch_size=4,
        lr_head=1e-2,
        lr_encoder=1e-4,
        balance=True,
        hidden=0,
    )
    result = train_text_model(data, data, config, cache_dir=tmp_path / "cache", progress=False)
    assert result.history[-1]["loss"] < result.history[0]["loss"]
    assert result.dev.accuracy >= 0.7
    result.model.save(tmp_path / "model")
    assert any((tmp_path / "cache").glob("train-*.pt"))
    loaded = TextAffectModel.load(tmp_path / "model")
    assert loaded.config.tuned_layers == 1 and loaded.config.context == 1
    texts = [u.text for u in data]
    contexts = [
        (data[i - 1].text,) if data[i - 1].dialogue_id == u.dialogue_id else ()
        for i, u in enumerate(data)
    ]
    p_trained, _ = result.model.predict_arrays(texts, contexts)
    p_loaded, va_loaded = loaded.predict_arrays(texts, contexts)
    np.testing.assert_allclose(p_trained, p_loaded, atol=2e-2)
    assert np.all(np.abs(va_loaded) <= 1.0)
    bare, _ = loaded.predict_arrays(["Really?"])
    informed, _ = loaded.predict_arrays(["Really?"], [["My mother just died."]])
    assert not np.allclose(bare, informed)


def test_frozen_multi_layer_training(tmp_path: Path) -> None:
    data = tiny_meld()
    config = TrainConfig(pool_layers=(4, 6), epochs=25, batch_size=8, lr_head=1e-2, hidden=32)
    result = train_text_model(data, data, config, progress=False)
    assert result.dev.accuracy >= 0.8
    assert len(result.history) == 25 and 1 <= result.best_epoch <= 25
    result.model.save(tmp_path / "model")
    loaded = TextAffectModel.load(tmp_path / "model")
    assert loaded.config.pool_layers == (4, 6)
    p_trained, _ = result.model.predict_arrays([u.text for u in data])
    p_loaded, _ = loaded.predict_arrays([u.text for u in data])
    np.testing.assert_allclose(p_trained, p_loaded, atol=1e-6)


def test_bad_training_config_is_rejected() -> None:
    with pytest.raises(ConfigError, match="epochs"):
        train_text_model(tiny_meld(), tiny_meld(), TrainConfig(epochs=0), progress=False)
    with pytest.raises(ConfigError, match="tuned_layers"):
        train_text_model(tiny_meld(), tiny_meld(), TrainConfig(tuned_layers=9), progress=False)
    with pytest.raises(ConfigError, match="pool_layers"):
        config = TrainConfig(tuned_layers=1, pool_layers=(4, 6))
        train_text_model(tiny_meld(), tiny_meld(), config, progress=False)


def test_bad_model_directories(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such text affect model directory"):
        TextAffectModel.load(tmp_path / "absent")
    (tmp_path / "m").mkdir()
    with pytest.raises(DataError, match=r"missing config\.json"):
        TextAffectModel.load(tmp_path / "m")
    (tmp_path / "m" / "config.json").write_text('{"format": "other"}', encoding="utf-8")
    (tmp_path / "m" / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(DataError, match="not a text affect model config"):
        TextAffectModel.load(tmp_path / "m")
    (tmp_path / "m" / "config.json").write_text(HeadConfig().to_json(), encoding="utf-8")
    with pytest.raises(DataError, match="unreadable weights"):
        TextAffectModel.load(tmp_path / "m")
    bad = json.loads(HeadConfig().to_json()) | {"colour": "red"}
    (tmp_path / "m" / "config.json").write_text(json.dumps(bad), encoding="utf-8")
    with pytest.raises(DataError, match="unknown config key"):
        TextAffectModel.load(tmp_path / "m")


@pytest.fixture
def default_model(text_model: TextAffectModel) -> TextAffectModel:
    return text_model


def test_shipped_model_works_out_of_the_box(default_model: TextAffectModel) -> None:
    assert default_model.model_dir == default_model_dir()
    assert (default_model_dir() / "MODEL_CARD.md").is_file()
    assert (default_model_dir() / "model.safetensors").stat().st_size <= 25 * 2**20
    happy, angry, sad = default_model.predict(
        ["I'm so happy for you, this is wonderful!", "Get out! I hate you!", "I miss him so much."]
    )
    assert happy.source == "text" and sum(happy.probs) == pytest.approx(1.0)
    assert happy.emotion == "joy" and happy.valence > 0.2 and affect_reward(happy) > 0.3
    assert angry.emotion in ("anger", "disgust") and angry.valence < 0 and affect_reward(angry) < 0
    assert sad.emotion == "sadness" and sad.valence < happy.valence
    assert sad.arousal < happy.arousal
    assert 0.0 <= happy.confidence <= 1.0
    emb = default_model.embed(["I am so happy today", "I feel great joy", "The train is late"])
    assert emb.shape == (3, 384)
    np.testing.assert_allclose(np.linalg.norm(emb, axis=1), 1.0, atol=1e-5)
    assert emb[0] @ emb[1] > emb[0] @ emb[2]


def test_predict_rejects_bad_input(default_model: TextAffectModel) -> None:
    with pytest.raises(ValueError, match="text 1 is empty"):
        default_model.predict(["fine", "  "])
    assert default_model.predict([]) == []
    if default_model.config.context:
        with pytest.raises(ValueError, match="contexts for"):
            default_model.predict(["a", "b"], [["x"]])


def test_emotion_order_is_the_shared_one(default_model: TextAffectModel) -> None:
    assert default_model.config.emotions == EMOTIONS
