"""LoRA adapters on a causal LM: the wrap, the frozen reference it implies, and the merge.

A pretrained base (gemma-3-270m, SmolLM2) is too large to copy per PPO run or per
user: PPO and the online learner train LoRA adapters on it instead
(`wrap_lora`). The KL penalty's frozen reference is then the same base with its
adapters switched off (`AdapterDisabled`), so no second copy of the weights is
held. For fast sampling the adapters are folded into the base weights and
written as an ordinary Hugging Face model directory (`save_merged`), which
`pepper_app.policy.lm.load_lm` loads and the CTranslate2 converter
(`pepper_app.policy.ct2_engine`) turns into an int8 model; the training model
is left as it was (nothing is merged in place).

Threads: `AdapterDisabled` switches the adapters off for the length of one
forward pass on the model it shares with the policy, so nothing may run the
policy on another thread meanwhile (PPO and `GptPolicy` serialise their passes).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

import torch
from torch import nn

from pepper_app.core.errors import ConfigError, DataError

AdapterMode = Literal["auto", "full", "lora"]
ADAPTER_MODES: tuple[str, ...] = ("auto", "full", "lora")
LORA_RANK = 8
LORA_ALPHA = 16
LORA_ABOVE_PARAMS = 50_000_000
"""`auto` picks LoRA for a base LM with more parameters than this (not the embedded GPT)."""
ADAPTER_NAME = "default"


def is_lora(model: Any) -> bool:
    """Whether `model` is a peft model carrying LoRA adapters."""
    from peft import PeftModel

    return isinstance(model, PeftModel)


def resolve_mode(mode: str, parameters: int, lora_above_params: int = LORA_ABOVE_PARAMS) -> str:
    """'full' or 'lora' for `mode` ('auto' picks LoRA above `lora_above_params` parameters).

    Raises:
        ConfigError: `mode` is not one of `ADAPTER_MODES`.
    """
    if mode not in ADAPTER_MODES:
        raise ConfigError("adapter", "mode", mode, "'auto', 'full' or 'lora'")
    if mode == "auto":
        return "lora" if parameters > lora_above_params else "full"
    return mode


def lora_config() -> Any:
    """The LoRA settings every adapter of the project uses (peft's default target modules).

    Rank 8 on the attention projections peft picks for the model type (query and
    value for Llama and Gemma, the fused c_attn for GPT-2): a user's adapter
    stays small enough to keep one per person.
    """
    from peft import LoraConfig

    return LoraConfig(r=LORA_RANK, lora_alpha=LORA_ALPHA, lora_dropout=0.0, task_type="CAUSAL_LM")


def wrap_lora(model: nn.Module) -> Any:
    """`model` with fresh LoRA adapters (the B matrices zero, so it computes what `model` did).

    The adapters are injected into `model` itself: keep no other handle on it
    for sampling the unadapted base (use `AdapterDisabled`). Only the adapters
    require gradients afterwards.

    Raises:
        ConfigError: peft knows no LoRA target modules for this model type.
    """
    from peft import get_peft_model
    from transformers.pytorch_utils import Conv1D

    config = lora_config()
    # GPT-2 stores its projections transposed (Conv1D); LoRA must know.
    config.fan_in_fan_out = any(isinstance(m, Conv1D) for m in model.modules())
    try:
        return get_peft_model(model, config)
    except ValueError as exc:
        raise ConfigError(
            "adapter",
            "mode",
            "lora",
            f"a model type peft knows LoRA target modules for ({exc}); or adapter 'full'",
        ) from exc


def load_lora(model: nn.Module, adapter_dir: Path, *, trainable: bool) -> Any:
    """`model` with the LoRA adapter saved in `adapter_dir` (by `save_pretrained` of a wrap).

    Raises:
        DataError: `adapter_dir` holds no adapter, or one that does not fit `model`.
    """
    from peft import PeftModel

    if not (adapter_dir / "adapter_config.json").is_file():
        raise DataError(f"{adapter_dir}: no LoRA adapter (adapter_config.json missing)")
    try:
        return PeftModel.from_pretrained(model, str(adapter_dir), is_trainable=trainable)
    except (OSError, ValueError, RuntimeError, KeyError) as exc:
        raise DataError(
            f"{adapter_dir}: the LoRA adapter does not load on this base LM "
            f"({type(exc).__name__}: {exc})"
        ) from exc


class AdapterDisabled(nn.Module):
    """The frozen reference of a LoRA policy: the same module with its adapters switched off.

    Called like the policy (same keywords, same outputs); `config` and
    `get_output_embeddings` are the base's. Its parameters are the policy's, so
    a caller freezing "the reference" must skip it (`is_view`), or it would
    freeze the adapters being trained.
    """

    is_view = True

    def __init__(self, policy: nn.Module) -> None:
        super().__init__()
        if not is_lora(policy):
            raise ConfigError(
                "AdapterDisabled", "policy", type(policy).__name__, "a peft LoRA model"
            )
        self.policy = policy

    @property
    def config(self) -> Any:
        return self.policy.config

    def get_output_embeddings(self) -> nn.Module:
        result: nn.Module = self.policy.get_output_embeddings()  # type: ignore[operator]
        return result

    def forward(self, **kwargs: Any) -> Any:
        with self.policy.disable_adapter():  # type: ignore[operator]
            return self.policy(**kwargs)


def merged_state_dict(model: Any) -> dict[str, torch.Tensor]:
    """The base's state dict with every LoRA delta folded into its weight, under base names.

    Computed out of place: `model` and its adapters are unchanged, so training
    (and the frozen reference) go on bit for bit. Tensors of layers without an
    adapter are the model's own (not copied).

    Raises:
        ConfigError: `model` carries no LoRA adapters.
    """
    from peft.tuners.lora import LoraLayer

    if not is_lora(model):
        raise ConfigError("merge", "model", type(model).__name__, "a peft LoRA model")
    base = model.get_base_model()
    merged: dict[str, torch.Tensor] = {}
    with torch.no_grad():
        for name, module in base.named_modules():
            if isinstance(module, LoraLayer) and ADAPTER_NAME in module.lora_A:
                layer: Any = module
                weight = layer.get_base_layer().weight
                delta = layer.get_delta_weight(ADAPTER_NAME).to(weight.dtype)
                merged[f"{name}.weight"] = (weight + delta).contiguous()
    for key, tensor in base.state_dict().items():
        if ".lora_" in key:
            continue
        plain = key.replace(".base_layer.", ".")
        if plain in merged:
            continue
        merged[plain] = tensor
    return merged


def save_merged(model: Any, tokenizer: Any, out: Path) -> Path:
    """Write `model` with its adapters merged as a plain Hugging Face model directory.

    The directory holds config.json (without a GGUF `quantization_config`, which
    the CTranslate2 converter refuses), the weights as safetensors and the
    tokenizer: `load_lm(out)` loads it, and it converts to CTranslate2 like the
    base. `model` itself is unchanged.

    Returns:
        `out`.

    Raises:
        ConfigError: `model` carries no LoRA adapters.
    """
    from transformers.utils import logging as hf_logging

    state = merged_state_dict(model)
    base = model.get_base_model()
    out.mkdir(parents=True, exist_ok=True)
    bars = hf_logging.is_progress_bar_enabled()
    hf_logging.disable_progress_bar()
    try:
        base.save_pretrained(out, state_dict=state)
    finally:
        if bars:
            hf_logging.enable_progress_bar()
    tokenizer.save_pretrained(out)
    config_file = out / "config.json"
    config = json.loads(config_file.read_text(encoding="utf-8"))
    if config.pop("quantization_config", None) is not None:
        config_file.write_text(json.dumps(config, indent=2, sort_keys=True), encoding="utf-8")
    return out
