"""The robot side's `[remote]` table: how it reaches model servers."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pepper_app.core.tables import check_range
from pepper_app.remote.link import TlsFiles


@dataclass(frozen=True)
class RemoteConfig:
    """TLS files and limits for `[policy] remote` / `[affect] remote`.

    `ca` verifies the server (or router); `cert`/`key` are this robot's identity,
    whose common name the router's access control matches. `insecure` accepts a
    non-loopback endpoint without TLS. `learn_queue` bounds the learn calls kept
    while the policy server is away (the oldest is dropped, and counted, beyond it).
    `timeout_s` bounds calls without a deadline of their own (learn, load, save).
    `away_limit_s` bounds how long a session goes on without a served model
    (wall-clock seconds; the policy speaks rule fallbacks, the estimator leaves
    the text out meanwhile): past it the session ends as "model server lost".
    0 ends it at the first loss; to fall back for the rest of any session, set
    it to `[runtime] max_session_s` or more. `verify_name` (on by default)
    refuses a router or server whose certificate does not name the host of the
    endpoint dialled (`pepper_app.remote.link.TlsFiles.verify_name`);
    `verify_name = false` accepts any certificate of the CA with serverAuth at
    any address (for a router reached at an address its certificate was not
    made for, until it is re-issued with that `--host`).
    """

    ca: Path | None = None
    cert: Path | None = None
    key: Path | None = None
    insecure: bool = False
    learn_queue: int = 256
    timeout_s: float = 10.0
    away_limit_s: float = 60.0
    verify_name: bool = True

    def validate(self) -> None:
        check_range("[remote]", "learn_queue", self.learn_queue, 0, 100_000)
        check_range("[remote]", "timeout_s", self.timeout_s, 0.01, 600.0)
        check_range("[remote]", "away_limit_s", self.away_limit_s, 0.0, 86_400.0)
        self.tls.validate("[remote]")

    @property
    def tls(self) -> TlsFiles:
        return TlsFiles(ca=self.ca, cert=self.cert, key=self.key, verify_name=self.verify_name)
