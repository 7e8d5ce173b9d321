"""The one token-by-token decoding loop: the live policy, PPO's rollouts and the server's batches.

`sample_tokens` decodes rows of left-padded prompts together on any causal LM
that maps input ids (with an attention mask and position ids) to logits and,
when asked, a KV cache (`.cache`, or `.past_key_values` in older transformers):
each prompt is run once and its cache copied to its `rows_per_prompt` rows.
Every step turns the last logits into a distribution as `process_logits` does
(temperature, the pad token masked, top-k, top-p) and draws one token per row.
A row ends at its first stop token and gets pad from then on; drawing stops
when every row has ended or after `max_new_tokens`.

Randomness is per group of rows: one `torch.Generator` shared by all rows, or one
per prompt. A prompt's generator draws only while one of its rows is still going,
so its state after the call, and its rows, are those it would give decoded alone
(up to float rounding between batch shapes, which moves a draw only on a tie).
Draws are taken on the CPU (`torch.multinomial` with a CPU generator), so a
seed gives the same tokens on every device that computes the same logits.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import torch

from pepper_app.core.tables import check_range

# The logit a masked token gets: finite, so log-probabilities and entropies stay finite.
MASKED_LOGIT = -1e9


class CausalLM(Protocol):
    """A causal LM as the loop calls it (a Hugging Face one, for example).

    `model(input_ids=..., attention_mask=..., position_ids=..., use_cache=...,
    [cache=...], [logits_to_keep=...])` returns an output whose `logits` are
    (rows, positions, vocab) and whose `cache` (or `past_key_values`) is the KV cache.
    """

    def __call__(self, **kwargs: Any) -> Any: ...


@dataclass(frozen=True, eq=False)
class Decoding:
    """How tokens are drawn and when a row ends.

    Args:
        pad_id: the padding token: never drawn, and what an ended row gets.
        stops: a bool table over the vocabulary, True for the tokens that end a row.
        max_new_tokens: the most tokens a row draws.
        temperature: logits are divided by it before anything else.
        top_k: keep the k most likely tokens (0: all of them).
        top_p: keep the most likely tokens whose mass reaches top_p (1.0: all of them).
        pad_ended: an ended row gets pad (False: it keeps drawing while its group
            does, for a caller that masks what follows the stop and must never see
            pad there, as PPO's rollouts).

    Raises:
        ConfigError: a setting out of range.
    """

    pad_id: int
    stops: torch.Tensor
    max_new_tokens: int
    temperature: float = 1.0
    top_k: int = 0
    top_p: float = 1.0
    pad_ended: bool = True

    def __post_init__(self) -> None:
        where = "Decoding"
        check_range(where, "max_new_tokens", self.max_new_tokens, 1, 1_000_000)
        check_range(where, "temperature", self.temperature, 1e-3, 100.0)
        check_range(where, "top_k", self.top_k, 0, None)
        check_range(where, "top_p", self.top_p, 1e-6, 1.0)
        check_range(where, "pad_id", self.pad_id, 0, None)


@dataclass(frozen=True, eq=False)
class Step:
    """One decoding step, as an `on_step` hook sees it.

    `output` is the model output whose last logits gave this step's draw (on the
    first step, with rows_per_prompt > 1, it has one row per prompt); `logits`
    are those logits after `process_logits`, on the model's device; `token` is
    (rows, 1) on that device, pad (when `pad_ended`) for a row that ended before.
    """

    index: int
    output: Any
    logits: torch.Tensor
    token: torch.Tensor


StepHook = Callable[[Step], None]


@dataclass(frozen=True, eq=False)
class Decoded:
    """What `sample_tokens` drew.

    `tokens` is (rows, steps) on the CPU: each row's draws, its stop token
    included, then pad (or, without `pad_ended`, its later draws); `lengths`
    (rows,) counts each row's tokens before its stop token (all of them when it
    never stopped). Rows are in prompt order, `rows_per_prompt` per prompt.
    """

    tokens: torch.Tensor
    lengths: torch.Tensor
    stopped: torch.Tensor
    rows_per_prompt: int

    def rows(self) -> list[list[int]]:
        """Each row's tokens before its stop token (which is dropped)."""
        return [
            row[:length]
            for row, length in zip(self.tokens.tolist(), self.lengths.tolist(), strict=True)
        ]

    def groups(self) -> list[list[list[int]]]:
        """`rows()` grouped by prompt: one list of `rows_per_prompt` rows per prompt."""
        rows, n = self.rows(), self.rows_per_prompt
        return [rows[i : i + n] for i in range(0, len(rows), n)]


def left_pad(prompts: Sequence[Sequence[int]], pad_id: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(ids, attention mask), both (len(prompts), longest) long tensors, prompts at the right.

    Raises:
        ValueError: no prompts, or an empty one.
    """
    if not prompts:
        raise ValueError("sampling: no prompts; expected at least one")
    if any(len(p) == 0 for p in prompts):
        raise ValueError("sampling: an empty prompt; expected at least one token per prompt")
    width = max(len(p) for p in prompts)
    ids = torch.full((len(prompts), width), pad_id, dtype=torch.long)
    mask = torch.zeros((len(prompts), width), dtype=torch.long)
    for i, prompt in enumerate(prompts):
        ids[i, width - len(prompt) :] = torch.tensor(list(prompt), dtype=torch.long)
        mask[i, width - len(prompt) :] = 1
    return ids, mask


def positions_of(mask: torch.Tensor) -> torch.Tensor:
    """Position ids for a left-padded attention mask (pad positions get 0)."""
    return (mask.cumsum(dim=-1) - 1).clamp(min=0)


def process_logits(logits: torch.Tensor, decoding: Decoding) -> torch.Tensor:
    """Logits (..., vocab) as drawn from: float, / temperature, pad masked, top-k, top-p.

    A new tensor; the input is not changed. With the defaults (temperature 1, no
    top-k, no top-p) it is the full distribution with pad masked, which is what
    keeps PPO's KL estimate honest.
    """
    x = logits.float() / decoding.temperature
    x[..., decoding.pad_id] = MASKED_LOGIT
    vocab = x.shape[-1]
    if 0 < decoding.top_k < vocab:
        kth = torch.topk(x, decoding.top_k, dim=-1).values[..., -1:]
        x = x.masked_fill(x < kth, MASKED_LOGIT)
    if decoding.top_p < 1.0:
        ordered, order = torch.sort(x, dim=-1, descending=True)
        probs = torch.softmax(ordered, dim=-1)
        before = probs.cumsum(dim=-1) - probs  # the mass of the more likely tokens
        drop = torch.zeros_like(x, dtype=torch.bool).scatter(-1, order, before >= decoding.top_p)
        x = x.masked_fill(drop, MASKED_LOGIT)
    return x


def _groups(
    generators: torch.Generator | Sequence[torch.Generator], prompts: int, n: int
) -> list[tuple[int, int, torch.Generator]]:
    """(first row, end row, generator) of each group of rows that draws together."""
    if isinstance(generators, torch.Generator):
        return [(0, prompts * n, generators)]
    if len(generators) != prompts:
        raise ValueError(
            f"sampling: {len(generators)} generators for {prompts} prompts; "
            "expected one generator, or one per prompt"
        )
    return [(i * n, (i + 1) * n, g) for i, g in enumerate(generators)]


def _cache_of(output: Any) -> tuple[str, Any]:
    """(the keyword the model takes its cache back under, the cache or None)."""
    for name in ("cache", "past_key_values"):
        cache = getattr(output, name, None)
        if cache is not None:
            return name, cache
    return "cache", None


@torch.no_grad()
def sample_tokens(
    model: CausalLM,
    prompts: Sequence[Sequence[int]],
    decoding: Decoding,
    generators: torch.Generator | Sequence[torch.Generator],
    *,
    rows_per_prompt: int = 1,
    device: torch.device | str | None = None,
    on_step: StepHook | None = None,
    model_kwargs: Mapping[str, Any] | None = None,
) -> Decoded:
    """Draw `rows_per_prompt` continuations of each prompt, all rows decoded together.

    Args:
        model: a causal LM (`CausalLM`); a model that returns no cache (or one that
            cannot be copied to several rows) is run on the whole sequence each step.
        prompts: token ids, left-padded here with `decoding.pad_id`.
        decoding: how to draw and when a row ends.
        generators: one generator for all rows (drawn in one call per step), or one
            per prompt (each drawing for its prompt's rows until they all ended).
        rows_per_prompt: continuations per prompt (>= 1).
        device: where the model runs (default: where its first parameter is, else CPU).
        on_step: called after each step's draw (PPO reads log-probs and values there).
        model_kwargs: extra keywords for every model call (e.g. output_hidden_states).

    Raises:
        ValueError: no prompts, an empty prompt, rows_per_prompt < 1, or a number of
            generators that is neither one nor one per prompt.
    """
    n = rows_per_prompt
    if n < 1:
        raise ValueError(f"sampling: rows_per_prompt = {n}; expected >= 1")
    groups = _groups(generators, len(prompts), n)
    target = torch.device(device) if device is not None else _device_of(model)
    extra = dict(model_kwargs or {})
    pad = decoding.pad_id
    stops = decoding.stops.to(torch.bool).cpu()
    ids, mask = left_pad(prompts, pad)
    positions = positions_of(mask)
    out = model(
        input_ids=ids.to(target),
        attention_mask=mask.to(target),
        position_ids=positions.to(target),
        use_cache=True,
        logits_to_keep=1,
        **extra,
    )
    cache_key, cache = _cache_of(out)
    logits = out.logits[:, -1]
    if n > 1:
        if cache is not None and hasattr(cache, "batch_repeat_interleave"):
            cache.batch_repeat_interleave(n)
        else:
            cache = None
        logits = logits.repeat_interleave(n, dim=0)
        ids = ids.repeat_interleave(n, dim=0)
        mask = mask.repeat_interleave(n, dim=0)
    position = positions[:, -1:].repeat_interleave(n, dim=0)
    count = len(prompts) * n
    tokens: list[torch.Tensor] = []
    stopped = torch.zeros(count, dtype=torch.bool)
    lengths = torch.full((count,), decoding.max_new_tokens, dtype=torch.long)
    active = [True] * len(groups)
    for step in range(decoding.max_new_tokens):
        processed = process_logits(logits, decoding)
        probs = torch.softmax(processed, dim=-1).cpu()
        token = torch.full((count, 1), pad, dtype=torch.long)
        for g, (first, end, generator) in enumerate(groups):
            if active[g]:
                token[first:end] = torch.multinomial(probs[first:end], 1, generator=generator)
        if decoding.pad_ended:
            token[stopped] = pad
        ending = stops[token.squeeze(1)] & ~stopped
        lengths[ending] = step
        stopped |= ending
        tokens.append(token)
        if on_step is not None:
            on_step(Step(index=step, output=out, logits=processed, token=token.to(target)))
        for g, (first, end, _) in enumerate(groups):
            if active[g] and bool(stopped[first:end].all()):
                active[g] = False
        if not any(active) or step == decoding.max_new_tokens - 1:
            break
        mask = torch.cat([mask, torch.ones((count, 1), dtype=torch.long)], dim=1)
        if cache is not None:
            position = position + 1
            out = model(
                input_ids=token.to(target),
                attention_mask=mask.to(target),
                position_ids=position.to(target),
                use_cache=True,
                **{cache_key: cache},
                **extra,
            )
            cache_key, cache = _cache_of(out)
        else:
            ids = torch.cat([ids, token], dim=1)
            out = model(
                input_ids=ids.to(target),
                attention_mask=mask.to(target),
                position_ids=positions_of(mask).to(target),
                use_cache=False,
                logits_to_keep=1,
                **extra,
            )
        logits = out.logits[:, -1]
    return Decoded(
        tokens=torch.cat(tokens, dim=1),
        lengths=lengths,
        stopped=stopped,
        rows_per_prompt=n,
    )


def _device_of(model: Any) -> torch.device:
    parameters = getattr(model, "parameters", None)
    if callable(parameters):
        for parameter in parameters():
            return torch.device(parameter.device)
    return torch.device("cpu")
