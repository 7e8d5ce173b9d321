"""Online personalisation: one PPO step per user reaction, one adapter per user.

A single (query, response, score) triple cannot be whitened, so the learner keeps
a small replay buffer of the user's recent turns and updates only once it holds
at least `MIN_SAMPLES`; every update replays the whole buffer. The policy model
the caller generates with is `learner.model`: for a tiny model it is the model
itself, of which the top `top_blocks` transformer block(s) and the final norm learn
(the user's adapter is those weights); above `lora_above_params` (a pretrained
base such as gemma-3-270m) it is a peft LoRA wrapper
(`pepper_app.policy.adapters`), so a user's adapter is the LoRA matrices, not a
model copy, and the KL reference is the same base with the adapters switched
off: pass `ref_model=None` and no second copy of the base is held.
Training only the top block of the embedded model made its update much shorter
for the same two epochs (CHANGELOG.md has the figures).

How the live policy uses this is `pepper_app.policy.gpt`'s business: under the
CTranslate2 engine every user shares the unadapted base and the online step is
the preference ranking; a user with a saved adapter is sampled in torch from
`learner.model`. A user's tuned model can also be merged (`export_merged`) into
a model directory, which `pepper_app.policy.ct2_engine.local_ct2_dir` converts,
between sessions.

Per-user state (trainable weights, value head, Adam moments, beta, the buffer) is
saved to and restored from one directory per user id; `reset()` returns to the
untouched base for a user seen for the first time, so one user's updates never
leak into another's model.

Threads: not thread-safe; the caller serialises `step`, `save`, `load`, `reset`
and sampling from `model` (a LoRA reference pass switches the shared model's
adapters off while it runs).
"""

from __future__ import annotations

import copy
import json
import logging
import math
from collections import deque
from pathlib import Path
from typing import Any, Literal

import torch
from safetensors.torch import load_file, save_file
from torch import nn

from pepper_app.core.atomic import atomic_path, write_text
from pepper_app.core.dialogue import LearnStats
from pepper_app.core.errors import ConfigError, DataError
from pepper_app.policy.adapters import (
    LORA_ABOVE_PARAMS,
    AdapterDisabled,
    AdapterMode,
    resolve_mode,
    save_merged,
    wrap_lora,
)
from pepper_app.policy.lm import parameter_count
from pepper_app.policy.ppo import PPOConfig, PPOTrainer, Rollout

log = logging.getLogger(__name__)

MIN_SAMPLES = 8
ADAPTER_VERSION = 2
TOP_BLOCKS = 1
# Where causal LMs keep their block stack and final norm (GPT-2, Llama-style, GPT-NeoX).
_BLOCK_PATHS = ("transformer.h", "model.layers", "gpt_neox.layers", "model.decoder.layers")
_NORM_PATHS = ("transformer.ln_f", "model.norm", "gpt_neox.final_layer_norm")
WEIGHTS_FILE = "weights.safetensors"
STATE_FILE = "learner.pt"
META_FILE = "adapter.json"


def _submodule(model: nn.Module, paths: tuple[str, ...]) -> nn.Module | None:
    for path in paths:
        found: object = model
        for part in path.split("."):
            found = getattr(found, part, None)
        if isinstance(found, nn.Module):
            return found
    return None


def _train_top_blocks(model: nn.Module, top_blocks: int | None) -> nn.Module:
    """Let only the top `top_blocks` blocks and the final norm learn; returns `model`.

    All of it learns when `top_blocks` is None or the block stack is not found.
    """
    blocks = _submodule(model, _BLOCK_PATHS)
    if top_blocks is None or not isinstance(blocks, nn.ModuleList):
        return model.requires_grad_(True)
    model.requires_grad_(False)
    for block in list(blocks)[-top_blocks:]:
        block.requires_grad_(True)
    norm = _submodule(model, _NORM_PATHS)
    if norm is not None:
        norm.requires_grad_(True)
    return model


class OnlineLearner:
    """Replay-buffered PPO steps on one user's reactions.

    Args:
        policy_model: the base LM; it becomes (or is wrapped into) `model`.
        ref_model: the frozen reference in full mode (a copy of the base). In
            LoRA mode it is not used: the reference is `policy_model` with its
            adapters off, so pass None there to hold one copy of the base.
        tokenizer: the LM's tokenizer.
        config: the PPO settings (`PPOConfig.online()`).
        buffer_size: turns kept for replay (>= `MIN_SAMPLES`).
        adapter: 'full' (top blocks learn), 'lora', or 'auto' (LoRA above
            `lora_above_params` parameters).
        lora_above_params: the size above which 'auto' picks LoRA.
        top_blocks: in full mode, how many top blocks learn (None: all).

    Raises:
        ConfigError: a setting out of range, full mode without a `ref_model`, or a
            model type peft has no LoRA targets for.
    """

    def __init__(
        self,
        policy_model: nn.Module,
        ref_model: nn.Module | None,
        tokenizer: Any,
        *,
        config: PPOConfig,
        buffer_size: int = 16,
        adapter: AdapterMode = "auto",
        lora_above_params: int = LORA_ABOVE_PARAMS,
        top_blocks: int | None = TOP_BLOCKS,
    ) -> None:
        if buffer_size < MIN_SAMPLES:
            raise ConfigError(
                "OnlineLearner", "buffer_size", buffer_size, f"an integer >= {MIN_SAMPLES}"
            )
        if top_blocks is not None and top_blocks < 1:
            raise ConfigError("OnlineLearner", "top_blocks", top_blocks, "an integer >= 1 or None")
        mode = resolve_mode(adapter, parameter_count(policy_model), lora_above_params)
        self.mode: Literal["full", "lora"] = "lora" if mode == "lora" else "full"
        if self.mode == "lora":
            model: nn.Module = wrap_lora(policy_model)
            reference: nn.Module = AdapterDisabled(model)
        elif ref_model is None:
            raise ConfigError(
                "OnlineLearner", "ref_model", None, "a frozen copy of the base in full mode"
            )
        else:
            # The top blocks of the tiny model are the user's adapter (their gradients
            # are switched on: a copy of a frozen reference arrives with them off).
            model = _train_top_blocks(policy_model, top_blocks)
            reference = ref_model
        self.trainer = PPOTrainer(model, reference, tokenizer, config)
        self.buffer: deque[tuple[str, str, float]] = deque(maxlen=buffer_size)
        self._ref_cache: dict[tuple[str, str], torch.Tensor] = {}
        self._base = {name: p.detach().clone() for name, p in self._trainable().items()}

    @property
    def model(self) -> nn.Module:
        """The model to generate with (it carries the current user's updates)."""
        model: nn.Module = self.trainer.model
        return model

    def _trainable(self) -> dict[str, nn.Parameter]:
        return {n: p for n, p in self.trainer.model.named_parameters() if p.requires_grad}

    def step(self, query: str, response: str, score: float) -> LearnStats:
        """Remember the triple; run a PPO step on the buffer once it holds >= 8 samples."""
        if not response.strip() or not math.isfinite(score):
            log.warning("online step skipped: response %r, score %r", response, score)
            return LearnStats(updated=False, score=score, buffer_size=len(self.buffer))
        self.buffer.append((query, response, float(score)))
        if len(self.buffer) < MIN_SAMPLES:
            return LearnStats(updated=False, score=score, buffer_size=len(self.buffer))
        queries, responses, scores = (list(x) for x in zip(*self.buffer, strict=True))
        rollout = self.trainer.sampler.from_text(queries, responses, self.trainer.device)
        stats = self.trainer.update(rollout, scores, self._ref_logprobs(rollout))
        return LearnStats(
            updated=True,
            score=score,
            kl=stats["kl"],
            beta=stats["beta"],
            loss=stats["loss"],
            buffer_size=len(self.buffer),
        )

    def _ref_logprobs(self, rollout: Rollout) -> torch.Tensor:
        """The reference log-probs of the buffer, computing only the samples not seen yet.

        The reference model is frozen, so a sample's row is computed once (batch 1
        for the newest turn) instead of once per replay.
        """
        keys = list(zip(rollout.queries, rollout.responses, strict=True))
        new = [i for i, key in enumerate(keys) if key not in self._ref_cache]
        if new:
            fresh = self.trainer.ref_logprobs(rollout.select(torch.tensor(new)))
            lengths = rollout.response_mask[new].sum(dim=1).long().tolist()
            for row, i, n in zip(fresh, new, lengths, strict=True):
                self._ref_cache[keys[i]] = row[:n].clone()
        self._ref_cache = {key: self._ref_cache[key] for key in keys}
        out = torch.zeros_like(rollout.response_mask)
        for i, key in enumerate(keys):
            row = self._ref_cache[key]
            out[i, : row.shape[0]] = row
        return out

    def reset(self) -> None:
        """Back to the base model with an empty buffer (a user with no saved adapter)."""
        with torch.no_grad():
            for name, p in self._trainable().items():
                p.copy_(self._base[name])
        self.trainer.reset_learning_state()
        self.buffer.clear()

    def save(self, path: Path) -> None:
        """Write this user's adapter to directory `path`, each file replaced whole.

        Files are written with `pepper_app.core.atomic`; callers that need the three
        files to change as one write into an `atomic_dir`.
        """
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        weights = {n: p.detach().contiguous() for n, p in self._trainable().items()}
        with atomic_path(path / WEIGHTS_FILE) as tmp:
            save_file(weights, str(tmp))
        with atomic_path(path / STATE_FILE) as tmp:
            torch.save(self.trainer.state_dict(), tmp)
        meta = {
            "version": ADAPTER_VERSION,
            "mode": self.mode,
            "buffer": [list(t) for t in self.buffer],
        }
        write_text(path / META_FILE, json.dumps(meta))

    def export_merged(self, path: Path) -> Path:
        """Write this user's model, adapters merged, as a Hugging Face model directory.

        What a fast engine converts between sessions (`pepper_app.policy.ct2_engine`)
        so that the user's next session samples their tuned model without torch.

        Raises:
            ConfigError: the learner is in full mode (its model is the base itself:
                save it with `save_pretrained`).
        """
        if self.mode != "lora":
            raise ConfigError("OnlineLearner", "adapter", self.mode, "'lora' to export a merge")
        return save_merged(self.trainer.model, self.trainer.tokenizer, Path(path))

    def load(self, path: Path) -> None:
        """Restore a user's adapter saved by `save`; DataError if absent, damaged or incompatible.

        Everything is read and checked before anything changes: a refused
        adapter (truncated, bit-flipped, another model's, non-finite weights)
        leaves the learner as it was, so the caller can go on with the base
        model or stop with the error.
        """
        path = Path(path)
        missing = [f for f in (WEIGHTS_FILE, STATE_FILE, META_FILE) if not (path / f).is_file()]
        if missing:
            raise DataError(f"{path}: no saved user adapter (missing {', '.join(missing)})")
        try:
            meta = json.loads((path / META_FILE).read_text())
            weights = load_file(str(path / WEIGHTS_FILE))
            state = torch.load(path / STATE_FILE, weights_only=True)
        except Exception as exc:  # a damaged pickle fails in any of the unpickler's ways
            reason = f"{type(exc).__name__}: {exc}"
            raise DataError(f"{path}: unreadable user adapter ({reason})") from exc
        if not isinstance(meta, dict):
            raise DataError(f"{path}/{META_FILE}: expected a JSON object")
        if meta.get("version") != ADAPTER_VERSION or meta.get("mode") != self.mode:
            raise DataError(
                f"{path}: adapter version {meta.get('version')} mode {meta.get('mode')!r}; "
                f"expected version {ADAPTER_VERSION} mode {self.mode!r} (same base model)"
            )
        buffer = _buffer_from_meta(meta.get("buffer"), path / META_FILE)
        params = self._trainable()
        if set(weights) != set(params) or any(
            weights[n].shape != p.shape for n, p in params.items()
        ):
            raise DataError(f"{path}: adapter weights do not fit this model (another base LM?)")
        if not all(bool(torch.isfinite(w).all()) for w in weights.values()):
            raise DataError(f"{path}/{WEIGHTS_FILE}: non-finite adapter weights (damaged file)")
        before_params = {n: p.detach().clone() for n, p in params.items()}
        before_state = copy.deepcopy(self.trainer.state_dict())
        try:
            with torch.no_grad():
                for name, p in params.items():
                    p.copy_(weights[name].to(p.device, p.dtype))
            self.trainer.load_state_dict(state)
        except Exception as exc:  # any shape of a damaged state dict
            with torch.no_grad():
                for name, p in params.items():
                    p.copy_(before_params[name])
            self.trainer.load_state_dict(before_state)
            raise DataError(
                f"{path}/{STATE_FILE}: learner state does not fit ({type(exc).__name__}: {exc})"
            ) from exc
        self.buffer.clear()
        self.buffer.extend(buffer)


def _buffer_from_meta(value: Any, where: Path) -> list[tuple[str, str, float]]:
    """The saved replay buffer: a list of [query, response, finite score] triples."""
    if not isinstance(value, list):
        raise DataError(f"{where}: 'buffer' must be a list of [query, response, score]")
    out: list[tuple[str, str, float]] = []
    for k, item in enumerate(value):
        if (
            not isinstance(item, list)
            or len(item) != 3
            or not isinstance(item[0], str)
            or not isinstance(item[1], str)
            or isinstance(item[2], bool)
            or not isinstance(item[2], int | float)
            or not math.isfinite(item[2])
        ):
            raise DataError(f"{where}: buffer[{k}] must be [query, response, finite score]")
        out.append((item[0], item[1], float(item[2])))
    return out
