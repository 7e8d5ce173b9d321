"""Batching concurrent respond requests: the candidates of all of them in one generate call.

A respond request waits up to `max_wait_ms` for others (at most `max_batch`);
those whose users sample from the shared base GPT model (users who have not
learnt yet, or every user when `personalise` is off) are left-padded into one
batch and decoded together, each request's rows drawn with the request's own
generator (`pepper_app.serve.policy.request_seed`). A request stops drawing once
all its rows have ended, exactly as it would alone, so its generator ends in
the same state and the candidates are the ones it would sample unbatched (up to
float rounding between batch shapes, which moves a draw only on a tie). Ranking
and the rest of `GptPolicy.respond` then run per request.

Requests that cannot share the model (a user with their own adapter, the rule
policy) skip the queue and run at once on the calling worker.

Thread-safety: `submit` is called from the server's workers; one batcher thread
forms and runs batches, holding the locks of the batch's users (taken in sorted
order) while it samples.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Future
from typing import Any

import torch

from pepper_app.dialogue import PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.prompting import truncate_response
from pepper_app.serve.policy import PolicyService, UserEntry, request_seed, reseed

log = logging.getLogger(__name__)

_Item = tuple[PolicyContext, "Future[PolicyResponse]"]


def _gpt(policy: Policy) -> Any:
    """A fusable policy seen as the GptPolicy it is (its sampling internals are used here)."""
    return policy


def fusable(policy: Any, shared: Any) -> bool:
    """Whether `policy` is a GPT policy generating with the shared base model."""
    return (
        shared is not None
        and hasattr(policy, "sample_ids")
        and policy.lm.model is shared
        and getattr(policy, "_learner", None) is None
    )


@torch.no_grad()
def sample_many(
    policy: Any, prompts: Sequence[Sequence[int]], n: int, generators: Sequence[torch.Generator]
) -> list[list[str]]:
    """`n` responses to each prompt, all rows decoded in one batch on `policy`'s model.

    Mirrors `GptPolicy.sample_ids` row for row: pad masked, rows ending at a stop
    token, a prompt's rows drawn from its own generator until they all ended.
    """
    model = policy.lm.model
    device = policy.lm.device
    pad = policy._pad_id
    stops = policy._stops
    count = len(prompts)
    width = max(len(p) for p in prompts)
    ids = torch.full((count, width), pad, dtype=torch.long)
    mask = torch.zeros((count, width), dtype=torch.long)
    for i, prompt in enumerate(prompts):
        ids[i, width - len(prompt) :] = torch.tensor(list(prompt), dtype=torch.long)
        mask[i, width - len(prompt) :] = 1
    positions = (mask.cumsum(-1) - 1).clamp(min=0)
    out = model(
        input_ids=ids.to(device),
        attention_mask=mask.to(device),
        position_ids=positions.to(device),
        use_cache=True,
        logits_to_keep=1,
    )
    cache = out.cache
    if n > 1:
        cache.batch_repeat_interleave(n)
    logits = out.logits[:, -1].float().cpu().repeat_interleave(n, dim=0)
    mask = mask.repeat_interleave(n, dim=0)
    position = positions[:, -1:].repeat_interleave(n, dim=0)
    rows: list[list[int]] = [[] for _ in range(count * n)]
    ended = torch.zeros(count * n, dtype=torch.bool)
    active = [True] * count
    for step in range(policy.max_new_tokens):
        logits[:, pad] = float("-inf")
        probs = torch.softmax(logits, dim=-1)
        token = torch.full((count * n, 1), pad, dtype=torch.long)
        for i in range(count):
            if not active[i]:
                continue
            rows_i = slice(i * n, (i + 1) * n)
            token[rows_i] = torch.multinomial(probs[rows_i], 1, generator=generators[i])
            for r in range(i * n, (i + 1) * n):
                rows[r].append(int(token[r, 0]))
            ended[rows_i] |= stops[token[rows_i].squeeze(1)]
            if bool(ended[rows_i].all()):
                active[i] = False
        if not any(active) or step == policy.max_new_tokens - 1:
            break
        mask = torch.cat([mask, torch.ones((count * n, 1), dtype=torch.long)], dim=1)
        position = position + 1
        out = model(
            input_ids=token.to(device),
            attention_mask=mask.to(device),
            position_ids=position.to(device),
            cache=cache,
            use_cache=True,
        )
        cache = out.cache
        logits = out.logits[:, -1].float().cpu()
    texts: list[list[str]] = []
    for i in range(count):
        group = []
        for row in rows[i * n : (i + 1) * n]:
            kept: list[int] = []
            for token_id in row:
                if stops[token_id]:
                    break
                kept.append(token_id)
            group.append(
                truncate_response(policy.lm.tokenizer.decode(kept, skip_special_tokens=True))
            )
        texts.append(group)
    return texts


def respond_with(policy: Any, ctx: PolicyContext, sampled: list[str]) -> PolicyResponse:
    """`policy.respond(ctx)` with its first draw of candidates already made (`sampled`).

    The instance's `sample` is shadowed for that one call (a retry after an
    all-empty draw samples as usual), so ranking, safety of alternatives and the
    rest stay exactly `GptPolicy.respond`'s. Called under the user's lock.
    """
    draws = [sampled]
    real = policy.sample

    def first_then_real(prompt_ids: Sequence[int], n: int) -> list[str]:
        return draws.pop() if draws else real(prompt_ids, n)

    policy.sample = first_then_real
    try:
        response: PolicyResponse = policy.respond(ctx)
    finally:
        del policy.sample
    return response


class Batcher:
    """Forms batches of respond requests for a `PolicyService`."""

    def __init__(self, service: PolicyService, *, max_batch: int, max_wait_ms: float) -> None:
        self.service = service
        self.max_batch = max_batch
        self.max_wait_s = max_wait_ms / 1000.0
        self._queue: queue.SimpleQueue[_Item | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self.batches = 0
        self.batched_requests = 0
        self.largest_batch = 0
        self._thread = threading.Thread(target=self._loop, name="policy-batcher", daemon=True)
        self._thread.start()

    def submit(self, ctx: PolicyContext) -> Future[PolicyResponse]:
        """The future reply to `ctx`: queued when it can share the model, else run now."""
        future: Future[PolicyResponse] = Future()
        entry = self.service.users.get(ctx.user_id)
        if not fusable(entry.policy, self.service.shared_model):
            try:
                future.set_result(self.service.respond_one(ctx))
            except Exception as exc:
                future.set_exception(exc)
            return future
        self._queue.put((ctx, future))
        return future

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            batch = [item]
            deadline = time.monotonic() + self.max_wait_s
            closing = False
            while len(batch) < self.max_batch:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                try:
                    more = self._queue.get(timeout=remaining)
                except queue.Empty:
                    break
                if more is None:
                    closing = True
                    break
                batch.append(more)
            try:
                self._run(batch)
            except Exception as exc:
                log.exception("a respond batch failed")
                for _, future in batch:
                    if not future.done():
                        future.set_exception(exc)
            if closing:
                return

    def _run(self, batch: list[_Item]) -> None:
        service = self.service
        entries: dict[str, UserEntry] = {}
        for ctx, _ in batch:
            entries.setdefault(ctx.user_id, service.users.get(ctx.user_id))
        locks = [entries[u].lock for u in sorted(entries)]
        for lock in locks:
            lock.acquire()
        try:
            shared: list[_Item] = []
            alone: list[_Item] = []
            for ctx, future in batch:
                policy = entries[ctx.user_id].policy
                (shared if fusable(policy, service.shared_model) else alone).append((ctx, future))
            if len(shared) == 1:  # nothing to share the call with: the unbatched path
                alone, shared = shared + alone, []
            generators = [
                torch.Generator().manual_seed(request_seed(service.seed, c.user_id, c.turn_index))
                for c, _ in shared
            ]
            sampled: list[list[str]] = []
            if shared:
                model_owner: Any = entries[shared[0][0].user_id].policy
                prompts = [_gpt(entries[c.user_id].policy).prompt_ids(c)[1] for c, _ in shared]
                sampled = sample_many(model_owner, prompts, model_owner.candidates, generators)
            for (ctx, future), texts, generator in zip(shared, sampled, generators, strict=True):
                gpt = _gpt(entries[ctx.user_id].policy)
                gpt._generator = generator
                entries[ctx.user_id].requests += 1
                self._settle(future, lambda p=gpt, c=ctx, t=texts: respond_with(p, c, t))
            for ctx, future in alone:
                entry = entries[ctx.user_id]
                entry.requests += 1
                reseed(entry.policy, request_seed(service.seed, ctx.user_id, ctx.turn_index))
                self._settle(future, lambda p=entry.policy, c=ctx: p.respond(c))
        finally:
            for lock in reversed(locks):
                lock.release()
        with self._lock:
            self.batches += 1
            self.batched_requests += len(batch)
            self.largest_batch = max(self.largest_batch, len(batch))

    @staticmethod
    def _settle(future: Future[PolicyResponse], call: Any) -> None:
        try:
            future.set_result(call())
        except Exception as exc:
            future.set_exception(exc)

    def stats(self) -> dict[str, Any]:
        with self._lock:
            mean = self.batched_requests / self.batches if self.batches else 0.0
            return {
                "batches": self.batches,
                "batched_requests": self.batched_requests,
                "mean_batch": round(mean, 3),
                "largest_batch": self.largest_batch,
            }

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join(timeout=5.0)
