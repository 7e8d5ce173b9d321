"""zenoh session configuration for model servers, their clients and the router: safe by default.

Every key that matters is set explicitly (zenoh's own defaults listen on every
interface and scout the LAN). An endpoint that leaves the machine without TLS
is refused unless `insecure` is set: a served policy hears every user's words
and answers whoever asks. TLS comes from `TlsFiles` (CA, certificate, key,
mutual authentication); access control is passed through as zenoh's
`access_control` object. The config itself comes from the one builder the bus
uses too, `pepper_app.transport.zenoh_config`.

The lease bounds how long a silently vanished peer (a cable pulled) goes
unnoticed; a crashed process is seen at once, because its OS closes the socket.
"""

from __future__ import annotations

import ipaddress
from typing import Any, Literal

import zenoh

from pepper_app.core.errors import ConfigError

# The TLS files, the protocols and the port are the shared builder's (imported from here too).
from pepper_app.transport.zenoh_config import DEFAULT_PORT, PROTOCOLS, TlsFiles, zenoh_config

SECURE_PROTOCOLS: tuple[str, ...] = ("tls", "quic", "unixsock-stream")
LEASE_MS = 3000
"""A peer not heard from for this long is dropped (zenoh sends 4 keep-alives per lease)."""


class InsecureEndpoint(ConfigError):
    """A non-loopback endpoint without TLS, and `--insecure` was not given."""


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
    retry_forever: bool = True,
) -> zenoh.Config:
    """A zenoh config with every exposure-relevant key set (checks are `check_endpoints`').

    Built by `pepper_app.transport.zenoh_config.zenoh_config`, as the bus's is:
    gossip scouting only for a router, the lease, and by default a connect that
    keeps trying until the other side is up (a client's open blocks until then).
    A one-shot query (`serve status`) passes `retry_forever=False`: its open then
    fails at once when nothing answers at the endpoints.
    """
    return zenoh_config(
        mode=mode,
        listen=listen,
        connect=connect,
        gossip=mode == "router",
        lease_ms=lease_ms,
        retry_forever=retry_forever,
        tls=tls,
        access_control=access_control,
    )
