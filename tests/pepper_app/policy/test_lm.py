"""LM loading: local directories, hub ids offline, not-a-model directories, pad handling."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from transformers import GPT2Config, GPT2LMHeadModel, PreTrainedTokenizerFast

from pepper_app.core.errors import PepperAppError
from pepper_app.policy.lm import (
    PAD_TOKEN,
    LMLoadError,
    default_lm_dir,
    fuse_activations,
    load_lm,
)
from pepper_app.training.pretrain import EOS, train_tokenizer

_TEXT = ["[topic: pets] [mood: joy]\nUser: My cat is lovely.\nRobot: How nice! What is her name?"]


def _save_tiny(
    directory: Path, *, pad: str | None, gpt2_style: PreTrainedTokenizerFast | None = None
) -> Path:
    """A random 1-layer GPT-2 and a byte-level tokenizer; `pad` None saves `gpt2_style`
    (the shared tiny tokenizer: eos is its only special token, as GPT-2's)."""
    if pad is None:
        assert gpt2_style is not None
        tok = gpt2_style
    else:
        tok = train_tokenizer(_TEXT * 8, vocab_size=300)
        if pad == EOS:
            tok.pad_token = EOS
    torch.manual_seed(0)
    config = GPT2Config(
        vocab_size=len(tok),
        n_positions=64,
        n_embd=32,
        n_layer=1,
        n_head=2,
        eos_token_id=tok.eos_token_id,
        bos_token_id=tok.eos_token_id,
    )
    GPT2LMHeadModel(config).save_pretrained(directory)
    tok.save_pretrained(directory)
    return directory


def test_loads_a_local_directory_on_cpu(tmp_path: Path) -> None:
    lm = load_lm(_save_tiny(tmp_path / "m", pad="default"), device="cpu")
    assert lm.device == torch.device("cpu")
    assert not lm.model.training
    assert lm.tokenizer.pad_token == PAD_TOKEN
    assert lm.tokenizer.padding_side == "left"
    assert next(lm.model.parameters()).dtype == torch.float32
    assert lm.name == str(tmp_path / "m")


def test_gpt2_gelu_is_swapped_for_the_fused_kernel_with_the_same_outputs() -> None:
    from transformers.activations import NewGELUActivation

    torch.manual_seed(0)
    config = GPT2Config(vocab_size=50, n_positions=16, n_embd=32, n_layer=2, n_head=2)
    plain = GPT2LMHeadModel(config).eval()
    fused = GPT2LMHeadModel(config).eval()
    fused.load_state_dict(plain.state_dict())
    assert fuse_activations(fused) == 2 and fuse_activations(fused) == 0
    assert not any(isinstance(m, NewGELUActivation) for m in fused.modules())
    ids = torch.randint(0, 50, (3, 12))
    with torch.no_grad():
        assert torch.allclose(plain(ids).logits, fused(ids).logits, atol=1e-5)
    relu = GPT2LMHeadModel(GPT2Config(**{**config.to_dict(), "activation_function": "relu"}))
    assert fuse_activations(relu) == 0


def test_loading_fuses_the_activations(tmp_path: Path) -> None:
    from transformers.activations import NewGELUActivation

    lm = load_lm(_save_tiny(tmp_path / "m", pad="default"), device="cpu")
    assert not any(isinstance(m, NewGELUActivation) for m in lm.model.modules())


def test_a_tokenizer_without_pad_gets_a_distinct_one(
    tmp_path: Path, tiny_tokenizer: PreTrainedTokenizerFast
) -> None:
    directory = _save_tiny(tmp_path / "m", pad=None, gpt2_style=tiny_tokenizer)
    before = GPT2LMHeadModel.from_pretrained(directory).get_input_embeddings().weight.shape[0]
    lm = load_lm(directory, device="cpu")
    tok = lm.tokenizer
    assert tok.pad_token == PAD_TOKEN and tok.pad_token_id != tok.eos_token_id
    assert lm.model.get_input_embeddings().weight.shape[0] == before + 1 == len(tok)
    assert lm.model.config.pad_token_id == tok.pad_token_id
    assert lm.model.generation_config.pad_token_id == tok.pad_token_id
    batch = tok(["My cat", "Robot: How nice!"], padding=True, return_tensors="pt")
    assert int(batch["input_ids"][0, 0]) == tok.pad_token_id
    logits = lm.model(**batch).logits
    assert logits.shape[-1] == len(tok) and torch.isfinite(logits).all()


def test_pad_equal_to_eos_is_replaced(tmp_path: Path) -> None:
    lm = load_lm(_save_tiny(tmp_path / "m", pad=EOS), device="cpu")
    assert lm.tokenizer.pad_token_id != lm.tokenizer.eos_token_id


def test_dtype_selection(tmp_path: Path) -> None:
    lm = load_lm(_save_tiny(tmp_path / "m", pad="default"), device="cpu", dtype="bfloat16")
    assert next(lm.model.parameters()).dtype == torch.bfloat16
    with pytest.raises(LMLoadError, match="dtype 'int8'"):
        load_lm(tmp_path / "m", device="cpu", dtype="int8")


def test_unknown_hub_id_offline_suggests_a_local_directory(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(LMLoadError) as err:
        load_lm("pepper-app-tests/no-such-model-3f9a", device="cpu")
    message = str(err.value)
    assert "'pepper-app-tests/no-such-model-3f9a'" in message
    assert "HF_HUB_OFFLINE" in message and "local model directory" in message
    assert isinstance(err.value, PepperAppError) and err.value.exit_code != 0


def test_unknown_hub_id_with_an_unreachable_hub_fails_fast(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    monkeypatch.delenv("TRANSFORMERS_OFFLINE", raising=False)
    monkeypatch.setenv("HF_ENDPOINT", "http://127.0.0.1:9")
    with pytest.raises(LMLoadError) as err:
        load_lm("pepper-app-tests/no-such-model-3f9a", device="cpu")
    assert "127.0.0.1:9" in str(err.value) and "cannot be reached" in str(err.value)
    assert "local model directory" in str(err.value)


def test_directories_that_are_not_models(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(LMLoadError, match=r"no config\.json"):
        load_lm(empty, device="cpu")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "config.json").write_text("{not json")
    with pytest.raises(LMLoadError, match="not valid JSON"):
        load_lm(broken, device="cpu")
    no_weights = tmp_path / "no_weights"
    no_weights.mkdir()
    (no_weights / "config.json").write_text(json.dumps({"model_type": "gpt2"}))
    with pytest.raises(LMLoadError, match="no weights"):
        load_lm(no_weights, device="cpu")
    with pytest.raises(LMLoadError, match="no such model directory"):
        load_lm(tmp_path / "absent", device="cpu")
    with pytest.raises(LMLoadError, match="no such model directory"):
        load_lm("./absent-model-dir", device="cpu")


def test_devices(tmp_path: Path) -> None:
    with pytest.raises(LMLoadError, match="device 'tpu'"):
        load_lm(tmp_path, device="tpu")
    if not torch.cuda.is_available():
        with pytest.raises(LMLoadError, match="no CUDA device"):
            load_lm(tmp_path, device="cuda")


def test_the_embedded_model_loads_offline(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    lm = load_lm(default_lm_dir(), device="cpu")
    assert lm.tokenizer.pad_token_id != lm.tokenizer.eos_token_id
    assert lm.model.config.n_positions >= 128
