"""Pretraining: a tiny run lowers the loss and writes a loadable, documented model directory."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
from transformers import AutoModelForCausalLM, AutoTokenizer

from pepper_app.cli.main import main
from pepper_app.core.errors import DataError, UsageError
from pepper_app.policy.corpus import generate_corpus, write_corpus
from pepper_app.policy.lm import default_lm_dir
from pepper_app.training.pretrain import PAD, PretrainConfig, pretrain

TINY = PretrainConfig(
    steps=25,
    batch_size=16,
    lr=3e-3,
    warmup_steps=2,
    vocab_size=400,
    n_layer=1,
    n_embd=64,
    n_head=2,
    n_positions=128,
    threads=1,
)


@pytest.fixture(scope="module")
def small_corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("corpus") / "dialogue.jsonl"
    exchanges = generate_corpus(400, seed=1)
    exchanges = [
        replace(e, split="held_out" if i % 8 == 0 else "train") for i, e in enumerate(exchanges)
    ]
    write_corpus(path, exchanges)
    return path


def test_tiny_pretrain_lowers_loss_and_writes_a_loadable_dir(
    small_corpus: Path, tmp_path: Path
) -> None:
    out = tmp_path / "model"
    result = pretrain(small_corpus, out, TINY, command="test", progress=False)
    assert result.final_loss < result.first_loss - 0.5
    assert result.held_out_perplexity < result.first_loss**3
    assert result.train_examples == 350 and result.held_out_examples == 50
    for name in ("config.json", "model.safetensors", "tokenizer.json", "MODEL_CARD.md", "loss.png"):
        assert (out / name).is_file(), name
    tokenizer = AutoTokenizer.from_pretrained(out, local_files_only=True)
    model = AutoModelForCausalLM.from_pretrained(out, local_files_only=True)
    assert tokenizer.pad_token == PAD and tokenizer.pad_token_id != tokenizer.eos_token_id
    assert model.config.pad_token_id == tokenizer.pad_token_id
    assert model.get_input_embeddings().weight.shape[0] == len(tokenizer)
    card = (out / "MODEL_CARD.md").read_text(encoding="utf-8")
    assert "25 steps" in card and f"perplexity {result.held_out_perplexity:.2f}" in card
    assert "dialogue.jsonl" in card and "Date:" in card
    log = json.loads((out / "training_log.json").read_text(encoding="utf-8"))
    assert len(log["losses"]) == 25


def test_same_seed_gives_the_same_weights(small_corpus: Path, tmp_path: Path) -> None:
    config = replace(TINY, steps=3)
    a = pretrain(small_corpus, tmp_path / "a", config, progress=False)
    b = pretrain(small_corpus, tmp_path / "b", config, progress=False)
    assert a.final_loss == b.final_loss
    assert (tmp_path / "a/model.safetensors").read_bytes() == (
        tmp_path / "b/model.safetensors"
    ).read_bytes()


def _cli(argv: list[str]) -> int:
    return main(["policy", "pretrain", *argv])


def test_cli_prints_a_json_summary_last(
    small_corpus: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cli"
    argv = ["--corpus", str(small_corpus), "--out", str(out), "--steps", "3", "--tiny", "--json"]
    assert _cli(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["verb"] == "policy pretrain" and summary["steps"] == 3
    assert summary["held_out_perplexity"] > 1.0
    card = (out / "MODEL_CARD.md").read_text(encoding="utf-8")
    assert "pepper-app policy pretrain --corpus" in card and "--steps 3" in card


def test_bad_inputs_are_clear_errors(
    small_corpus: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--corpus", str(small_corpus), "--out", str(tmp_path / "x"), "--steps", "0"]
    assert _cli(argv) == UsageError.exit_code
    assert "--steps 0: expected a positive number of steps" in capsys.readouterr().err
    assert _cli(["--corpus", str(tmp_path / "absent.jsonl"), "--out", str(tmp_path / "x")]) == 3
    assert "cannot read the dialogue corpus" in capsys.readouterr().err
    with pytest.raises(DataError, match="cannot read"):
        pretrain(tmp_path / "absent.jsonl", tmp_path / "y", TINY, progress=False)
    train_only = tmp_path / "train_only.jsonl"
    write_corpus(train_only, generate_corpus(20, seed=2))
    lines = [json.loads(x) for x in train_only.read_text().splitlines()]
    train_only.write_text("".join(json.dumps({**x, "split": "train"}) + "\n" for x in lines))
    with pytest.raises(DataError, match="held_out"):
        pretrain(train_only, tmp_path / "z", TINY, progress=False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(UsageError, match="not a directory"):
        pretrain(small_corpus, tmp_path / "file", TINY, progress=False)


def test_shipped_model_has_a_card_and_fits_the_size_budget() -> None:
    shipped = default_lm_dir()
    weights = shipped / "model.safetensors"
    assert weights.is_file(), f"the embedded model is missing at {shipped}"
    assert weights.stat().st_size <= 20_000_000
    card = (shipped / "MODEL_CARD.md").read_text(encoding="utf-8")
    assert "pepper-app policy pretrain" in card and "perplexity" in card
