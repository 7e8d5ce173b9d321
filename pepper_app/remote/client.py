"""The robot side of a served model: a `Policy` and a text model that call a zenoh server.

`RemoteLink` is one zenoh session in client mode (through a router, or straight
to a server) watching the servers' liveliness tokens under
`pepper/servers/<service>/*`. It opens on a background thread, because a zenoh
client's open waits until its endpoint answers: a robot can start before its
server, and reconnects by itself when a server or router comes back. While no
token is alive every call fails at once with `ServerAway`: Respond speaks the
rule fallback without waiting for its deadline, and the estimator leaves the
text out. A crashed server's socket is closed by its OS and its token vanishes
at once; a silent loss (a cable) is seen within the lease,
`pepper_app.remote.link.LEASE_MS`. The link logs each loss and return and goes
back to the server as soon as its token reappears.

Learn calls that cannot reach the server are queued (at most
`[remote] learn_queue`, the oldest dropped and counted beyond that) and replayed
in order, on a background thread, when the server returns: `remote_stats()`
says how many were queued, replayed and dropped (the session summary's
`remote`).

Thread-safety: calls may come from any thread (the policy worker, the tick
thread); liveliness callbacks run on zenoh's threads and only flip state and
start the replay thread.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import zenoh

from pepper_app.affect.fusion import Fusion
from pepper_app.affect.modality import ModalityReading
from pepper_app.core.affect_types import Affect
from pepper_app.core.dialogue import LearnStats, PolicyContext, PolicyResponse
from pepper_app.core.errors import PepperAppError
from pepper_app.policy.base import Policy
from pepper_app.remote import wire
from pepper_app.remote.config import RemoteConfig
from pepper_app.remote.link import check_endpoints, session_config

log = logging.getLogger(__name__)

Service = Literal["policy", "affect"]


class RemoteError(PepperAppError):
    """A served model answered with an error, or not at all."""


class ServerAway(RemoteError):
    """No server of the service is alive (its liveliness token is gone)."""


def server_token_key(service: str, zid: str) -> str:
    """The liveliness token a server of `service` declares."""
    return f"pepper/servers/{service}/{zid}"


def robot_token_key(robot_id: str, service: str, zid: str) -> str:
    """The liveliness token a robot's link to `service` declares."""
    return f"pepper/{robot_id}/remote/{service}/{zid}"


class RemoteLink:
    """One zenoh session calling the queryables of one service (`pepper/<service>/<op>`)."""

    def __init__(
        self, service: Service, endpoint: str, config: RemoteConfig, *, robot_id: str | None = None
    ) -> None:
        config.validate()
        where = f"[{service}]"
        check_endpoints(where, "remote", (endpoint,), tls=config.tls, insecure=config.insecure)
        self.service = service
        self.endpoint = endpoint
        self.config = config
        self._lock = threading.Lock()
        self._alive: set[str] = set()
        self._returned = threading.Condition(self._lock)
        self.losses = 0
        self.calls = 0
        self.failures = 0
        self._on_return: list[Any] = []
        self._closed = False
        self._session: zenoh.Session | None = None
        self._watch: Any = None
        self._token: Any = None
        self.robot_id = robot_id
        zenoh_config = session_config(mode="client", connect=(endpoint,), tls=config.tls)
        self._opener = threading.Thread(
            target=self._open, args=(zenoh_config,), name=f"{service}-link", daemon=True
        )
        self._opener.start()

    def _open(self, zenoh_config: zenoh.Config) -> None:
        try:
            session = zenoh.open(zenoh_config)
        except zenoh.ZError as exc:
            log.error(
                "%s link: cannot open a zenoh session to %s: %s", self.service, self.endpoint, exc
            )
            return
        with self._lock:
            if self._closed:
                session.close()
                return
            self._session = session
        self._watch = session.liveliness().declare_subscriber(
            f"pepper/servers/{self.service}/*", self._on_token, history=True
        )
        if self.robot_id is not None:
            # What `pepper-app serve status` counts as a robot using the service.
            zid = session.info.zid()
            self._token = session.liveliness().declare_token(
                robot_token_key(self.robot_id, self.service, str(zid))
            )

    @property
    def available(self) -> bool:
        """Whether a server token is alive now."""
        with self._lock:
            return bool(self._alive)

    def wait_available(self, timeout_s: float) -> bool:
        """Block up to `timeout_s` for a server token; whether one is alive."""
        with self._returned:
            return self._returned.wait_for(lambda: bool(self._alive), timeout_s)

    def on_return(self, callback: Any) -> None:
        """Call `callback()` (on a fresh thread) each time the service comes back."""
        self._on_return.append(callback)

    def _on_token(self, sample: zenoh.Sample) -> None:
        zid = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            was = bool(self._alive)
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(zid)
            else:
                self._alive.discard(zid)
            now = bool(self._alive)
            if now:
                self._returned.notify_all()
            if was and not now:
                self.losses += 1
        if was and not now:
            log.warning(
                "%s server %s gone (%s): the robot falls back until it returns",
                self.service,
                zid,
                self.endpoint,
            )
        elif now and not was:
            log.warning("%s server %s alive (%s)", self.service, zid, self.endpoint)
            for callback in self._on_return:
                threading.Thread(
                    target=callback, name=f"{self.service}-return", daemon=True
                ).start()

    def call(self, op: str, body: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        """One request/reply; ServerAway if no server is alive, RemoteError on an error reply."""
        if not self.available:
            raise ServerAway(f"no {self.service} server alive at {self.endpoint}")
        with self._lock:
            self.calls += 1
        try:
            return self._call(op, body, timeout_s)
        except RemoteError:
            with self._lock:
                self.failures += 1
            raise

    def _call(self, op: str, body: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        key = f"pepper/{self.service}/{op}"
        session = self._session
        if session is None:
            raise ServerAway(f"no session to {self.endpoint} yet")
        try:
            replies = session.get(key, payload=wire.encode(body), timeout=timeout_s)
            for reply in replies:
                if reply.ok is not None:
                    return wire.decode(reply.ok.payload.to_bytes(), wire.DEFAULT_MAX_BYTES * 16)
                raw = reply.err.payload.to_bytes() if reply.err is not None else b""
                try:
                    reason = str(wire.decode(raw).get("error", "unknown error"))
                except wire.WireError:
                    reason = raw[:200].decode("utf-8", "replace")
                raise RemoteError(f"{key}: the server answered an error: {reason}")
        except zenoh.ZError as exc:
            raise RemoteError(f"{key}: {exc}") from exc
        except wire.WireError as exc:
            raise RemoteError(f"{key}: malformed reply: {exc}") from exc
        raise RemoteError(f"{key}: no reply within {timeout_s * 1000:.0f} ms")

    def close(self) -> None:
        """Close the session (a still-pending open closes it when it completes)."""
        with self._lock:
            self._closed = True
            session, self._session = self._session, None
            self._alive.clear()
        if session is not None:
            if self._token is not None:
                self._token.undeclare()
            if self._watch is not None:
                self._watch.undeclare()
            session.close()


class RemotePolicy(Policy):
    """A `Policy` served by `pepper-app serve policy`; per-user state lives on the server."""

    name = "remote"

    def __init__(self, link: RemoteLink, *, deadline_s: float) -> None:
        self.link = link
        self.deadline_s = deadline_s
        self._pending: deque[tuple[PolicyContext, PolicyResponse, float]] = deque()
        self._send_lock = threading.Lock()
        self._count_lock = threading.Lock()
        self.queued = 0
        self.replayed = 0
        self.dropped = 0
        link.on_return(self.replay)

    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        start = time.perf_counter()
        body = self.link.call("respond", {"context": wire.context_to_wire(ctx)}, self.deadline_s)
        try:
            response = wire.response_from_wire(body.get("response"))
        except wire.WireError as exc:
            raise RemoteError(f"malformed respond reply: {exc}") from exc
        rtt_ms = (time.perf_counter() - start) * 1000
        extras = {**response.extras, "remote_ms": rtt_ms}
        return PolicyResponse(
            text=response.text,
            source=response.source,
            predicted_reward=response.predicted_reward,
            latency_s=response.latency_s,
            query=response.query,
            extras=extras,
            alternatives=response.alternatives,
        )

    def learn(self, ctx: PolicyContext, response: PolicyResponse, score: float) -> LearnStats:
        with self._send_lock:
            if not self._pending:
                try:
                    return self._send_learn(ctx, response, score)
                except RemoteError as exc:
                    log.warning("learn call kept for replay: %s", exc)
            self._enqueue(ctx, response, score)
            return LearnStats(updated=False, score=score, buffer_size=len(self._pending))

    def _send_learn(self, ctx: PolicyContext, response: PolicyResponse, score: float) -> LearnStats:
        body = {
            "context": wire.context_to_wire(ctx),
            "response": wire.response_to_wire(response),
            "score": score,
        }
        reply = self.link.call("learn", body, self.link.config.timeout_s)
        try:
            return wire.stats_from_wire(reply.get("stats"))
        except wire.WireError as exc:
            raise RemoteError(f"malformed learn reply: {exc}") from exc

    def _enqueue(self, ctx: PolicyContext, response: PolicyResponse, score: float) -> None:
        limit = self.link.config.learn_queue
        with self._count_lock:
            if limit == 0:
                self.dropped += 1
                return
            if len(self._pending) >= limit:
                self._pending.popleft()
                self.dropped += 1
            self._pending.append((ctx, response, score))
            self.queued += 1

    def replay(self) -> int:
        """Send the queued learn calls in order (stops at the first failure); how many went."""
        sent = 0
        with self._send_lock:
            while self._pending:
                ctx, response, score = self._pending[0]
                try:
                    self._send_learn(ctx, response, score)
                except RemoteError as exc:
                    log.warning(
                        "replaying learn calls paused (%d left): %s", len(self._pending), exc
                    )
                    break
                with self._count_lock:
                    self._pending.popleft()
                    self.replayed += 1
                sent += 1
        if sent:
            log.warning("replayed %d learn calls to the %s server", sent, self.link.service)
        return sent

    def save_user(self, user_id: str) -> None:
        if self.link.available:
            self.replay()
        try:
            self.link.call("save_user", {"user_id": user_id}, self.link.config.timeout_s)
        except ServerAway:
            log.warning("policy server away: what it learnt about %r stays unsaved", user_id)

    def load_user(self, user_id: str) -> None:
        try:
            self.link.call("load_user", {"user_id": user_id}, self.link.config.timeout_s)
        except ServerAway:
            log.warning("policy server away: %r is loaded when it returns", user_id)

    def remote_stats(self) -> dict[str, int]:
        """The session's counts: calls, failed calls, server losses, learn calls kept."""
        with self._count_lock:
            return {
                "calls": self.link.calls,
                "failures": self.link.failures,
                "server_losses": self.link.losses,
                "learn_queued": self.queued,
                "learn_replayed": self.replayed,
                "learn_dropped": self.dropped,
                "learn_pending": len(self._pending),
            }

    def close(self) -> None:
        self.link.close()


class RemoteTextModel:
    """The text emotion model served by `pepper-app serve affect` (the estimator's TextModel)."""

    def __init__(self, link: RemoteLink, *, timeout_s: float) -> None:
        self.link = link
        self.timeout_s = timeout_s

    def predict(
        self, texts: Sequence[str], contexts: Sequence[Sequence[str]] | None = None
    ) -> list[Affect]:
        body: dict[str, Any] = {"texts": list(texts)}
        if contexts is not None:
            body["contexts"] = [list(c) for c in contexts]
        reply = self.link.call("text", body, self.timeout_s)
        raw = reply.get("affects")
        if not isinstance(raw, list) or len(raw) != len(texts):
            raise RemoteError(f"affect reply holds {raw!r:.60}: expected {len(texts)} estimates")
        try:
            return [wire.affect_from_wire(a, f"affects[{i}]") for i, a in enumerate(raw)]
        except wire.WireError as exc:
            raise RemoteError(f"malformed affect reply: {exc}") from exc

    def close(self) -> None:
        self.link.close()


class RemoteFusion(Fusion):
    """The fusion served by `pepper-app serve affect` (`pepper/affect/fuse`).

    A failure raises: the estimator then fuses with its local decision fusion
    (and logs it), so a turn never goes without an estimate.
    """

    def __init__(self, link: RemoteLink, *, kind: str, timeout_s: float) -> None:
        self.link = link
        self.kind = f"remote-{kind}"
        self.timeout_s = timeout_s

    def _fuse(self, readings: Mapping[str, ModalityReading]) -> Affect:
        body = {"readings": wire.readings_to_wire(readings)}
        reply = self.link.call("fuse", body, self.timeout_s)
        try:
            return wire.affect_from_wire(reply.get("affect"), "affect")
        except wire.WireError as exc:
            raise RemoteError(f"malformed fuse reply: {exc}") from exc
