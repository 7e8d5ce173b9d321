"""zenoh session configuration for model servers, their clients and the router: safe by default.

Every key that matters is set explicitly (zenoh's own defaults listen on every
interface and scout the LAN). An endpoint that leaves the machine without TLS
is refused unless `insecure` is set: a served policy hears every user's words
and answers whoever asks. TLS comes from `TlsFiles` (CA, certificate, key,
mutual authentication); access control is passed through as zenoh's
`access_control` object.

The lease bounds how long a silently vanished peer (a cable pulled) goes
unnoticed; a crashed process is seen at once, because its OS closes the socket.
"""

from __future__ import annotations

import ipaddress
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

from pepper_app.core.errors import ConfigError

PROTOCOLS: tuple[str, ...] = ("tcp", "udp", "tls", "quic", "unixsock-stream", "ws")
SECURE_PROTOCOLS: tuple[str, ...] = ("tls", "quic", "unixsock-stream")
DEFAULT_PORT = 7447
LEASE_MS = 3000
"""A peer not heard from for this long is dropped (zenoh sends 4 keep-alives per lease)."""


class InsecureEndpoint(ConfigError):
    """A non-loopback endpoint without TLS, and `--insecure` was not given."""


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


def endpoint_host(endpoint: str) -> str:
    """The host part of PROTOCOL/HOST:PORT (brackets of IPv6 removed)."""
    _, _, address = endpoint.partition("/")
    address = address.split("#", 1)[0].split("?", 1)[0]
    host, _, _ = address.rpartition(":")
    return host.strip("[]") or address


def is_loopback(endpoint: str) -> bool:
    """Whether `endpoint` stays on this machine (127/8, ::1, localhost, a unix socket)."""
    protocol, _, _ = endpoint.partition("/")
    if protocol == "unixsock-stream":
        return True
    host = endpoint_host(endpoint)
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_endpoints(
    where: str, field: str, endpoints: tuple[str, ...], *, tls: TlsFiles | None, insecure: bool
) -> None:
    """Raise ConfigError for a malformed endpoint, InsecureEndpoint for an exposed plain one."""
    for i, endpoint in enumerate(endpoints):
        protocol, sep, address = endpoint.partition("/")
        if not sep or protocol not in PROTOCOLS or not address:
            raise ConfigError(
                where,
                f"{field}[{i}]" if len(endpoints) > 1 else field,
                endpoint,
                f"a zenoh endpoint PROTOCOL/ADDRESS with PROTOCOL in {PROTOCOLS}"
                f" (e.g. 'tcp/127.0.0.1:{DEFAULT_PORT}')",
            )
        if protocol in ("tls", "quic") and (tls is None or not tls.configured):
            raise ConfigError(
                where, field, endpoint, "a [tls] ca (and cert, key) for a tls endpoint"
            )
        if protocol not in SECURE_PROTOCOLS and not is_loopback(endpoint) and not insecure:
            raise InsecureEndpoint(
                where,
                field,
                endpoint,
                "a loopback address or a tls/ endpoint: this one leaves the machine unencrypted"
                " and unauthenticated, so anyone on the network could query the model and read"
                " what users say (pass --insecure to accept that)",
            )


def session_config(
    *,
    mode: Literal["peer", "client", "router"],
    listen: tuple[str, ...] = (),
    connect: tuple[str, ...] = (),
    tls: TlsFiles | None = None,
    access_control: dict[str, Any] | None = None,
    lease_ms: int = LEASE_MS,
) -> zenoh.Config:
    """A zenoh config with every exposure-relevant key set (checks are `check_endpoints`')."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", json.dumps(mode == "router"))
    config.insert_json5("transport/link/tx/lease", json.dumps(lease_ms))
    # Keep trying until the other side is up (a client's open blocks until then).
    config.insert_json5("connect/timeout_ms", json.dumps({"router": -1, "peer": -1, "client": -1}))
    config.insert_json5("connect/exit_on_failure", "false")
    config.insert_json5(
        "connect/retry",
        json.dumps({"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}),
    )
    config.insert_json5("adminspace/enabled", "true")
    config.insert_json5("adminspace/permissions", json.dumps({"read": True, "write": False}))
    if tls is not None and tls.configured:
        prefix = "transport/link/tls/"
        config.insert_json5(prefix + "root_ca_certificate", json.dumps(str(tls.ca)))
        config.insert_json5(prefix + "enable_mtls", json.dumps(tls.mtls))
        config.insert_json5(prefix + "verify_name_on_connect", json.dumps(tls.verify_name))
        if tls.cert is not None and tls.key is not None:
            for side in ("listen", "connect"):
                config.insert_json5(f"{prefix}{side}_certificate", json.dumps(str(tls.cert)))
                config.insert_json5(f"{prefix}{side}_private_key", json.dumps(str(tls.key)))
    if access_control is not None:
        config.insert_json5("access_control", json.dumps(access_control))
    return config
