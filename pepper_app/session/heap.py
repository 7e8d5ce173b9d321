"""Free a finished session's memory and hand the C heap's freed pages back to the system.

One process running conversation after conversation (`run --sessions`, the soak
benchmark) allocates and frees hundreds of MiB per session outside Python's
own allocator: LM sampling and KV caches, PPO updates, the affect models'
activations, most of them on the policy worker thread and so in a glibc arena
of their own. glibc returns an arena's freed memory to the system only from the
top of its heap, and a few allocations made mid-session outlive it (a user's
optimiser moments restored on the worker thread, the learner built on first
use, say), so the heap cannot shrink below them: the pages freed underneath stay
resident, and which pages are pinned moves from session to session, so the
resident size climbs for the first sessions and then swings by tens of MiB from
one session to the next, although the memory in use stays flat.
`malloc_trim(0)` walks every arena and gives back every whole free page,
wherever it lies; between sessions (the robot waiting for the next person) it
costs milliseconds and nothing is lost, as glibc maps pages again on demand.

A session also ends as a few thousand objects in reference cycles (the
simulated world and its utterances, the tree's blackboard clients, the
session's affect estimator with the torch parameters of its fusion networks).
They lived the whole session, so they sit in the oldest garbage-collector
generation, which Python
collects only once the objects that reached it since the last full collection
number a quarter of all long-lived ones: in a process holding the models that is
dozens of sessions away. `release_session_memory` collects them first, then
trims, so their pages go back too.

Where the C library has no `malloc_trim` (musl, macOS) only the collection runs.
"""

from __future__ import annotations

import ctypes
import functools
import gc
from collections.abc import Callable


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    try:
        libc = ctypes.CDLL(None)
    except OSError:
        return None
    trim = getattr(libc, "malloc_trim", None)
    if trim is None:
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    fn: Callable[[int], int] = trim
    return fn


def release_free_heap() -> bool:
    """Return the C heap's whole free pages to the system, in every arena.

    Thread-safe (glibc locks each arena while trimming it); meant for moments
    when nothing latency-bound runs, such as between two sessions.

    Returns:
        Whether any memory was released; False where the C library has no
        `malloc_trim`.
    """
    trim = _malloc_trim()
    return bool(trim(0)) if trim is not None else False


def release_session_memory() -> bool:
    """A full garbage collection, then `release_free_heap`: call it between sessions.

    Takes as long as a full collection of the process (a fraction of a second with
    the models loaded); call it on the thread that ran the session, once that
    session is closed.

    Returns:
        What `release_free_heap` returned.
    """
    gc.collect()
    return release_free_heap()
