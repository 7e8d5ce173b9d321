"""The router with TLS, mutual authentication and access control, certificates made here."""

from __future__ import annotations

import ipaddress
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID

from pepper_app.cli.main import main
from pepper_app.core.dialogue import PolicyContext
from pepper_app.core.errors import ConfigError
from pepper_app.remote.client import RemoteLink, RemotePolicy
from pepper_app.remote.config import RemoteConfig
from pepper_app.remote.link import TlsFiles, session_config
from pepper_app.serve.acl import read_acl
from pepper_app.serve.certs import ensure_ca, issue
from pepper_app.session.app_config import load_config
from tests.pepper_app.serve.conftest import REPO, ServerProcess, free_port, wait_until

ACCEPT_MS = 3000
"""How long a client may take to open a TLS session that should open."""
REFUSE_MS = 1000
"""How long a client tries a listener that should refuse it (a refused handshake ends only at
the timeout: zenoh retries until then), far above a loopback handshake that goes through."""


def _client(endpoint: str, tls: TlsFiles | None, timeout_ms: int = ACCEPT_MS) -> zenoh.Config:
    """A client config that fails within `timeout_ms` when the other side refuses it."""
    config = session_config(mode="client", connect=(endpoint,), tls=tls)
    config.insert_json5(
        "connect/timeout_ms", json.dumps({"router": 0, "peer": 0, "client": timeout_ms})
    )
    config.insert_json5("connect/exit_on_failure", "true")
    return config


def _files(out: Path, name: str) -> TlsFiles:
    return TlsFiles(ca=out / "ca.pem", cert=out / f"{name}.pem", key=out / f"{name}.key")


def _robot_tls(out: Path, name: str) -> TlsFiles:
    """What robot `name`'s `[remote]` table with only its TLS files gives its links."""
    return RemoteConfig(ca=out / "ca.pem", cert=out / f"{name}.pem", key=out / f"{name}.key").tls


@contextmanager
def _listener(out: Path, name: str) -> Iterator[str]:
    """A zenoh router on a free loopback TLS endpoint presenting `name`'s certificate (mTLS on)."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    with zenoh.open(session_config(mode="router", listen=(endpoint,), tls=_files(out, name))):
        yield endpoint


def _connects(endpoint: str, tls: TlsFiles, timeout_ms: int) -> bool:
    """Whether a client session with `tls` opens to `endpoint` within `timeout_ms`."""
    try:
        with zenoh.open(_client(endpoint, tls, timeout_ms)) as session:
            return wait_until(lambda: bool(session.info.routers_zid()), timeout_ms / 1000)
    except zenoh.ZError:
        return False


def test_two_clients_talk_through_a_plain_router(servers: list[ServerProcess]) -> None:
    port = free_port()
    servers.append(ServerProcess(["router", "--listen", f"tcp/127.0.0.1:{port}"]))
    endpoint = f"tcp/127.0.0.1:{port}"
    got: list[bytes] = []
    with zenoh.open(_client(endpoint, None)) as a, zenoh.open(_client(endpoint, None)) as b:
        b.declare_subscriber("pepper/pepper1/events/**", lambda s: got.append(s.payload.to_bytes()))
        assert not a.info.peers_zid() and not b.info.peers_zid()  # only the router in between
        heard = a.declare_publisher("pepper/pepper1/events/Heard")
        # Put only once b's subscription reached a through the router (not after a guess).
        assert wait_until(lambda: heard.matching_status.matching, 5.0)
        heard.put(b"hello")
        assert wait_until(lambda: got == [b"hello"], 5.0)


def test_router_refuses_a_plain_exposed_listen() -> None:
    assert main(["router", "--listen", "tcp/0.0.0.0:7447"]) == 2


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, str]]:
    """A CA, certs, an ACL; a TLS+mTLS+ACL router and a policy server joined to it.

    Shared by this module's tests (each opens and closes its own sessions); stopped at the end.
    """
    servers: list[ServerProcess] = []
    try:
        yield _start_fleet(tmp_path_factory.mktemp("fleet"), servers)
    finally:
        for server in servers:
            if server.proc is not None and server.proc.poll() is None:
                server.proc.kill()
                server.proc.wait(timeout=10)


def _start_fleet(tmp_path: Path, servers: list[ServerProcess]) -> tuple[Path, str]:
    """Write the fleet's files under `tmp_path` and start its processes, appended to `servers`."""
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
    issue(rogue, "pepper1", usage="client", ca=ensure_ca(rogue, common_name="someone else's CA"))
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


def test_a_robot_cannot_publish_as_another(fleet: tuple[Path, str]) -> None:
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


def test_a_robot_cannot_answer_queries_under_pepper_policy(fleet: tuple[Path, str]) -> None:
    """pepper1's queryable on pepper/policy/respond is never asked: only the real server answers."""
    out, endpoint = fleet
    own: list[bytes] = []
    with (
        zenoh.open(_client(endpoint, _files(out, "pepper1"))) as robot1,
        zenoh.open(_client(endpoint, _files(out, "pepper1"))) as robot1_perception,
        zenoh.open(_client(endpoint, _files(out, "pepper2"))) as robot2,
    ):
        robot1_perception.declare_subscriber(
            "pepper/pepper1/events/**", lambda s: own.append(s.payload.to_bytes())
        )
        evil = robot1.declare_queryable(
            "pepper/policy/respond", lambda q: q.reply(q.key_expr, b"evil")
        )

        # robot1's link delivers in order: once the router has passed on a put robot1 sent
        # after declaring the queryable, it has handled (or refused) that declaration too.
        def put_seen() -> bool:
            robot1.put("pepper/pepper1/events/Heard", b"after")
            return bool(own)

        assert wait_until(put_seen, 5.0)
        replies = list(
            robot2.get(
                "pepper/policy/respond",
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=3.0,
            )
        )
        answers = [r.ok.payload.to_bytes() for r in replies if r.ok is not None]
        errors = [r.err.payload.to_bytes() for r in replies if r.err is not None]
        evil.undeclare()
    assert answers == []  # with the ACL off: [b"evil"]
    assert len(errors) == 1, errors  # the real server's error reply to an empty request


def test_certs_give_robots_client_auth_only_and_listeners_server_auth(tmp_path: Path) -> None:
    out = tmp_path / "certs"
    args = ["certs", "--out", str(out), "--robots", "pepper1", "--servers", "policy-server"]
    hosts = ["--host", "router.test", "--host", "127.0.0.1"]
    assert main([*args, "--names", "router", *hosts]) == 0

    def usage_and_hosts(name: str) -> tuple[set[x509.ObjectIdentifier], list[object]]:
        cert = x509.load_pem_x509_certificate((out / f"{name}.pem").read_bytes())
        usage = set(cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value)
        try:
            alt = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        except x509.ExtensionNotFound:
            return usage, []
        return usage, [
            *alt.get_values_for_type(x509.DNSName),
            *alt.get_values_for_type(x509.IPAddress),
        ]

    server, client = ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH
    named = ["router.test", ipaddress.ip_address("127.0.0.1")]
    assert usage_and_hosts("pepper1") == ({client}, [])
    assert usage_and_hosts("router") == ({server}, named)
    assert usage_and_hosts("policy-server") == ({server, client}, named)
    # A host that is no DNS name or address is refused on one line (exit 2), nothing written.
    bad = ["--robots", "pepper9", "--names", "router2", "--host", "router lab"]
    assert main(["certs", "--out", str(out), *bad]) == 2
    assert not (out / "pepper9.pem").exists() and not (out / "router2.pem").exists()
    with pytest.raises(ConfigError, match="no hosts for a client certificate"):
        issue(out, "pepper3", usage="client", hosts=("router.test",))


@pytest.fixture
def lab(tmp_path: Path) -> Path:
    """`pepper-app certs` for two robots, a model server and the router (default hosts)."""
    out = tmp_path / "certs"
    args = ["--robots", "pepper1,pepper2", "--servers", "policy-server", "--names", "router"]
    assert main(["certs", "--out", str(out), *args]) == 0
    return out


def test_a_client_refuses_a_listener_presenting_a_robots_certificate(lab: Path) -> None:
    robot = _robot_tls(lab, "pepper2")
    assert robot.verify_name  # a robot checks the server's name unless told not to
    # The controls: the same client opens to the router's and a model server's certificate.
    for name in ("router", "policy-server"):
        with _listener(lab, name) as endpoint:
            assert _connects(endpoint, robot, ACCEPT_MS), name
    # pepper1's key lives on a robot laptop: a listener holding it is no router.
    with _listener(lab, "pepper1") as endpoint:
        assert not _connects(endpoint, robot, REFUSE_MS)
        # Not only for want of a host name: the certificate has no serverAuth either.
        assert not _connects(endpoint, replace(robot, verify_name=False), REFUSE_MS)


def test_a_client_refuses_a_server_certificate_made_for_another_host(
    lab: Path, tmp_path: Path
) -> None:
    issue(lab, "gpu-box", usage="server", hosts=("gpu-box.test",), ca=ensure_ca(lab))
    robot_toml = tmp_path / "robot.toml"
    robot_toml.write_text(
        f'[remote]\nca = "{lab / "ca.pem"}"\ncert = "{lab / "pepper1.pem"}"\n'
        f'key = "{lab / "pepper1.key"}"\nverify_name = false\n',
        encoding="utf-8",
    )
    unchecked = load_config(robot_toml).remote.tls
    assert not unchecked.verify_name
    # Listening on 127.0.0.1 with a certificate that names only gpu-box.test.
    with _listener(lab, "gpu-box") as endpoint:
        assert not _connects(endpoint, _robot_tls(lab, "pepper1"), REFUSE_MS)
        assert _connects(endpoint, unchecked, ACCEPT_MS)  # [remote] verify_name = false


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
