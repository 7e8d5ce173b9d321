"""Log-probabilities of given tokens from a causal LM's last hidden states, in chunks.

A pretrained base's vocabulary is large (gemma-3-270m: 262,144 tokens), so the
logits of a PPO batch, (batch, response tokens, vocab) in float32, would take
gigabytes, and log_softmax, its exponent and their gradients as much again
each. PPO needs only the log-probability of each sampled token (and, as a
statistic, the entropy), so `token_logprobs` runs the LM head over a few
positions at a time (`CHUNK_ELEMENTS` logits per chunk) and keeps one value per
position. Under autograd each chunk is checkpointed: its logits are recomputed
in the backward pass instead of being kept, so the peak is one chunk's logits
whatever the batch. The result equals the full computation (same operations
per position) up to float summation order.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint

from pepper_app.core.errors import ConfigError

CHUNK_ELEMENTS = 1 << 24
"""Logits computed at once (rows x vocabulary): 64 MB of float32."""

LogitTransform = Callable[[torch.Tensor], torch.Tensor]


def output_head(model: Any) -> tuple[nn.Module, float | None]:
    """(the LM head, the final logit soft-cap or None) of a causal LM, as its forward uses them.

    Gemma 2 and 3 configs may set `final_logit_softcapping` (logits = c * tanh(x / c)).

    Raises:
        ConfigError: the model exposes no output embeddings.
    """
    head = model.get_output_embeddings()
    if not isinstance(head, nn.Module):
        raise ConfigError(
            "token_logprobs", "model", type(model).__name__, "a causal LM with an LM head"
        )
    cap = getattr(model.config, "final_logit_softcapping", None)
    return head, None if cap is None else float(cap)


def _chunk(
    head: nn.Module,
    cap: float | None,
    transform: LogitTransform,
    with_entropy: bool,
    hidden: torch.Tensor,
    tokens: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    logits = head(hidden)
    if cap is not None:
        logits = torch.tanh(logits / cap) * cap
    x = transform(logits)
    lse = torch.logsumexp(x, dim=-1)
    logp = x.gather(-1, tokens.unsqueeze(-1)).squeeze(-1) - lse
    if not with_entropy:
        return logp, None
    with torch.no_grad():
        entropy = lse - (torch.softmax(x, dim=-1) * x).sum(dim=-1)
    return logp, entropy


def token_logprobs(
    model: Any,
    hidden: torch.Tensor,
    tokens: torch.Tensor,
    transform: LogitTransform,
    *,
    entropy: bool = False,
    chunk_elements: int = CHUNK_ELEMENTS,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Each token's log-probability (and the entropy) from the last hidden states.

    Args:
        model: the causal LM whose head (`output_head`) maps `hidden` to logits.
        hidden: (batch, positions, hidden size), the final (normed) hidden states
            whose next token is `tokens`.
        tokens: (batch, positions) token ids.
        transform: turns raw logits (chunk, vocab) into the logits sampled from
            (temperature, masked tokens), a new tensor.
        entropy: also return each position's entropy (a statistic: no gradient).
        chunk_elements: at most this many logits at once (rows x vocabulary).

    Returns:
        (log-probabilities, entropies or None), each (batch, positions), float32.
    """
    head, cap = output_head(model)
    batch, positions = tokens.shape
    flat_hidden = hidden.reshape(batch * positions, hidden.shape[-1])
    flat_tokens = tokens.reshape(-1)
    vocab = int(head.weight.shape[0]) if isinstance(head.weight, torch.Tensor) else 1
    rows = max(1, chunk_elements // max(vocab, 1))
    grad = torch.is_grad_enabled() and (
        flat_hidden.requires_grad or any(p.requires_grad for p in head.parameters())
    )
    logps: list[torch.Tensor] = []
    entropies: list[torch.Tensor] = []
    for start in range(0, flat_hidden.shape[0], rows):
        h, t = flat_hidden[start : start + rows], flat_tokens[start : start + rows]
        args = (head, cap, transform, entropy, h, t)
        logp, ent = checkpoint(_chunk, *args, use_reentrant=False) if grad else _chunk(*args)
        logps.append(logp)
        if ent is not None:
            entropies.append(ent)
    if not logps:
        empty = torch.zeros((batch, positions), device=hidden.device)
        return empty, empty if entropy else None
    shape = (batch, positions)
    return torch.cat(logps).reshape(shape), (
        torch.cat(entropies).reshape(shape) if entropy else None
    )
