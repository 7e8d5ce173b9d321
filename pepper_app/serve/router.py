"""`pepper-app router`: a zenoh router in a Python process.

The eclipse-zenoh wheel ships no `zenohd`. `zenohd` is the zenoh library opened
in `mode: "router"` plus plugin loading; a process that opens a session in
router mode and stays alive routes the same way, TLS and access control
included (plugins, such as the REST API or storages, are not). The official
`zenohd` binary of the same zenoh version (1.x) reads the same JSON5 file and is
the alternative where plugins are wanted.

The config file is zenoh's own JSON5 format. What this process adds: `mode` is
forced to "router", multicast scouting is off unless the file turns it on, and
a listen endpoint that leaves the machine without TLS is refused unless
`insecure` (the same rule as the model servers').
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import zenoh

from pepper_app.core.errors import ConfigError
from pepper_app.core.tables import one_line, read_json5_text
from pepper_app.remote.link import DEFAULT_PORT, TlsFiles, check_endpoints

DEFAULT_LISTEN = (f"tcp/127.0.0.1:{DEFAULT_PORT}",)


def router_config(
    path: Path | None, *, listen: tuple[str, ...] = (), insecure: bool = False
) -> zenoh.Config:
    """The router's zenoh config from `path` (JSON5), `listen` replacing its endpoints."""
    if path is None:
        config = zenoh.Config()
        config.insert_json5("scouting/multicast/enabled", "false")
    else:
        text = read_json5_text(Path(path), str(path), "<file>")
        try:
            config = zenoh.Config.from_json5(text)
        except zenoh.ZError as exc:
            raise ConfigError(str(path), "<syntax>", one_line(exc), "a zenoh JSON5 config") from exc
        if '"multicast"' not in text and "multicast:" not in text and "multicast :" not in text:
            config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("mode", json.dumps("router"))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    endpoints = _get(config, "listen/endpoints")
    if isinstance(endpoints, dict):  # per-mode endpoints: the router's
        endpoints = endpoints.get("router", [])
    if not endpoints:
        endpoints = list(DEFAULT_LISTEN)
        config.insert_json5("listen/endpoints", json.dumps(endpoints))
    tls = _get(config, "transport/link/tls") or {}
    files = (
        TlsFiles(ca=Path(tls["root_ca_certificate"])) if tls.get("root_ca_certificate") else None
    )
    where = str(path) if path is not None else "router"
    check_endpoints(where, "listen", tuple(endpoints), tls=files, insecure=insecure)
    config.insert_json5("adminspace/enabled", "true")
    config.insert_json5("adminspace/permissions", json.dumps({"read": True, "write": False}))
    return config


def _get(config: zenoh.Config, key: str) -> Any:
    return json.loads(config.get_json(key))


class Router:
    """One zenoh session in router mode."""

    def __init__(self, config: zenoh.Config) -> None:
        from pepper_app.serve.server import ServeError

        try:
            self.session = zenoh.open(config)
        except zenoh.ZError as exc:
            raise ServeError(f"cannot open the zenoh router: {exc}") from exc
        self.zid = str(self.session.info.zid())

    def endpoints(self) -> tuple[str, ...]:
        for reply in self.session.get(f"@/{self.zid}/router"):
            if reply.ok is not None:
                info = json.loads(reply.ok.payload.to_bytes())
                return tuple(str(locator) for locator in info.get("locators", ()))
        return ()

    def close(self) -> None:
        self.session.close()
