"""`pepper-app serve policy`: the response policy with per-user state, for many robots.

Per-user state (the online learner, the preference model) lives here, keyed by
user id: one `Policy` per user, built on first use and restored from
`[policy] users_dir`. Every call for one user holds that user's lock, so one
user's updates are serialised and a respond never sees half an update; calls
for different users run in parallel on the server's workers. At most
`[serve] max_users` users are held; the least recently used one is saved and
evicted beyond that.

For the GPT policy every user starts on the one loaded base model and gets a
copy of it only when they first learn (or have a saved adapter), so cold
users cost no memory and share one model.

Each respond request samples with its own generator, seeded from the server
seed, the user id and the turn index: a reply does not depend on what other
robots asked before or at the same time, which is what lets a batch of
concurrent requests (`pepper_app.serve.batch`) give the same replies as the
same requests one by one.
"""

from __future__ import annotations

import logging
import threading
import zlib
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pepper_app.core.dialogue import PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.rules import RulePolicy
from pepper_app.remote import wire
from pepper_app.serve.server import RequestError

log = logging.getLogger(__name__)

PolicyFactory = Callable[[str], Policy]


def request_seed(seed: int, user_id: str, turn_index: int) -> int:
    """The sampling seed of one respond request (stable across processes)."""
    return zlib.crc32(f"{seed}/{user_id}/{turn_index}".encode()) & 0x7FFFFFFF


@dataclass
class UserEntry:
    """One user's policy and the lock that serialises their calls."""

    user_id: str
    policy: Policy
    lock: threading.Lock = field(default_factory=threading.Lock)
    requests: int = 0


class UserTable:
    """The held users, least recently used first; thread-safe."""

    def __init__(self, factory: PolicyFactory, max_users: int) -> None:
        self._factory = factory
        self._max = max_users
        self._lock = threading.Lock()
        self._building: dict[str, threading.Event] = {}
        self._entries: OrderedDict[str, UserEntry] = OrderedDict()

    def get(self, user_id: str) -> UserEntry:
        """The entry of `user_id`, built (outside the table lock) on first use."""
        while True:
            with self._lock:
                entry = self._entries.get(user_id)
                if entry is not None:
                    self._entries.move_to_end(user_id)
                    return entry
                pending = self._building.get(user_id)
                if pending is None:
                    self._building[user_id] = threading.Event()
                    break
            pending.wait()
        try:
            entry = UserEntry(user_id, self._factory(user_id))
        finally:
            with self._lock:
                done = self._building.pop(user_id)
        with self._lock:
            self._entries[user_id] = entry
            evicted = []
            while len(self._entries) > self._max:
                evicted.append(self._entries.popitem(last=False)[1])
        done.set()
        for old in evicted:
            with old.lock:
                try:
                    old.policy.save_user(old.user_id)
                except Exception:
                    log.exception("saving evicted user %r failed", old.user_id)
        return entry

    def users(self) -> list[str]:
        with self._lock:
            return list(self._entries)

    def entries(self) -> list[UserEntry]:
        with self._lock:
            return list(self._entries.values())


def rules_factory(seed: int) -> PolicyFactory:
    """Per-user rule-based policies, each seeded from `seed` and the user id."""
    return lambda user_id: RulePolicy(seed=request_seed(seed, user_id, -1))


def gpt_factory(config: PolicyConfig, seed: int) -> tuple[PolicyFactory, Any]:
    """Per-user GPT policies on one loaded base model; (factory, the shared base model).

    One policy is built with `GptPolicy.from_config` (the LM, its reward model and
    ranking terms loaded once); each user gets `GptPolicy.for_user` of it, with its
    own sampler, lock, learner and preference model, sharing the base model until
    it learns.
    """
    from pepper_app.policy.gpt import GptPolicy

    template = GptPolicy.from_config(config, seed=seed)
    return template.for_user, template.base_model


class PolicyService:
    """The respond/learn/load_user/save_user handlers over a `UserTable`."""

    def __init__(
        self,
        users: UserTable,
        *,
        seed: int,
        shared_model: Any = None,
        batcher: Any = None,
    ) -> None:
        self.users = users
        self.seed = seed
        self.shared_model = shared_model
        self.batcher = batcher

    def handlers(self) -> dict[str, Callable[[dict[str, Any]], dict[str, Any]]]:
        return {
            "respond": self.handle_respond,
            "learn": self.handle_learn,
            "load_user": self.handle_load_user,
            "save_user": self.handle_save_user,
        }

    def respond_one(self, ctx: PolicyContext) -> PolicyResponse:
        """One request, unbatched, under its user's lock."""
        entry = self.users.get(ctx.user_id)
        with entry.lock:
            entry.requests += 1
            entry.policy.reseed(request_seed(self.seed, ctx.user_id, ctx.turn_index))
            return entry.policy.respond(ctx)

    def handle_respond(self, body: dict[str, Any]) -> dict[str, Any]:
        ctx = wire.context_from_wire(body.get("context"))
        if self.batcher is not None:
            response = self.batcher.submit(ctx).result()
        else:
            response = self.respond_one(ctx)
        return {"response": wire.response_to_wire(response)}

    def handle_learn(self, body: dict[str, Any]) -> dict[str, Any]:
        ctx = wire.context_from_wire(body.get("context"))
        response = wire.response_from_wire(body.get("response"))
        score = wire.field(body, "score", float, "learn")
        if not -10.0 <= score <= 10.0:
            raise RequestError(f"learn.score = {score}: expected a number in [-10, 10]")
        entry = self.users.get(ctx.user_id)
        with entry.lock:
            # A GPT policy copies the shared base model before its first update.
            stats = entry.policy.learn(ctx, response, score)
        return {"stats": wire.stats_to_wire(stats)}

    def _user_id(self, body: dict[str, Any], op: str) -> str:
        user_id = wire.field(body, "user_id", str, op)
        if not user_id:
            raise RequestError(f"{op}.user_id: expected a non-empty id")
        return str(user_id)

    def handle_load_user(self, body: dict[str, Any]) -> dict[str, Any]:
        self.users.get(self._user_id(body, "load_user"))
        return {"ok": True}

    def handle_save_user(self, body: dict[str, Any]) -> dict[str, Any]:
        entry = self.users.get(self._user_id(body, "save_user"))
        with entry.lock:
            entry.policy.save_user(entry.user_id)
        return {"ok": True}

    def status(self) -> dict[str, Any]:
        users = {e.user_id: e.requests for e in self.users.entries()}
        extra: dict[str, Any] = {"users": users}
        if self.batcher is not None:
            extra.update(self.batcher.stats())
        return extra

    def save_all(self) -> None:
        for entry in self.users.entries():
            with entry.lock:
                try:
                    entry.policy.save_user(entry.user_id)
                except Exception:
                    log.exception("saving user %r failed", entry.user_id)


def reseed(policy: Policy, seed: int) -> None:
    """Point the policy's sampler at a request's own seed (`Policy.reseed`)."""
    policy.reseed(seed)
