"""The one zenoh config builder: the robot's event bus and the model links both use it.

Every key that matters is set explicitly (zenoh's own defaults listen on every
interface and scout the LAN): the mode, the endpoints to listen on and to
connect to, multicast scouting (off unless asked), a read-only admin space (the
only way to learn the port bound for ":0"). What differs between the callers
is a keyword each: gossip scouting, the lease, retrying a connect forever,
zenoh's shared-memory transport, TLS (`TlsFiles`) and access control; a keyword
left at None leaves zenoh's own default for that key.

Which endpoints are acceptable (loopback or TLS) is the caller's check:
`pepper_app.transport.bus.BusConfig.validate`, `pepper_app.remote.link.check_endpoints`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

from pepper_app.core.errors import ConfigError

PROTOCOLS: tuple[str, ...] = ("tcp", "udp", "tls", "quic", "unixsock-stream", "ws")
"""The link protocols an endpoint PROTOCOL/ADDRESS may name."""
DEFAULT_PORT = 7447

RETRY = {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}
"""How a connect that keeps trying (`retry_forever`) spaces its attempts."""


@dataclass(frozen=True)
class TlsFiles:
    """The `[tls]` table: PEM files for zenoh's TLS link.

    `ca` verifies the other side; `cert`/`key` are this side's identity (a
    listener's server certificate, a client's certificate under mTLS). `mtls`
    makes a listener demand a certificate from the same CA of every client.
    `verify_name` (zenoh's `verify_name_on_connect`, on by default) makes a
    connecting side refuse a listener unless the host of the endpoint it dials
    (a DNS name or an IP address) is among the subjectAltNames of the
    listener's certificate, as `pepper-app certs --host` writes them; off, any
    certificate of the CA with serverAuth is accepted from any address. Whether
    or not it is on, a connecting side refuses a certificate without serverAuth
    (a robot's, see `pepper_app.serve.certs`).
    """

    ca: Path | None = None
    cert: Path | None = None
    key: Path | None = None
    mtls: bool = True
    verify_name: bool = True

    def validate(self, where: str = "[tls]") -> None:
        for name in ("ca", "cert", "key"):
            path = getattr(self, name)
            if path is not None and not Path(path).is_file():
                raise ConfigError(where, name, str(path), "an existing PEM file")
        if (self.cert is None) != (self.key is None):
            raise ConfigError(where, "cert", self.cert, "cert and key given together")

    @property
    def configured(self) -> bool:
        return self.ca is not None


def zenoh_config(
    *,
    mode: Literal["peer", "client", "router"],
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    multicast_scouting: bool = False,
    gossip: bool | None = None,
    lease_ms: int | None = None,
    retry_forever: bool = False,
    shared_memory: bool | None = None,
    tls: TlsFiles | None = None,
    access_control: dict[str, Any] | None = None,
) -> zenoh.Config:
    """A zenoh config with the mode, endpoints, scouting and admin space set explicitly.

    Args:
        mode: zenoh's mode.
        listen: the endpoints to listen on (PROTOCOL/ADDRESS; ":0" picks a free port).
        connect: the endpoints of the sessions to join.
        multicast_scouting: find peers by multicast on the LAN (off by default).
        gossip: gossip scouting on or off (None: zenoh's default).
        lease_ms: how long a peer not heard from stays (None: zenoh's default).
        retry_forever: a connect keeps trying until the other side is up (an
            open blocks until then), every 200 ms to 1 s, instead of failing.
        shared_memory: zenoh's shared-memory transport (None: zenoh's default).
        tls: the TLS link's files; nothing is set for TLS unless it has a `ca`.
        access_control: zenoh's `access_control` object, passed through.
    """
    config = zenoh.Config()
    put = config.insert_json5
    put("mode", json.dumps(mode))
    put("listen/endpoints", json.dumps(list(listen)))
    put("connect/endpoints", json.dumps(list(connect)))
    put("scouting/multicast/enabled", json.dumps(multicast_scouting))
    if gossip is not None:
        put("scouting/gossip/enabled", json.dumps(gossip))
    if lease_ms is not None:
        put("transport/link/tx/lease", json.dumps(lease_ms))
    if retry_forever:
        put("connect/timeout_ms", json.dumps({"router": -1, "peer": -1, "client": -1}))
        put("connect/exit_on_failure", "false")
        put("connect/retry", json.dumps(RETRY))
    # Read-only admin space: the only way to learn the port bound for ":0".
    put("adminspace/enabled", "true")
    put("adminspace/permissions", json.dumps({"read": True, "write": False}))
    if shared_memory is not None:
        put("transport/shared_memory/enabled", json.dumps(shared_memory))
    if tls is not None and tls.configured:
        prefix = "transport/link/tls/"
        put(prefix + "root_ca_certificate", json.dumps(str(tls.ca)))
        put(prefix + "enable_mtls", json.dumps(tls.mtls))
        put(prefix + "verify_name_on_connect", json.dumps(tls.verify_name))
        if tls.cert is not None and tls.key is not None:
            for side in ("listen", "connect"):
                put(f"{prefix}{side}_certificate", json.dumps(str(tls.cert)))
                put(f"{prefix}{side}_private_key", json.dumps(str(tls.key)))
    if access_control is not None:
        put("access_control", json.dumps(access_control))
    return config
