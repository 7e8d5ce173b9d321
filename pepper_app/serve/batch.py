"""Batching concurrent respond requests: the candidates of all of them in one decode.

A respond request waits up to `max_wait_ms` for others (at most `max_batch`);
those whose users sample from the shared base GPT model (users who have not
learnt yet, or every user when `personalise` is off) are decoded together by
`GptPolicy.draw_batch`, each request's rows drawn with a generator seeded from
the request (`pepper_app.serve.policy.request_seed`). A request stops drawing
once all its rows have ended, exactly as it would alone, so its generator ends
in the same state and the candidates are the ones it would sample unbatched (up
to float rounding between batch shapes, which moves a draw only on a tie).
Ranking and the rest of the turn then run per request, in
`GptPolicy.respond(ctx, draw)`.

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
from collections.abc import Callable
from concurrent.futures import Future
from functools import partial
from typing import Any, TypeGuard

from pepper_app.core.dialogue import PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.gpt import GptPolicy
from pepper_app.serve.policy import PolicyService, UserEntry, request_seed

log = logging.getLogger(__name__)

_Item = tuple[PolicyContext, "Future[PolicyResponse]"]


def fusable(policy: Policy, shared: Any) -> TypeGuard[GptPolicy]:
    """Whether `policy` is a GPT policy generating with the shared base model."""
    return shared is not None and isinstance(policy, GptPolicy) and policy.samples_from(shared)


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
            shared: list[tuple[GptPolicy, PolicyContext, Future[PolicyResponse]]] = []
            alone: list[_Item] = []
            for ctx, future in batch:
                policy = entries[ctx.user_id].policy
                if fusable(policy, service.shared_model):
                    shared.append((policy, ctx, future))
                else:
                    alone.append((ctx, future))
            if len(shared) == 1:  # nothing to share the call with: the unbatched path
                alone, shared = [(c, f) for _, c, f in shared] + alone, []
            if shared:
                draws = GptPolicy.draw_batch(
                    [
                        (p, c, request_seed(service.seed, c.user_id, c.turn_index))
                        for p, c, _ in shared
                    ]
                )
                for (gpt, ctx, future), draw in zip(shared, draws, strict=True):
                    entries[ctx.user_id].requests += 1
                    self._settle(future, partial(gpt.respond, ctx, draw))
            for ctx, future in alone:
                entry = entries[ctx.user_id]
                entry.requests += 1
                entry.policy.reseed(request_seed(service.seed, ctx.user_id, ctx.turn_index))
                self._settle(future, partial(entry.policy.respond, ctx))
        finally:
            for lock in reversed(locks):
                lock.release()
        with self._lock:
            self.batches += 1
            self.batched_requests += len(batch)
            self.largest_batch = max(self.largest_batch, len(batch))

    @staticmethod
    def _settle(future: Future[PolicyResponse], call: Callable[[], PolicyResponse]) -> None:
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
