"""Fusion: decision-level weighting, learned fusions on synthetic tensors, robustness."""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from pepper_app.affect.circumplex import CIRCUMPLEX
from pepper_app.affect.fusion import (
    DEFAULT_MODEL_DIR,
    FEATURE_DIMS,
    DecisionFusion,
    LearnedFusion,
    build_fusion,
    encode,
)
from pepper_app.affect.modality import ModalityReading, make_affect
from pepper_app.core.affect_types import EMOTIONS, Affect
from pepper_app.core.errors import DataError
from pepper_app.training.fusion_train import Targets, fit_decision, fit_trust, scores, train_fusion


def reading(
    modality: str, emotion: str, confidence: float = 0.8, *, valence: float | None = None
) -> ModalityReading:
    probs = np.full(len(EMOTIONS), 0.02)
    probs[EMOTIONS.index(emotion)] = 1.0
    v, a = CIRCUMPLEX[emotion]
    affect = make_affect(probs, v if valence is None else valence, a, confidence, modality)
    return ModalityReading(affect=affect, features=np.zeros(FEATURE_DIMS[modality], np.float32))


def finite(a: Affect) -> bool:
    return all(math.isfinite(x) for x in (*a.probs, a.valence, a.arousal, a.confidence))


def test_decision_fusion_weights_by_confidence() -> None:
    fused = DecisionFusion().fuse(
        {"text": reading("text", "joy", 0.9), "face": reading("face", "sadness", 0.1)}
    )
    assert fused.emotion == "joy"
    assert fused.valence > 0.6
    assert fused.confidence == pytest.approx(1 - 0.1 * 0.9)
    flipped = DecisionFusion().fuse(
        {"text": reading("text", "joy", 0.1), "face": reading("face", "sadness", 0.9)}
    )
    assert flipped.emotion == "sadness" and flipped.valence < -0.6


def test_decision_fusion_trusts_voice_for_arousal_not_valence() -> None:
    face = reading("face", "joy", 0.5)
    voice = reading("voice", "sadness", 0.5, valence=0.0)
    fused = DecisionFusion().fuse({"face": face, "voice": voice})
    assert fused.valence == pytest.approx(face.affect.valence, abs=0.05)
    assert fused.arousal < face.affect.arousal - 0.3


def test_nothing_usable_gives_a_zero_confidence_neutral(caplog: pytest.LogCaptureFixture) -> None:
    nan_probs = ModalityReading(Affect((math.nan,) * 7, 0.0, 0.0, 0.5, "face"), np.zeros(10))
    negative = ModalityReading(Affect((-1.0, 2, 0, 0, 0, 0, 0), 0.0, 0.0, 0.5, "text"))
    wild = ModalityReading(Affect((1.0, 0, 0, 0, 0, 0, 0), 0.0, 5.0, 0.5, "pepper"))
    unsure = ModalityReading(Affect((1.0, 0, 0, 0, 0, 0, 0), 0.0, 0.0, 1.5, "text"))
    wrong_shape = ModalityReading(Affect.neutral("voice", 0.5), np.zeros(3, np.float32))
    nan_features = ModalityReading(Affect.neutral("body", 0.5), np.full(6, np.nan, np.float32))
    with caplog.at_level(logging.WARNING):
        for fusion in (DecisionFusion(), LearnedFusion.create("model", ("text", "face"))):
            for bad in (nan_probs, negative, wild, unsure, wrong_shape, nan_features):
                modality = bad.affect.source
                fused = fusion.fuse({modality: bad})
                assert fused.confidence == 0.0 and fused.emotion == "neutral", modality
            assert fusion.fuse({}).confidence == 0.0
            assert fusion.fuse({"smell": reading("text", "joy")}).confidence == 0.0
    for needle in (
        "probabilities",
        "outside [-1, 1]",
        "confidence 1.5",
        "shape (3,)",
        "not finite",
    ):
        assert needle in caplog.text
    assert "unknown modality 'smell'" in caplog.text


def test_a_bad_modality_does_not_spoil_the_good_ones(caplog: pytest.LogCaptureFixture) -> None:
    bad = ModalityReading(Affect((math.nan,) * 7, 0.0, 0.0, 0.9, "face"), np.zeros(10))
    with caplog.at_level(logging.WARNING):
        fused = DecisionFusion().fuse({"face": bad, "text": reading("text", "anger")})
    assert finite(fused) and fused.emotion == "anger"


def synthetic_task(n: int, seed: int) -> tuple[list[dict[str, ModalityReading]], Targets]:
    """Face sees valence, voice sees arousal, each noisy: only together do they tell the emotion."""
    rng = np.random.default_rng(seed)
    emotions = rng.integers(len(EMOTIONS), size=n)
    va = np.array([CIRCUMPLEX[EMOTIONS[e]] for e in emotions]) + rng.normal(0, 0.05, (n, 2))
    turns = []
    for (v, a), _ in zip(va, emotions, strict=True):
        face_v = float(np.clip(v + rng.normal(0, 0.15), -1, 1))
        voice_a = float(np.clip(a + rng.normal(0, 0.15), -1, 1))
        flat = np.full(len(EMOTIONS), 1.0 / len(EMOTIONS))
        face = ModalityReading(
            make_affect(flat, face_v, 0.0, 0.8, "face"),
            np.array([face_v * 2, *rng.normal(0, 1, 9)], np.float32),
        )
        voice = ModalityReading(
            make_affect(flat, 0.0, voice_a, 0.8, "voice"),
            np.array([voice_a * 2, *rng.normal(0, 1, 7)], np.float32),
        )
        turn = {"face": face, "voice": voice}
        if rng.random() < 0.15:
            del turn["face" if rng.random() < 0.5 else "voice"]
        turns.append(turn)
    return turns, Targets(emotions, va.astype(np.float32))


@pytest.fixture(scope="module")
def trained() -> Iterator[dict[str, LearnedFusion]]:
    train, train_t = synthetic_task(800, 0)
    val, val_t = synthetic_task(200, 1)
    modalities = ("face", "voice")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny nets: more threads only contend on a shared machine
    try:
        yield {
            kind: train_fusion(kind, train, train_t, val, val_t, modalities, epochs=30, seed=0)[0]
            for kind in ("feature", "model")
        }
    finally:
        torch.set_num_threads(threads)


@pytest.mark.parametrize("kind", ["feature", "model"])
def test_learned_fusion_beats_each_single_modality(
    trained: dict[str, LearnedFusion], kind: str
) -> None:
    test, targets = synthetic_task(400, 2)
    fusion = trained[kind]
    fused = scores([fusion.fuse(t) for t in test], targets)
    for m in ("face", "voice"):
        alone = scores([fusion.fuse({m: t[m]}) if m in t else None for t in test], targets)
        assert fused["va_mae"] < alone["va_mae"] - 0.05, m
        assert fused["accuracy"] > alone["accuracy"] + 0.1, m
    assert fused["accuracy"] > 0.6


def test_model_level_ignores_what_a_masked_modality_holds(
    trained: dict[str, LearnedFusion],
) -> None:
    net = trained["model"].net
    test, _ = synthetic_task(8, 3)
    inputs, mask = encode(test, ("face", "voice"))
    mask[:, 1] = 0.0
    scrambled = dict(inputs)
    scrambled["voice"] = torch.randn_like(inputs["voice"]) * 100
    with torch.inference_mode():
        a = net(inputs, mask)
        b = net(scrambled, mask)
    assert torch.allclose(a[0], b[0], atol=1e-5) and torch.allclose(a[1], b[1], atol=1e-5)


def test_fit_trust_prefers_the_modality_that_is_right() -> None:
    test, targets = synthetic_task(300, 4)
    trust = fit_trust(test, targets, ("face", "voice")).trust
    assert trust["face"][1] == 1.0 and trust["voice"][1] < 0.5  # valence: the face
    assert trust["voice"][2] == 1.0 and trust["face"][2] < 0.5  # arousal: the voice


@pytest.fixture(scope="module")
def calibrated() -> Iterator[DecisionFusion]:
    train, train_t = synthetic_task(800, 0)
    val, val_t = synthetic_task(200, 1)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield fit_decision(train, train_t, val, val_t, ("face", "voice"), epochs=30, seed=0)
    finally:
        torch.set_num_threads(threads)


def test_calibrated_decision_fusion_beats_raw_estimates_and_each_modality(
    calibrated: DecisionFusion,
) -> None:
    """The synthetic modalities' own probabilities are flat: only a calibrator that reads
    their features can name the emotion; fused, face (valence) and voice (arousal) agree."""
    assert set(calibrated.calibration) == {"face", "voice"}
    train, train_t = synthetic_task(800, 0)
    raw = fit_trust(train, train_t, ("face", "voice"))
    test, targets = synthetic_task(400, 2)
    fused = scores([calibrated.fuse(t) for t in test], targets)
    uncalibrated = scores([raw.fuse(t) for t in test], targets)
    assert fused["accuracy"] > uncalibrated["accuracy"] + 0.2
    assert fused["va_mae"] < uncalibrated["va_mae"] + 0.01
    for m in ("face", "voice"):
        alone = scores(
            [calibrated.calibrated(m, t[m]).affect if m in t else None for t in test], targets
        )
        assert fused["va_mae"] < alone["va_mae"] - 0.05, m


def test_calibrated_decision_fusion_round_trips_and_a_broken_file_is_a_data_error(
    calibrated: DecisionFusion, tmp_path: Path
) -> None:
    calibrated.save(tmp_path)
    loaded = DecisionFusion.load(tmp_path)
    assert set(loaded.calibration) == {"face", "voice"}
    assert all(loaded.trust[m] == calibrated.trust[m] for m in ("face", "voice"))
    for turn in synthetic_task(5, 6)[0]:
        assert loaded.fuse(turn) == calibrated.fuse(turn)
    (tmp_path / "decision.safetensors").write_bytes(b"not tensors")
    with pytest.raises(DataError, match="decision-level calibrators"):
        DecisionFusion.load(tmp_path)


def test_save_and_load_round_trip(trained: dict[str, LearnedFusion], tmp_path: Path) -> None:
    test, _ = synthetic_task(5, 5)
    for kind, fusion in trained.items():
        fusion.save(tmp_path)
        loaded = LearnedFusion.load(tmp_path, kind)
        for turn in test:
            assert loaded.fuse(turn) == fusion.fuse(turn)
    trust = DecisionFusion({"face": (1.0, 0.5, 0.25)})
    trust.save(tmp_path)
    assert DecisionFusion.load(tmp_path).trust["face"] == (1.0, 0.5, 0.25)


def test_missing_or_broken_weights_raise_a_data_error(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no trained model-level fusion"):
        LearnedFusion.load(tmp_path, "model")
    (tmp_path / "feature.safetensors").write_bytes(b"not tensors")
    (tmp_path / "feature.json").write_text('{"modalities": ["face"]}')
    with pytest.raises(DataError, match="cannot load the feature-level fusion"):
        LearnedFusion.load(tmp_path, "feature")
    (tmp_path / "decision.json").write_text("{")
    with pytest.raises(DataError, match="decision-level trust"):
        DecisionFusion.load(tmp_path)


@pytest.mark.parametrize("kind", ["decision", "feature", "model"])
def test_shipped_fusions_load_and_read_a_happy_turn(kind: str) -> None:
    fusion = build_fusion(kind)
    assert fusion.kind == kind
    face = ModalityReading(
        make_affect(np.eye(7)[1], 0.8, 0.6, 0.9, "face"),
        np.array([1.2, 0.3, 0.0, 0.0, -0.2, 0.2, 0.2, 0.2, 0.2, 0.2], np.float32),
    )
    fused = fusion.fuse({"face": face})
    assert finite(fused) and fused.valence > 0.2
    assert (DEFAULT_MODEL_DIR / "MODEL_CARD.md").is_file()


def test_training_run_writes_weights_card_plot_and_recording(tmp_path: Path) -> None:
    try:
        from sim.dataset import generate_samples
    except ImportError as exc:
        pytest.skip(f"the simulator's dataset is not available: {exc}")
    from pepper_app.training.fusion_train import run

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        report = run(
            lambda n, seed: generate_samples(n, seed),
            out=tmp_path / "fusion",
            n_per_persona=12,
            n_test_per_persona=6,
            epochs=2,
            seed=0,
            modalities=["face", "body", "voice"],
            personas=["all"],
            command="pytest",
            recording=tmp_path / "train.rrd",
        )
    finally:
        torch.set_num_threads(threads)
    out = tmp_path / "fusion"
    for name in ("feature", "model"):
        assert (out / f"{name}.safetensors").is_file() and (out / f"{name}.json").is_file()
    for name in (
        "decision.json",
        "decision.safetensors",
        "metrics.json",
        "MODEL_CARD.md",
        "fusion_eval.png",
    ):
        assert (out / name).is_file(), name
    assert (tmp_path / "train.rrd").stat().st_size > 0
    results = report["results"]
    assert {"face alone", "voice alone", "decision fusion", "model fusion"} <= set(results)
    assert {"face alone (calibrated)", "decision fusion (uncalibrated)"} <= set(results)
    assert set(build_fusion("decision", out).calibration) == {"face", "body", "voice"}
    assert all(0.0 <= r["accuracy"] <= 1.0 and r["va_mae"] >= 0.0 for r in results.values())
    assert "`pytest`" in (out / "MODEL_CARD.md").read_text()
    assert isinstance(build_fusion("model", out), LearnedFusion)
