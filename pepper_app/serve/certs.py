"""A lab's certificate authority and the certificates of its robots, servers and router.

Each certificate's common name is the identity zenoh's access control matches:
a robot's is its robot id, a server's its name in the ACL. What a certificate
may be used for is fixed by its usage (its extended key usage):

- "client" (a robot): clientAuth only and no host names. A robot only connects,
  and its key lives on a robot laptop, so a TLS client (which checks serverAuth)
  never accepts it as the router or a server, whatever address it is shown at.
- "server" (the router): serverAuth only, with the host names and addresses it
  is reached at as subjectAltNames, which a connecting side checks when
  `verify_name_on_connect` is on (the default of `pepper_app.remote.link.TlsFiles`).
- "both" (a model server): serverAuth and clientAuth, with the host names, since
  a model server connects to the router (a client under mutual TLS) and may
  listen for robots itself.

Keys are EC P-256, written with mode 0600; certificates are valid for
`days` days. The CA key signs new certificates later (`ensure_ca` reuses it).
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from pepper_app.core.errors import ConfigError, DataError

CA_CERT = "ca.pem"
CA_KEY = "ca.key"
DEFAULT_HOSTS: tuple[str, ...] = ("localhost", "127.0.0.1")

Usage = Literal["client", "server", "both"]
"""What a certificate authenticates: a connecting side, a listening side, or either."""

USAGES: tuple[Usage, ...] = get_args(Usage)
_EKU = {
    "client": [ExtendedKeyUsageOID.CLIENT_AUTH],
    "server": [ExtendedKeyUsageOID.SERVER_AUTH],
    "both": [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH],
}


@dataclass(frozen=True)
class Issued:
    """The files of one certificate."""

    name: str
    cert: Path
    key: Path


def _name(common_name: str) -> x509.Name:
    return x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "pepper-app"),
            x509.NameAttribute(NameOID.COMMON_NAME, common_name),
        ]
    )


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _check_name(name: str) -> None:
    if not name or any(c in name for c in "/*$?#\\ ") or name in (".", ".."):
        raise ConfigError("certs", "name", name, "a non-empty name without '/', '*', '$', '?', '#'")


def check_host(host: str) -> None:
    """Raise ConfigError unless `host` is an IP address or a DNS name (a leading `*.` allowed)."""
    try:
        ipaddress.ip_address(host)
        return
    except ValueError:
        pass
    if not re.fullmatch(r"(\*\.)?[A-Za-z0-9]([A-Za-z0-9.-]{0,251}[A-Za-z0-9])?", host):
        raise ConfigError(
            "certs", "host", host, "an IP address or a DNS name (ASCII letters, digits, '-', '.')"
        )


def ensure_ca(out: Path, *, common_name: str = "pepper-app lab CA", days: int = 3650) -> Issued:
    """The CA in `out` (ca.pem, ca.key), made if absent."""
    out.mkdir(parents=True, exist_ok=True)
    cert_path, key_path = out / CA_CERT, out / CA_KEY
    if cert_path.exists() and key_path.exists():
        return Issued("ca", cert_path, key_path)
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(common_name))
        .issuer_name(_name(common_name))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .sign(key, hashes.SHA256())
    )
    _write_key(key_path, key)
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return Issued("ca", cert_path, key_path)


def issue(
    out: Path,
    name: str,
    *,
    usage: Usage,
    hosts: tuple[str, ...] | None = None,
    days: int = 825,
    ca: Issued | None = None,
) -> Issued:
    """NAME.pem and NAME.key in `out`, signed by the CA there; CN = `name`.

    `usage` sets the extended key usage (see the module docstring). `hosts` are
    the DNS names and IP addresses a "server" or "both" certificate is reached
    at, written as its subjectAltNames (None: `DEFAULT_HOSTS`); a "client"
    certificate carries none, and giving it hosts is a ConfigError, as is an
    unknown usage, a server-side certificate with no hosts, or a host that is
    neither an IP address nor a DNS name. DataError if the CA's files cannot
    be read.
    """
    _check_name(name)
    if usage not in USAGES:
        raise ConfigError("certs", "usage", usage, f"one of {USAGES}")
    if usage == "client":
        if hosts:
            raise ConfigError(
                "certs", "hosts", hosts, "no hosts for a client certificate (it is never reached)"
            )
        hosts = ()
    else:
        hosts = DEFAULT_HOSTS if hosts is None else hosts
        if not hosts:
            raise ConfigError(
                "certs", "hosts", hosts, f"at least one host for a {usage} certificate"
            )
        for host in hosts:
            check_host(host)
    ca = ca or ensure_ca(out)
    try:
        ca_cert = x509.load_pem_x509_certificate(ca.cert.read_bytes())
        ca_key = serialization.load_pem_private_key(ca.key.read_bytes(), password=None)
    except (OSError, ValueError) as exc:
        raise DataError(f"{ca.cert}: cannot read the CA: {exc}") from exc
    if not isinstance(ca_key, ec.EllipticCurvePrivateKey):
        raise DataError(f"{ca.key}: expected an EC private key")
    key = ec.generate_private_key(ec.SECP256R1())
    alt: list[x509.GeneralName] = []
    for host in hosts:
        try:
            alt.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            alt.append(x509.DNSName(host))
    now = datetime.datetime.now(datetime.UTC)
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(name))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage(_EKU[usage]), critical=False)
    )
    if alt:
        builder = builder.add_extension(x509.SubjectAlternativeName(alt), critical=False)
    cert = builder.sign(ca_key, hashes.SHA256())
    cert_path, key_path = out / f"{name}.pem", out / f"{name}.key"
    _write_key(key_path, key)
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return Issued(name, cert_path, key_path)


def issue_fleet(
    out: Path,
    *,
    robots: list[str],
    servers: list[str],
    names: list[str],
    hosts: tuple[str, ...] = DEFAULT_HOSTS,
    days: int = 825,
) -> tuple[Issued, list[Issued]]:
    """The lab CA in `out` (made once, then reused) and a certificate for each name.

    Args:
        out: the certificate directory.
        robots: robot ids, each given a client-only certificate with no host names.
        servers: model server names, each given a server-and-client certificate.
        names: listeners such as the router, each given a server-only certificate.
        hosts: the subjectAltNames of the server and listener certificates.
        days: the certificates' validity.

    Returns:
        (the CA, the issued certificates in the order robots, servers, names).

    Raises:
        ConfigError: a host that is no IP address or DNS name (checked before
            anything is written), or a name that cannot be a certificate's.
    """
    for host in hosts:
        check_host(host)  # before anything is written
    ca = ensure_ca(out)
    usages: list[tuple[str, Usage]] = [
        *((name, "client") for name in robots),
        *((name, "both") for name in servers),
        *((name, "server") for name in names),
    ]
    issued = [
        issue(out, name, usage=usage, hosts=None if usage == "client" else hosts, days=days, ca=ca)
        for name, usage in usages
    ]
    return ca, issued
