"""A model served over zenoh: queryables under `pepper/<service>/<op>`, a liveliness token.

`ModelServer` owns the zenoh session, decodes every request with the versioned
wire format (`pepper_app.remote.wire`) under the size bound, runs the handler
on a worker thread and replies; a too-big, malformed or failing request gets an
error reply and is counted, never a crash. It declares the liveliness token
`pepper/servers/<service>/<zid>` last, after its queryables, so a client that
sees the token can be answered; the token vanishes when the process does.

Every server also answers `pepper/<service>/status` with its counters
(requests, requests per second over the last `RATE_WINDOW_S`, errors, held users).

Thread-safety: zenoh calls `_on_query` on its own threads; it only hands the
query to the pool. Handlers run on `workers` threads and must be thread-safe.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import zenoh

from pepper_app.core.errors import PepperAppError
from pepper_app.remote import wire
from pepper_app.remote.client import server_token_key
from pepper_app.remote.link import session_config
from pepper_app.serve.config import ServeConfig

log = logging.getLogger(__name__)

RATE_WINDOW_S = 10.0
Handler = Callable[[dict[str, Any]], dict[str, Any]]


class RequestError(PepperAppError):
    """A request that decoded but asks for something invalid (answered with an error reply)."""


class ServeError(PepperAppError):
    """The server could not start (its session could not open)."""

    exit_code = 2


class ModelServer:
    """One zenoh session serving `handlers` (op name -> handler) for `service`."""

    def __init__(
        self,
        service: str,
        config: ServeConfig,
        handlers: dict[str, Handler],
        *,
        access_control: dict[str, Any] | None = None,
        status_extra: Callable[[], dict[str, Any]] | None = None,
    ) -> None:
        config.check_exposure()
        self.service = service
        self.config = config
        self.max_bytes = config.serve.max_request_bytes
        self._handlers = dict(handlers)
        self._status_extra = status_extra
        self._lock = threading.Lock()
        self._times: deque[float] = deque()
        self.requests = 0
        self.errors = 0
        self.too_large = 0
        self.malformed = 0
        self.started = time.monotonic()
        self._pool = ThreadPoolExecutor(
            max_workers=config.serve.workers, thread_name_prefix=f"serve-{service}"
        )
        try:
            self.session = zenoh.open(
                session_config(
                    # A server only joining a router is one of its clients.
                    mode="peer" if config.serve.listen else "client",
                    listen=config.serve.listen,
                    connect=config.serve.connect,
                    tls=config.tls,
                    access_control=access_control,
                )
            )
        except zenoh.ZError as exc:
            raise ServeError(
                f"cannot open the zenoh session (listen={list(config.serve.listen)}, "
                f"connect={list(config.serve.connect)}): {exc}"
            ) from exc
        self.zid = str(self.session.info.zid())
        self._queryables = [
            self.session.declare_queryable(f"pepper/{service}/{op}", self._callback(op))
            for op in [*self._handlers, "status"]
        ]
        self._token = self.session.liveliness().declare_token(server_token_key(service, self.zid))
        self._closed = False

    def _callback(self, op: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            try:
                self._pool.submit(self._serve, op, query)
            except RuntimeError:  # the pool is shut down: the server is closing
                query.drop()

        return on_query

    def _serve(self, op: str, query: zenoh.Query) -> None:
        try:
            payload = query.payload
            data = payload.to_bytes() if payload is not None else b""
            with self._lock:
                self.requests += 1
                now = time.monotonic()
                self._times.append(now)
                while self._times and self._times[0] < now - RATE_WINDOW_S:
                    self._times.popleft()
            if op == "status":
                result = self.status()
            else:
                result = self._handlers[op](wire.decode(data, self.max_bytes))
            query.reply(query.key_expr, wire.encode(result))
        except wire.TooLarge as exc:
            self._count("too_large")
            self._error(query, op, str(exc))
        except (wire.WireError, RequestError) as exc:
            self._count("malformed")
            self._error(query, op, str(exc))
        except Exception as exc:
            log.exception("%s/%s failed", self.service, op)
            self._count("errors")
            self._error(query, op, f"{type(exc).__name__}: {exc}")
        finally:
            query.drop()

    def _count(self, name: str) -> None:
        with self._lock:
            setattr(self, name, getattr(self, name) + 1)

    def _error(self, query: zenoh.Query, op: str, reason: str) -> None:
        log.warning("%s/%s: error reply: %s", self.service, op, reason)
        try:
            query.reply_err(wire.encode({"error": reason[:1000]}))
        except zenoh.ZError as exc:
            log.warning("%s/%s: could not send the error reply: %s", self.service, op, exc)

    def status(self) -> dict[str, Any]:
        """Counters for `pepper-app serve status` (JSON-able)."""
        with self._lock:
            now = time.monotonic()
            window = min(RATE_WINDOW_S, max(now - self.started, 1e-3))
            recent = sum(1 for t in self._times if t >= now - RATE_WINDOW_S)
            status: dict[str, Any] = {
                "service": self.service,
                "zid": self.zid,
                "uptime_s": round(now - self.started, 3),
                "requests": self.requests,
                "requests_per_s": round(recent / window, 3),
                "errors": self.errors,
                "too_large": self.too_large,
                "malformed": self.malformed,
            }
        if self._status_extra is not None:
            status.update(self._status_extra())
        return status

    def endpoints(self) -> tuple[str, ...]:
        """The endpoints this session listens on (ports resolved)."""
        import json

        mode = "peer" if self.config.serve.listen else "client"
        for reply in self.session.get(f"@/{self.zid}/{mode}"):
            if reply.ok is not None:
                info = json.loads(reply.ok.payload.to_bytes())
                return tuple(str(locator) for locator in info.get("locators", ()))
        return ()

    def close(self) -> None:
        """Withdraw the token first (clients fall back at once), then everything else."""
        if self._closed:
            return
        self._closed = True
        self._token.undeclare()
        for queryable in self._queryables:
            queryable.undeclare()
        self._pool.shutdown(wait=True, cancel_futures=True)
        self.session.close()
