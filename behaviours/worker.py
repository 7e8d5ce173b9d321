"""One background thread for every policy call (respond, learn, load), in order.

A language model may be slow and is rarely thread-safe, so its calls run one at
a time, off the tick thread: the tree keeps ticking (and its guards keep
checking) while the policy thinks. A call the tree stopped waiting for still
finishes, so the next call queues behind it; `busy` tells a leaf so.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor, wait
from typing import TypeVar

T = TypeVar("T")


class PolicyWorker:
    """Runs policy calls one at a time, in order, on one background thread.

    `submit` may be called from any thread; `close` cancels what is still queued.
    """

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="policy")
        self._last: Future[object] | None = None

    def submit(self, fn: Callable[..., T], *args: object) -> Future[T]:
        """Queue `fn(*args)` behind the earlier calls; its future (errors land in it)."""
        future = self._pool.submit(fn, *args)
        self._last = future  # type: ignore[assignment]
        return future

    @property
    def busy(self) -> bool:
        """Whether an earlier call is still running or queued."""
        return self._last is not None and not self._last.done()

    def close(self, wait: bool = True) -> None:
        self._pool.shutdown(wait=wait, cancel_futures=True)


def wait_briefly(future: Future[T], seconds: float) -> bool:
    """Block up to `seconds` for `future`; whether it is done.

    A slice of one tick keeps the tree responsive while not spinning on a fast
    virtual clock, where ticks follow each other without real pauses.
    """
    if not future.done():
        wait([future], timeout=seconds)
    return future.done()
