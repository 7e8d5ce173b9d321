"""`pepper-app serve`: host the policy or the affect model for several robots over zenoh.

Examples:
  pepper-app serve policy                                   # loopback, tcp/127.0.0.1:7447
  pepper-app serve policy --config serve.toml --listen tls/0.0.0.0:7447
  pepper-app serve affect --listen tcp/127.0.0.1:7448
  pepper-app serve policy --connect tls/router.lab:7447     # behind `pepper-app router`
  pepper-app serve status --connect tcp/127.0.0.1:7447 --json

A robot uses a served model with `[policy] remote = "tcp/HOST:7447"` (or
`pepper-app run --policy remote --remote tcp/HOST:7447`) and `[affect] remote`.
A listen or connect endpoint that leaves the machine without TLS is refused
unless --insecure. The server runs until Ctrl-C or SIGTERM; the policy server
saves every held user before it exits. Exit status: 0 after a clean stop, 2 for
bad arguments or config (an exposed plain endpoint included), 3 for a model
that cannot load.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pepper_app.core.errors import UsageError


def add_parser(sub: Any) -> None:
    """Register `pepper-app serve` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "serve",
        help="serve the policy or affect model over zenoh; serve status lists what is alive",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n", 2)[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("what", choices=("policy", "affect", "status"), help="what to serve")
    parser.add_argument("--config", type=Path, metavar="FILE.toml", help="serve.toml")
    parser.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help="zenoh endpoint to listen on"
    )
    parser.add_argument(
        "--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint (a router) to join"
    )
    parser.add_argument(
        "--insecure", action="store_true", help="accept a non-loopback endpoint without TLS"
    )
    parser.add_argument("--seed", type=int, default=0, help="sampling seed of the policy server")
    parser.add_argument("--policy", choices=("gpt", "rules"), help="served policy kind")
    parser.add_argument("--lm", metavar="ID_OR_DIR", help="language model of the GPT policy")
    parser.add_argument("--no-batching", action="store_true", help="answer requests one by one")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    parser.set_defaults(handler=run)


def _config(args: argparse.Namespace) -> Any:
    from dataclasses import replace

    from pepper_app.serve.config import load_serve_config

    if args.config is not None and not args.config.is_file():
        raise UsageError(f"--config {args.config}: no such file (expected a TOML file)")
    config = load_serve_config(args.config)
    changes: dict[str, Any] = {}
    if args.listen:
        changes["listen"] = tuple(args.listen)
    if args.connect:
        changes["connect"] = tuple(args.connect)
        if not args.listen:
            changes["listen"] = ()
    if args.insecure:
        changes["insecure"] = True
    if args.no_batching:
        changes["batching"] = False
    config = config.with_serve(**changes)
    policy = config.policy
    if args.lm is not None:
        policy = replace(policy, kind="gpt", lm=args.lm)
    elif args.policy is not None:
        policy = replace(policy, kind=args.policy)
    policy.validate()
    return replace(config, policy=policy)


def run(args: argparse.Namespace) -> int:
    """Host the policy or affect service over zenoh until Ctrl-C or `--duration`.

    Args:
        args: the parsed command line of `pepper-app serve`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: `--config` is missing or `--duration` <= 0.
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration {args.duration}: expected a number of seconds > 0")
    config = _config(args)
    if args.what == "status":
        return _status(config, args)
    from pepper_app.cli.foreground import Foreground
    from pepper_app.cli.output import emit_json
    from pepper_app.serve import start_affect_server, start_policy_server

    if args.what == "policy":
        server, service = start_policy_server(config, seed=args.seed)
    else:
        server, service = start_affect_server(config)

    def stop() -> dict[str, Any]:
        if args.what == "policy":
            service.save_all()
            if service.batcher is not None:
                service.batcher.close()
        status = server.status()
        server.close()
        return status

    with Foreground() as foreground:
        endpoints = ", ".join(server.endpoints()) or ", ".join(config.serve.connect)
        status = foreground.serve(
            f"serving {args.what} on {endpoints} (zid {server.zid})", stop, args.duration
        )
    served = foreground.served_s
    sys.stdout.write(
        f"{args.what} server stopped after {served:.1f} s ({status['requests']} requests)\n"
    )
    if args.json:
        emit_json({"verb": "serve", "what": args.what, "served_s": round(served, 3), **status})
    return 0


def _status(config: Any, args: argparse.Namespace) -> int:
    from pepper_app.cli.output import emit_json
    from pepper_app.serve.status import fleet_status, status_text

    endpoints = config.serve.connect or config.serve.listen
    report = fleet_status(endpoints, config)
    sys.stdout.write(status_text(report))
    if args.json:
        emit_json({"verb": "serve", "what": "status", **report})
    return 0
