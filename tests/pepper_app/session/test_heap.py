"""Memory over many sessions in one process: freed heap handed back, live state bounded."""

from __future__ import annotations

import gc
import random
import threading
from dataclasses import replace
from pathlib import Path

import pytest
import torch

import pepper_app.session.lobby as lobby
from pepper_app.affect.config import AffectConfig
from pepper_app.core.dialogue import PolicyContext
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.factory import build_policy
from pepper_app.policy.gpt import GptPolicy
from pepper_app.policy.online import MIN_SAMPLES
from pepper_app.session.app_config import AppConfig, RuntimeConfig, load_config
from pepper_app.session.assembly import NO_RECORD, LaunchOptions
from pepper_app.session.heap import _malloc_trim, release_free_heap, release_session_memory
from pepper_app.session.runtime import SessionSummary

MIB = 1 << 20
BUFFER = 16  # OnlineLearner's default replay buffer


def _rss() -> int:
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS in /proc/self/status")


@pytest.mark.skipif(_malloc_trim() is None, reason="the C library has no malloc_trim (not glibc)")
def test_release_gives_back_the_pages_freed_below_a_live_allocation() -> None:
    # A thread's arena, as the policy worker's: 160 MiB in 64 KiB blocks (below
    # glibc's mmap threshold, so they come from the heap), then all freed but
    # every 32nd and the last, which pins the heap's top as a user's restored
    # optimiser state does. glibc keeps the freed pages; release hands them back.
    # Released first: free pages an earlier test left resident would otherwise be
    # reused, and the allocation would not show in the RSS at all.
    release_free_heap()
    before = _rss()
    blocks: list[bytes] = []
    worker = threading.Thread(target=lambda: blocks.extend(b"\x01" * 65536 for _ in range(2560)))
    worker.start()
    worker.join()
    kept = blocks[::32] + blocks[-1:]
    blocks.clear()
    freed_rss = _rss()
    assert freed_rss - before > 100 * MIB, "glibc kept the freed pages resident"
    assert release_free_heap()
    released = freed_rss - _rss()
    assert released > 100 * MIB, f"released {released / MIB:.0f} MiB of ~155 MiB freed"
    assert len(kept) == 81


def test_the_lobby_collects_each_session_and_hands_its_heap_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    events: list[str] = []
    left: list[int] = []

    def release() -> bool:
        events.append("release")
        return release_session_memory()

    def ended(summary: SessionSummary) -> None:
        events.append(f"ended {summary.seed}")
        # What a session leaves in reference cycles (its tree, runtime, leaves) is
        # about 1,900 objects; the lobby must already have collected it.
        left.append(gc.collect())

    monkeypatch.setattr(lobby, "release_session_memory", release)
    config = AppConfig(
        runtime=RuntimeConfig(turns=1, seed=3),
        policy=PolicyConfig(kind="rules"),
        affect=AffectConfig(modalities=("face", "body")),
    )
    options = LaunchOptions(backend="sim", record=NO_RECORD, db=tmp_path / "s.sqlite")
    done = lobby.run_sessions(config, options, 3, out=None, on_session=ended)
    assert [s.status for s in done.sessions] == ["completed"] * 3
    assert events == ["release", "ended 3", "release", "ended 4", "release", "ended 5"]
    assert max(left) < 100, f"objects in cycles left after each session: {left}"


def _live() -> tuple[int, int, int]:
    """Live torch tensors, their bytes, and GptPolicy instances, after a full collection."""
    gc.collect()
    objects = gc.get_objects()
    tensors = [o for o in objects if isinstance(o, torch.Tensor)]
    size = sum(t.numel() * t.element_size() for t in tensors)
    return len(tensors), size, sum(isinstance(o, GptPolicy) for o in objects)


def _visit(policy: GptPolicy, user: str, rng: random.Random) -> None:
    """One visit: enough reactions for a PPO update (Adam's moments exist), then a save."""
    policy.load_user(user)
    for turn in range(MIN_SAMPLES + 1):
        ctx = PolicyContext(user_id=user, topic="pets", user_text="I have a cat.", turn_index=turn)
        response = policy.respond(ctx)
        if response.text:
            policy.learn(ctx, response, rng.uniform(-1.0, 1.0))
    policy.save_user(user)


def test_many_users_leave_the_shared_policy_no_bigger(tmp_path: Path) -> None:
    # One GPT policy with personalisation serves every visitor of an all-day run.
    # After two users have each learnt and been saved, four more visits (new users,
    # and returning ones whose adapters are restored) may switch, learn and save
    # as they like: the policy holds one user's state, never one per user. The
    # learner's cache of reference log-probs (one short row per remembered
    # reaction, valid for any user) holds at most one buffer's worth.
    config = load_config(None).policy
    config = replace(config, kind="gpt", users_dir=tmp_path / "users", candidates=1)
    policy = build_policy(config, seed=7, user_id="anonymous", text_model=None)
    assert isinstance(policy, GptPolicy) and policy.personalise
    rng = random.Random(7)
    for user in ("visitor-0", "visitor-1"):
        _visit(policy, user, rng)
    tensors_2, bytes_2, policies_2 = _live()
    for user in ("visitor-2", "visitor-0", "visitor-3", "visitor-1"):
        _visit(policy, user, rng)
    tensors_6, bytes_6, policies_6 = _live()
    assert len(list((tmp_path / "users").iterdir())) == 4
    assert policies_2 == policies_6 == 1
    assert tensors_6 <= tensors_2 + BUFFER, f"live tensors {tensors_2} -> {tensors_6}"
    assert bytes_6 <= bytes_2 + 64 * 1024, f"live tensor bytes {bytes_2} -> {bytes_6}"
