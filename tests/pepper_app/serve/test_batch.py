"""Batched respond: concurrent requests sampled in one generate call give the unbatched replies."""

from __future__ import annotations

import threading
from concurrent.futures import Future

import pytest

from pepper_app.core.dialogue import DialogueTurn, PolicyContext, PolicyResponse
from pepper_app.policy.config import PolicyConfig
from pepper_app.serve.batch import Batcher
from pepper_app.serve.policy import PolicyService, UserTable, gpt_factory
from tests.pepper_app.serve.conftest import REPO

TINY = str(REPO / "pepper_app" / "policy" / "models" / "tiny-gpt")
TEXTS = [
    "I just got back from Lisbon!",
    "my cat knocked over a plant",
    "work has been hard this week",
    "we watched a film about space",
    "I like to cook on Sundays",
    "not much, really",
]


def _contexts() -> list[PolicyContext]:
    out = []
    for i in range(12):
        history = tuple(DialogueTurn("user" if k % 2 else "robot", TEXTS[k]) for k in range(i % 3))
        out.append(
            PolicyContext(
                user_id=f"user{i % 5}",
                topic=["travel", "pets", "work"][i % 3],
                user_text=TEXTS[i % len(TEXTS)],
                history=history,
                turn_index=i,
            )
        )
    return out


@pytest.fixture(scope="module", params=[1, 3], ids=["1-candidate", "3-candidates"])
def service_parts(request: pytest.FixtureRequest) -> tuple[object, object]:
    import torch

    torch.set_num_threads(1)
    # A turn late past part of its deadline ranks with fewer terms (GptPolicy's
    # coherence budget); a long deadline keeps the replies a function of the request
    # alone, whatever the machine's load does to a batch's timing.
    config = PolicyConfig(
        kind="gpt",
        lm=TINY,
        candidates=request.param,
        personalise=False,
        device="cpu",
        deadline_ms=60_000.0,
    )
    return gpt_factory(config, seed=5)


def _service(parts: tuple[object, object], batched: bool) -> PolicyService:
    factory, shared = parts
    service = PolicyService(UserTable(factory, 16), seed=5, shared_model=shared)  # type: ignore[arg-type]
    if batched:
        service.batcher = Batcher(service, max_batch=8, max_wait_ms=200.0)
    return service


def test_batched_replies_equal_unbatched_ones(service_parts: tuple[object, object]) -> None:
    contexts = _contexts()
    alone = _service(service_parts, batched=False)
    expected = [alone.respond_one(c).text for c in contexts]
    # Asked again, in another order: a reply depends on its request only.
    assert [alone.respond_one(c).text for c in reversed(contexts)] == expected[::-1]
    batched = _service(service_parts, batched=True)
    assert batched.batcher is not None
    futures: list[Future[PolicyResponse]] = [None] * len(contexts)  # type: ignore[list-item]
    barrier = threading.Barrier(len(contexts))

    def submit(i: int) -> None:
        barrier.wait()
        futures[i] = batched.batcher.submit(contexts[i])  # type: ignore[union-attr]

    threads = [threading.Thread(target=submit, args=(i,)) for i in range(len(contexts))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    got = [f.result(timeout=60).text for f in futures]
    stats = batched.batcher.stats()
    batched.batcher.close()
    assert stats["largest_batch"] > 1, stats
    assert stats["batches"] < len(contexts)
    assert got == expected
    assert len(set(expected)) > 3  # the replies differ: the test could fail
