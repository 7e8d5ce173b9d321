"""`pepper-app serve status`: which servers and robots are alive, from their liveliness tokens.

Servers declare `pepper/servers/<service>/<zid>`; a robot's link to a served
model declares `pepper/<robot_id>/remote/<service>/<zid>` (and a robot bus joined
to the same network `pepper/<robot_id>/buses/<zid>`). Under the fleet ACL the
querying certificate needs liveliness-query and query rights on those keys.
Each live server is then asked for `pepper/<service>/status` (its requests per
second, the users it holds). The session tries each endpoint once: a status query
against an address where nothing listens fails at once with `FleetUnreachable`
rather than waiting for a server to appear.
"""

from __future__ import annotations

import time
from typing import Any

import zenoh

from pepper_app.core.errors import PepperAppError
from pepper_app.remote import wire
from pepper_app.remote.link import session_config
from pepper_app.serve.config import ServeConfig

TIMEOUT_S = 2.0


class FleetUnreachable(PepperAppError):
    """Nothing answered at any of the endpoints `serve status` was given."""

    exit_code = 2


def fleet_status(endpoints: tuple[str, ...], config: ServeConfig) -> dict[str, Any]:
    """{"servers": [status...], "robots": [robot_id...]} seen through `endpoints`.

    Raises:
        FleetUnreachable: no router or server accepted the connection.
        InsecureEndpoint: a non-loopback endpoint without TLS (and no --insecure).
    """
    from pepper_app.remote.link import check_endpoints

    check_endpoints("[serve]", "connect", endpoints, tls=config.tls, insecure=config.serve.insecure)
    try:
        session = zenoh.open(
            session_config(mode="client", connect=endpoints, tls=config.tls, retry_forever=False)
        )
    except zenoh.ZError as exc:
        raise FleetUnreachable(
            f"serve status: nothing answered at {', '.join(endpoints)} ({exc}); start a server"
            " (pepper-app serve policy) or a router there, or pass its endpoint with --connect"
        ) from exc
    try:
        _wait_connected(session)
        servers: list[dict[str, Any]] = []
        services = set()
        for reply in session.liveliness().get("pepper/servers/*/*", timeout=TIMEOUT_S):
            if reply.ok is not None:
                _, _, service, zid = str(reply.ok.key_expr).split("/")
                services.add(service)
                servers.append({"service": service, "zid": zid})
        statuses: dict[str, dict[str, Any]] = {}
        for service in sorted(services):
            for reply in session.get(f"pepper/{service}/status", timeout=TIMEOUT_S):
                if reply.ok is not None:
                    try:
                        body = wire.decode(reply.ok.payload.to_bytes())
                    except wire.WireError:
                        continue
                    statuses[str(body.get("zid"))] = body
        robots = set()
        for pattern in ("pepper/*/remote/**", "pepper/*/buses/*"):
            for reply in session.liveliness().get(pattern, timeout=TIMEOUT_S):
                if reply.ok is not None:
                    robots.add(str(reply.ok.key_expr).split("/")[1])
        robots.discard("servers")
    finally:
        session.close()
    merged = [{**s, **statuses.get(s["zid"], {})} for s in servers]
    return {
        "servers": sorted(merged, key=lambda s: (s["service"], s["zid"])),
        "robots": sorted(robots),
    }


def _wait_connected(session: zenoh.Session, timeout_s: float = 3.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if list(session.info.peers_zid()) or list(session.info.routers_zid()):
            time.sleep(0.2)  # the peer's declarations follow its connection
            return
        time.sleep(0.02)


def status_text(report: dict[str, Any]) -> str:
    """`fleet_status`'s report as `pepper-app serve status` prints it, one line a server or robot.

    A server's line has its service, zid, request rate, requests and users; with
    no server alive the line says so; each robot follows on a line of its own.
    """
    lines = []
    for server in report["servers"]:
        users = server.get("users") or {}
        lines.append(
            f"{server['service']:7s} server {server['zid']}: {server.get('requests_per_s', 0):.1f}"
            f" req/s, {server.get('requests', 0)} requests, {len(users)} users"
            + (f" ({', '.join(sorted(users))})" if users else "")
        )
    if not report["servers"]:
        lines.append("no servers alive")
    lines += [f"robot   {robot}" for robot in report["robots"]]
    return "".join(line + "\n" for line in lines)
