"""`pepper-app router`: run a zenoh router (TLS and access control from its JSON5 config).

Examples:
  pepper-app router                                   # loopback, tcp/127.0.0.1:7447
  pepper-app router --config router.json5
  pepper-app router --config router.json5 --listen tls/0.0.0.0:7447

The eclipse-zenoh wheel has no `zenohd`; this process opens zenoh in router
mode, which routes, authenticates and enforces `access_control` the same way
(plugins are not loaded). The official `zenohd` of zenoh 1.x reads the same
file where plugins are wanted. A listen endpoint that leaves the machine without
TLS is refused unless --insecure. Runs until Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pepper_app.core.errors import UsageError


def add_parser(sub: Any) -> None:
    """Register `pepper-app router` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "router",
        help="run a zenoh router between robots and model servers",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n", 2)[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", type=Path, metavar="FILE.json5", help="zenoh JSON5 config")
    parser.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help="endpoint (replaces the file's)"
    )
    parser.add_argument(
        "--insecure", action="store_true", help="accept a non-loopback endpoint without TLS"
    )
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Run a zenoh router on its JSON5 config until Ctrl-C or `--duration`.

    Args:
        args: the parsed command line of `pepper-app router`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: `--config` is missing or `--duration` <= 0.
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    if args.config is not None and not args.config.is_file():
        raise UsageError(f"--config {args.config}: no such file (expected a JSON5 file)")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration {args.duration}: expected a number of seconds > 0")
    from pepper_app.cli.foreground import Foreground
    from pepper_app.cli.output import emit_json
    from pepper_app.serve.router import Router, router_config

    config = router_config(args.config, listen=tuple(args.listen or ()), insecure=args.insecure)
    router = Router(config)
    with Foreground() as foreground:
        endpoints = router.endpoints()
        foreground.serve(
            f"zenoh router on {', '.join(endpoints)} (zid {router.zid})",
            router.close,
            args.duration,
        )
    served = foreground.served_s
    sys.stdout.write(f"router stopped after {served:.1f} s\n")
    if args.json:
        emit_json(
            {"verb": "router", "zid": router.zid, "endpoints": list(endpoints), "served_s": served}
        )
    return 0
