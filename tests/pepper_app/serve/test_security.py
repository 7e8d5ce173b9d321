"""The router with TLS, mutual authentication and access control, certificates made here."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import zenoh

from pepper_app.cli.main import main
from pepper_app.dialogue import PolicyContext
from pepper_app.remote.client import RemoteLink, RemotePolicy
from pepper_app.remote.config import RemoteConfig
from pepper_app.remote.link import TlsFiles, session_config
from pepper_app.serve.acl import read_acl
from pepper_app.serve.certs import ensure_ca, issue
from tests.pepper_app.serve.conftest import REPO, ServerProcess, free_port, wait_until


def _client(endpoint: str, tls: TlsFiles | None) -> zenoh.Config:
    """A client config that fails at once when the router refuses it."""
    config = session_config(mode="client", connect=(endpoint,), tls=tls)
    config.insert_json5("connect/timeout_ms", json.dumps({"router": 0, "peer": 0, "client": 3000}))
    config.insert_json5("connect/exit_on_failure", "true")
    return config


def _files(out: Path, name: str) -> TlsFiles:
    return TlsFiles(ca=out / "ca.pem", cert=out / f"{name}.pem", key=out / f"{name}.key")


def test_two_clients_talk_through_a_plain_router(servers: list[ServerProcess]) -> None:
    port = free_port()
    servers.append(ServerProcess(["router", "--listen", f"tcp/127.0.0.1:{port}"]))
    endpoint = f"tcp/127.0.0.1:{port}"
    got: list[bytes] = []
    with zenoh.open(_client(endpoint, None)) as a, zenoh.open(_client(endpoint, None)) as b:
        b.declare_subscriber("pepper/pepper1/events/**", lambda s: got.append(s.payload.to_bytes()))
        assert not a.info.peers_zid() and not b.info.peers_zid()  # only the router in between
        assert wait_until(lambda: bool(a.info.routers_zid()), 5.0)
        time.sleep(0.3)
        a.put("pepper/pepper1/events/Heard", b"hello")
        assert wait_until(lambda: got == [b"hello"], 5.0)


def test_router_refuses_a_plain_exposed_listen() -> None:
    assert main(["router", "--listen", "tcp/0.0.0.0:7447"]) == 2


@pytest.fixture
def fleet(tmp_path: Path, servers: list[ServerProcess]) -> tuple[Path, str]:
    """A CA, certs, an ACL; a TLS+mTLS+ACL router and a policy server joined to it."""
    out = tmp_path / "certs"
    acl = tmp_path / "acl.json5"
    assert (
        main(
            [
                "certs",
                "--out",
                str(out),
                "--robots",
                "pepper1,pepper2",
                "--servers",
                "policy-server",
                "--names",
                "router",
                "--acl",
                str(acl),
            ]
        )
        == 0
    )
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    router_json5 = tmp_path / "router.json5"
    router_json5.write_text(
        json.dumps(
            {
                "listen": {"endpoints": [endpoint]},
                "transport": {
                    "link": {
                        "tls": {
                            "root_ca_certificate": str(out / "ca.pem"),
                            "listen_certificate": str(out / "router.pem"),
                            "listen_private_key": str(out / "router.key"),
                            "enable_mtls": True,
                        }
                    }
                },
                "access_control": read_acl(acl),
            }
        ),
        encoding="utf-8",
    )
    servers.append(ServerProcess(["router", "--config", str(router_json5)]))
    serve_toml = tmp_path / "serve.toml"
    serve_toml.write_text(
        f'[serve]\nlisten = []\nconnect = ["{endpoint}"]\n'
        f'[tls]\nca = "{out / "ca.pem"}"\ncert = "{out / "policy-server.pem"}"\n'
        f'key = "{out / "policy-server.key"}"\n[policy]\nkind = "rules"\n',
        encoding="utf-8",
    )
    servers.append(ServerProcess(["serve", "policy", "--config", str(serve_toml)]))
    return out, endpoint


def test_robot_with_its_certificate_uses_the_served_policy_through_the_router(
    fleet: tuple[Path, str],
) -> None:
    out, endpoint = fleet
    remote = RemoteConfig(ca=out / "ca.pem", cert=out / "pepper1.pem", key=out / "pepper1.key")
    link = RemoteLink("policy", endpoint, remote)
    try:
        assert link.wait_available(15.0)
        policy = RemotePolicy(link, deadline_s=5.0)
        ctx = PolicyContext(user_id="u1", topic="pets", user_text="I have a cat")
        assert policy.respond(ctx).source == "rules"
    finally:
        link.close()
    assert REPO.is_dir()


def test_other_ca_and_missing_certificate_cannot_connect(
    fleet: tuple[Path, str], tmp_path: Path
) -> None:
    out, endpoint = fleet
    rogue = tmp_path / "rogue"
    issue(rogue, "pepper1", ca=ensure_ca(rogue, common_name="someone else's CA"))
    # Trusting the lab CA but holding a certificate from another CA.
    other = TlsFiles(ca=out / "ca.pem", cert=rogue / "pepper1.pem", key=rogue / "pepper1.key")
    with pytest.raises(zenoh.ZError):
        zenoh.open(_client(endpoint, other))
    # The lab CA and no certificate at all: mTLS refuses the handshake.
    with pytest.raises(zenoh.ZError):
        zenoh.open(_client(endpoint, TlsFiles(ca=out / "ca.pem")))
    # The lab's own certificate connects.
    with zenoh.open(_client(endpoint, _files(out, "pepper2"))) as session:
        assert wait_until(lambda: bool(session.info.routers_zid()), 5.0)


def test_a_robot_cannot_publish_as_another_or_serve_the_policy(fleet: tuple[Path, str]) -> None:
    out, endpoint = fleet
    got: list[str] = []
    with (
        zenoh.open(_client(endpoint, _files(out, "pepper1"))) as robot1,
        zenoh.open(_client(endpoint, _files(out, "pepper1"))) as robot1_perception,
        zenoh.open(_client(endpoint, _files(out, "pepper2"))) as robot2,
    ):
        robot1_perception.declare_subscriber(
            "pepper/pepper1/**", lambda s: got.append(str(s.key_expr))
        )
        robot2.declare_subscriber("pepper/pepper2/**", lambda s: got.append(str(s.key_expr)))
        time.sleep(0.5)
        robot1.put("pepper/pepper2/events/Heard", b"forged")
        robot1.put("pepper/pepper1/events/Heard", b"own")
        assert wait_until(lambda: "pepper/pepper1/events/Heard" in got, 5.0)
        time.sleep(0.5)
        assert got == ["pepper/pepper1/events/Heard"]
        # A robot declaring a queryable under pepper/policy/** is never asked.
        evil = robot1.declare_queryable(
            "pepper/policy/respond", lambda q: q.reply(q.key_expr, b"evil")
        )
        time.sleep(0.5)
        answers = [
            r.ok.payload.to_bytes()[:2]
            for r in robot2.get("pepper/policy/respond", timeout=3.0)
            if r.ok is not None
        ]
        errors = [r for r in robot2.get("pepper/policy/respond", timeout=3.0) if r.err is not None]
        assert b"evil" not in answers
        assert len(errors) == 1  # the real server's error reply to an empty request
        evil.undeclare()


def test_the_shipped_examples_parse_and_match_the_fleet_acl() -> None:
    from pepper_app.serve.acl import fleet_acl

    examples = REPO / "examples" / "fleet"
    acl = read_acl(examples / "acl.json5")
    servers = {"policy-server": "policy", "affect-server": "affect"}
    assert acl == read_acl_of(fleet_acl(["pepper1", "pepper2"], servers))
    router = zenoh.Config.from_json5((examples / "router.json5").read_text(encoding="utf-8"))
    assert json.loads(router.get_json("access_control/default_permission")) == "deny"


def read_acl_of(acl: dict[str, object]) -> dict[str, object]:
    """`acl` as zenoh normalises it (the form read_acl returns)."""
    config = zenoh.Config()
    config.insert_json5("access_control", json.dumps(acl))
    result: dict[str, object] = json.loads(config.get_json("access_control"))
    return result
