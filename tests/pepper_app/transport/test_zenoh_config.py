"""The one zenoh config builder that the bus and the model links share."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import zenoh

from pepper_app.remote import link
from pepper_app.remote.link import session_config
from pepper_app.transport.bus import BusConfig
from pepper_app.transport.zenoh_config import TlsFiles, zenoh_config

SHARED_KEYS = (
    "mode",
    "listen/endpoints",
    "connect/endpoints",
    "scouting/multicast/enabled",
    "adminspace/enabled",
    "adminspace/permissions",
)
TLS = "transport/link/tls"


def _get(config: zenoh.Config, key: str) -> Any:
    return json.loads(config.get_json(key))


def _pem(tmp_path: Path) -> dict[str, Path]:
    files = {name: tmp_path / f"{name}.pem" for name in ("ca", "cert", "key")}
    for path in files.values():
        path.write_text("-----BEGIN CERTIFICATE-----\n")
    return files


def test_the_link_uses_the_transport_builder_and_its_tls_files() -> None:
    assert link.TlsFiles is TlsFiles
    assert TlsFiles().verify_name is True and TlsFiles().mtls is True


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_bus_and_link_get_the_same_endpoints_for_the_same_inputs(mode: str) -> None:
    listen = ("tcp/127.0.0.1:0", "unixsock-stream//tmp/pepper.sock")
    connect = ("tcp/127.0.0.1:7447",)
    bus = BusConfig(listen=listen, connect=connect, mode=mode).to_zenoh()  # type: ignore[arg-type]
    remote = session_config(mode=mode, listen=listen, connect=connect)  # type: ignore[arg-type]
    shared = zenoh_config(mode=mode, listen=listen, connect=connect)  # type: ignore[arg-type]
    for key in SHARED_KEYS:
        assert _get(bus, key) == _get(remote, key) == _get(shared, key), key
    assert _get(bus, "listen/endpoints") == list(listen)
    assert _get(bus, "connect/endpoints") == list(connect)
    assert _get(bus, "scouting/multicast/enabled") is False
    assert _get(bus, "adminspace/permissions") == {"read": True, "write": False}


def test_each_caller_keeps_its_own_settings() -> None:
    bus = BusConfig().to_zenoh()
    assert _get(bus, "transport/shared_memory/enabled") is False
    remote = session_config(mode="client", connect=("tcp/127.0.0.1:7447",), lease_ms=1234)
    assert _get(remote, "transport/link/tx/lease") == 1234
    assert _get(remote, "scouting/gossip/enabled") is False
    assert _get(remote, "connect/timeout_ms") == {"router": -1, "peer": -1, "client": -1}
    assert _get(remote, "connect/exit_on_failure") is False
    assert _get(session_config(mode="router"), "scouting/gossip/enabled") is True
    assert _get(BusConfig(multicast_scouting=True).to_zenoh(), "scouting/multicast/enabled")


def test_the_same_tls_files_give_the_same_tls_config(tmp_path: Path) -> None:
    pem = _pem(tmp_path)
    tls = TlsFiles(ca=pem["ca"], cert=pem["cert"], key=pem["key"])
    endpoints = ("tls/robot.local:7447",)
    remote = _get(session_config(mode="client", connect=endpoints, tls=tls), TLS)
    shared = _get(zenoh_config(mode="client", connect=endpoints, tls=tls), TLS)
    assert remote == shared
    assert remote["root_ca_certificate"] == str(pem["ca"])
    assert remote["verify_name_on_connect"] is True  # the default
    assert remote["enable_mtls"] is True
    for side in ("listen", "connect"):
        assert remote[f"{side}_certificate"] == str(pem["cert"])
        assert remote[f"{side}_private_key"] == str(pem["key"])
    off = TlsFiles(ca=pem["ca"], mtls=False, verify_name=False)
    assert _get(zenoh_config(mode="client", tls=off), TLS)["verify_name_on_connect"] is False
    assert _get(zenoh_config(mode="client", tls=off), TLS)["enable_mtls"] is False


def test_no_ca_sets_no_tls(tmp_path: Path) -> None:
    default = _get(zenoh_config(mode="peer"), TLS)
    pem = _pem(tmp_path)
    without_ca = TlsFiles(cert=pem["cert"], key=pem["key"])
    assert _get(zenoh_config(mode="peer", tls=without_ca), TLS) == default
    assert default["root_ca_certificate"] is None
