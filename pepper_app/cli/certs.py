"""`pepper-app certs`: a lab CA and certificates for robots, model servers and the router.

Examples:
  pepper-app certs --out certs --robots pepper1,pepper2 --servers policy-server,affect-server \
      --names router --host router.lab --host gpu-box.lab
  pepper-app certs --out certs --robots pepper3          # adds a robot, same CA

Writes certs/ca.pem and ca.key (made once, then reused) and NAME.pem/NAME.key
for each name; a certificate's common name is the name, which the router's
access control matches (a robot's name is its robot id). A robot's certificate
is for connecting only (clientAuth, no host names): no TLS client accepts it
as the router or a server. The router's (--names) is for listening only
(serverAuth) and a model server's (--servers) for both, since it connects to
the router and may listen itself. The router's and the servers' certificates
carry every --host as a subjectAltName, which a connecting robot or server
checks against the host it dials (unless its config turns that off:
[remote] or [tls] verify_name = false). --acl FILE also
writes the default-deny access-control file for these robots and servers
(server names ending in -server serve the service before it: policy-server
serves pepper/policy/**). Keys are written with mode 0600: keep ca.key off the
robots.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pepper_app.core.errors import UsageError


def _names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",") if n.strip()]


def add_parser(sub: Any) -> None:
    """Register `pepper-app certs` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "certs",
        help="make a CA and per-robot/server certificates for zenoh TLS",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n", 2)[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    parser.add_argument("--robots", type=_names, default=[], metavar="ID,...", help="robot ids")
    parser.add_argument(
        "--servers",
        type=_names,
        default=[],
        metavar="NAME,...",
        help="model server names (server and client auth)",
    )
    parser.add_argument(
        "--names",
        type=_names,
        default=[],
        metavar="NAME,...",
        help="listeners such as the router (server auth only)",
    )
    parser.add_argument(
        "--host",
        action="append",
        metavar="HOST",
        help="a DNS name or IP the router and model servers are reached at"
        " (repeatable; default: localhost and 127.0.0.1; robots' certificates carry none)",
    )
    parser.add_argument("--days", type=int, default=825, help="validity of the certificates")
    parser.add_argument("--acl", type=Path, metavar="FILE.json5", help="write the matching ACL")
    parser.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Write the lab CA (created once) and the asked-for certificates.

    Args:
        args: the parsed command line of `pepper-app certs`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: no names given, a name given twice, or `--days` outside 1..3650.
        ConfigError: a `--host` that is no IP address or DNS name (before anything is
            written), or a name that cannot be a certificate's.
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    from pepper_app.cli.output import emit_json
    from pepper_app.serve.acl import write_fleet_acl
    from pepper_app.serve.certs import DEFAULT_HOSTS, issue_fleet

    names = [*args.robots, *args.servers, *args.names]
    if not names:
        raise UsageError("give at least one of --robots, --servers, --names")
    if len(set(names)) != len(names):
        raise UsageError(f"a name is given twice: {', '.join(names)}")
    if not 1 <= args.days <= 3650:
        raise UsageError(f"--days {args.days}: expected 1..3650")
    ca, issued = issue_fleet(
        args.out,
        robots=args.robots,
        servers=args.servers,
        names=args.names,
        hosts=tuple(args.host) if args.host else DEFAULT_HOSTS,
        days=args.days,
    )
    for item in issued:
        sys.stdout.write(f"{item.name}: {item.cert} {item.key}\n")
    sys.stdout.write(f"CA: {ca.cert} (keep {ca.key} off the robots)\n")
    if args.acl is not None:
        write_fleet_acl(args.acl, args.robots, args.servers)
        sys.stdout.write(f"ACL: {args.acl}\n")
    if args.json:
        emit_json(
            {
                "verb": "certs",
                "ca": str(ca.cert),
                "issued": {i.name: [str(i.cert), str(i.key)] for i in issued},
                "acl": None if args.acl is None else str(args.acl),
            }
        )
    return 0
