"""PPO training checkpoints: policy weights, value head, optimiser, KL controller, RNG.

Layout of a checkpoint directory::

    DIR/policy/         the policy as a Hugging Face model directory (+ tokenizer),
                        loadable on its own by `load_lm(DIR/policy)`; for a LoRA
                        policy, the base with the adapters merged
                        (`pepper_app.policy.adapters.save_merged`), which the
                        CTranslate2 converter takes like any model directory
    DIR/adapter/        a LoRA policy's adapters (peft's adapter_config.json and
                        adapter_model.safetensors): what a resumed run trains on
    DIR/trainer.pt      value head, Adam state, KL controller, sampling RNG, step
    DIR/checkpoint.json version, step, base LM, PPO config, history of step stats

A save writes every part next to its final name and renames it into place, the
metadata last; reading checks that the parts agree on the step. Other files in
DIR (the recording, the plot, a reward head) are left alone. Restoring
all of the above makes `--resume` take exactly the step the run would have taken.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from pepper_app.core.atomic import atomic_dir, atomic_path, recover_dir, write_text
from pepper_app.core.errors import DataError
from pepper_app.policy.adapters import is_lora, save_merged
from pepper_app.policy.ppo import PPOTrainer

CHECKPOINT_VERSION = 1
META_FILE = "checkpoint.json"
STATE_FILE = "trainer.pt"
POLICY_DIR = "policy"
ADAPTER_DIR = "adapter"


@dataclass(frozen=True)
class Checkpoint:
    """A `policy train` checkpoint directory: its metadata, trainer state and policy."""

    path: Path
    meta: dict[str, Any]
    state: dict[str, Any]

    @property
    def policy_dir(self) -> Path:
        return self.path / POLICY_DIR

    @property
    def adapter_dir(self) -> Path | None:
        """The LoRA adapters of a LoRA run (None for a policy trained whole)."""
        return self.path / ADAPTER_DIR if self.meta.get("adapter") == "lora" else None

    @property
    def step(self) -> int:
        return int(self.meta["step"])


def save_checkpoint(trainer: PPOTrainer, path: Path, meta: dict[str, Any]) -> None:
    """Write `trainer`'s full state into `path`, leaving the directory's other files alone.

    Each part is replaced whole (`pepper_app.core.atomic`): a LoRA policy's
    adapters, the policy directory, then the trainer state, then the metadata
    last; a kill between two parts leaves a state and metadata whose steps
    disagree, which `read_checkpoint` refuses as an interrupted save instead of
    loading a mix. The metadata's "adapter" says which kind was saved.
    """
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    lora = is_lora(trainer.model)
    if lora:
        with atomic_dir(path / ADAPTER_DIR, keep=False) as adapter_tmp:
            trainer.model.save_pretrained(adapter_tmp)
    with atomic_dir(path / POLICY_DIR, keep=False) as policy_tmp:
        if lora:
            save_merged(trainer.model, trainer.tokenizer, policy_tmp)
        else:
            trainer.model.save_pretrained(policy_tmp)
            trainer.tokenizer.save_pretrained(policy_tmp)
    with atomic_path(path / STATE_FILE) as tmp:
        torch.save(trainer.state_dict(), tmp)
    full_meta = {
        **meta,
        "version": CHECKPOINT_VERSION,
        "step": trainer.global_step,
        "config": trainer.config.to_dict(),
        "adapter": "lora" if lora else "full",
    }
    write_text(path / META_FILE, json.dumps(full_meta, indent=1, sort_keys=True))


def read_checkpoint(path: Path) -> Checkpoint:
    """Read a checkpoint; DataError names the directory and what is missing or wrong.

    Raises:
        DataError: no metadata, metadata that is not UTF-8 JSON (or nests too deep),
            another version, no policy directory, a LoRA run without its adapter
            directory, a trainer state that does not
            load (truncated, bit-flipped: any of torch's unpickling failures) or is
            not a dictionary, or a state and metadata at different steps.
    """
    path = Path(path)
    recover_dir(path / POLICY_DIR)
    meta_file = path / META_FILE
    if not meta_file.is_file():
        raise DataError(f"{path}: not a PPO checkpoint (no {META_FILE}); expected a --out DIR")
    try:
        meta = json.loads(meta_file.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        # ValueError: not UTF-8, not JSON, or an int past the digit limit.
        reason = "nested too deep" if isinstance(exc, RecursionError) else str(exc)
        raise DataError(
            f"{meta_file}: unreadable checkpoint metadata ({reason}); expected the UTF-8 "
            "JSON object `policy train` writes"
        ) from exc
    version = meta.get("version") if isinstance(meta, dict) else None
    if version != CHECKPOINT_VERSION:
        raise DataError(
            f"{meta_file}: checkpoint version {version!r} is not supported; "
            f"expected {CHECKPOINT_VERSION}"
        )
    if not (path / POLICY_DIR).is_dir():
        raise DataError(f"{path}: checkpoint has no {POLICY_DIR}/ model directory")
    recover_dir(path / ADAPTER_DIR)
    if meta.get("adapter") == "lora" and not (path / ADAPTER_DIR / "adapter_config.json").is_file():
        raise DataError(
            f"{path}: a LoRA checkpoint without its {ADAPTER_DIR}/ directory "
            "(adapter_config.json); expected the adapters `policy train` saves"
        )
    try:
        state = torch.load(path / STATE_FILE, weights_only=True)
    except Exception as exc:  # a damaged file fails in any of torch's and pickle's ways
        raise DataError(
            f"{path / STATE_FILE}: unreadable trainer state ({type(exc).__name__}: {exc})"
        ) from exc
    if not isinstance(state, dict):
        raise DataError(
            f"{path / STATE_FILE}: trainer state is a {type(state).__name__}: expected the "
            "dictionary `policy train` saves"
        )
    step = state.get("global_step", -1)
    if isinstance(step, bool) or not isinstance(step, int) or step != meta.get("step"):
        raise DataError(
            f"{path}: trainer state is at step {state.get('global_step')} but the metadata "
            f"says {meta.get('step')} (an interrupted save?); expected them to agree"
        )
    return Checkpoint(path=path, meta=meta, state=state)


def restore(trainer: PPOTrainer, checkpoint: Checkpoint) -> None:
    """Load the value head, optimiser, KL and RNG state into a trainer built on its policy."""
    trainer.load_state_dict(checkpoint.state)


def model_lm_dir(model: Path) -> str | None:
    """The language model directory of `model`: a `policy train` output or a model directory.

    Returns:
        The policy directory inside a training output (it has checkpoint.json), the
        directory itself where it holds a model (config.json), else None.
    """
    if (model / "checkpoint.json").is_file():
        return str(model / POLICY_DIR)
    if (model / "config.json").is_file():
        return str(model)
    return None
