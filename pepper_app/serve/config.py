"""`serve.toml`: what a model server listens on, how it batches, and its models.

[serve]   listen, connect, insecure, max_request_bytes, workers, max_users,
          batching, max_batch, max_wait_ms, access_control (a JSON5 file)
[tls]     ca, cert, key, mtls, verify_name (pepper_app.remote.link.TlsFiles)
[policy]  the served policy (pepper_app.policy.config.PolicyConfig)
[affect]  the served affect models (pepper_app.affect.config.AffectConfig)
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pepper_app.affect.config import AffectConfig
from pepper_app.core.errors import ConfigError
from pepper_app.core.tables import check_range, from_table, read_sections
from pepper_app.policy.config import PolicyConfig
from pepper_app.remote import wire
from pepper_app.remote.link import DEFAULT_PORT, TlsFiles, check_endpoints

SECTIONS = ("serve", "tls", "policy", "affect")


@dataclass(frozen=True)
class ServeSettings:
    """The `[serve]` table.

    `listen` defaults to loopback; `connect` joins a router instead of (or as
    well as) listening. `max_request_bytes` bounds every request (bigger ones
    get an error reply and are counted). `workers` threads serve requests;
    `max_users` per-user policies are held, least recently used evicted (saved
    first). Respond queries arriving within `max_wait_ms` of each other are
    answered together, up to `max_batch`, when `batching` is on.
    """

    listen: tuple[str, ...] = (f"tcp/127.0.0.1:{DEFAULT_PORT}",)
    connect: tuple[str, ...] = ()
    insecure: bool = False
    max_request_bytes: int = wire.DEFAULT_MAX_BYTES
    workers: int = 4
    max_users: int = 64
    batching: bool = True
    max_batch: int = 8
    max_wait_ms: float = 5.0
    access_control: Path | None = None

    def validate(self) -> None:
        check_range("[serve]", "max_request_bytes", self.max_request_bytes, 64, 64 * 1024 * 1024)
        check_range("[serve]", "workers", self.workers, 1, 256)
        check_range("[serve]", "max_users", self.max_users, 1, 100_000)
        check_range("[serve]", "max_batch", self.max_batch, 1, 256)
        check_range("[serve]", "max_wait_ms", self.max_wait_ms, 0.0, 1000.0)
        if not self.listen and not self.connect:
            raise ConfigError("[serve]", "listen", self.listen, "a listen or connect endpoint")
        if self.access_control is not None and not self.access_control.is_file():
            raise ConfigError(
                "[serve]", "access_control", str(self.access_control), "an existing JSON5 file"
            )


@dataclass(frozen=True)
class ServeConfig:
    """The whole `serve.toml`: the `[serve]` settings, TLS files and the models served.

    `[policy]` and `[affect]` are the runtime's own tables, validated the same way.
    """

    serve: ServeSettings = field(default_factory=ServeSettings)
    tls: TlsFiles = field(default_factory=TlsFiles)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    affect: AffectConfig = field(default_factory=AffectConfig)

    def check_exposure(self) -> None:
        """Refuse a non-loopback endpoint without TLS unless insecure (InsecureEndpoint)."""
        self.tls.validate()
        for name in ("listen", "connect"):
            check_endpoints(
                "[serve]",
                name,
                getattr(self.serve, name),
                tls=self.tls,
                insecure=self.serve.insecure,
            )

    def with_serve(self, **changes: Any) -> ServeConfig:
        settings = replace(self.serve, **changes)
        settings.validate()
        return replace(self, serve=settings)


def load_serve_config(path: Path | None) -> ServeConfig:
    """Read and validate `path` (None: the defaults)."""
    if path is None:
        return ServeConfig()
    data = read_sections(path, SECTIONS)

    def table(name: str, cls: type[Any]) -> Any:
        try:
            return from_table(cls, data.get(name, {}), f"{path}: [{name}]")
        except ConfigError as exc:
            if exc.where.startswith(str(path)):
                raise
            raise ConfigError(f"{path}: {exc.where}", exc.field, exc.value, exc.expected) from exc

    return ServeConfig(
        serve=table("serve", ServeSettings),
        tls=table("tls", TlsFiles),
        policy=table("policy", PolicyConfig),
        affect=table("affect", AffectConfig),
    )
