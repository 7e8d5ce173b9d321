"""`pepper-app run`: hold one whole conversation, on the simulator or a real Pepper.

Examples:
  pepper-app run --backend sim
  pepper-app run --backend sim --persona skeptic --turns 8 --seed 3 --json
  pepper-app run --tree baseline --persona introvert --db runs/study.sqlite
  pepper-app run --tree session --participant P07 --db runs/study.sqlite
  pepper-app run --tree my_tree.xml --record runs/demo.rrd --viewer
  pepper-app run --backend sim --lm pepper_app/policy/models/tiny-gpt
  pepper-app run --backend sim --policy remote --remote tcp/127.0.0.1:7447
  pepper-app run --backend naoqi --url tcps://192.168.1.10:9503 --user nao --token SECRET
  pepper-app run --backend naoqi --url tcp://192.168.1.10:9559 --sessions 0   # all day

The transcript streams as the session runs (who said what, the estimated affect,
the reward); a summary follows (turns, mean valence, mean reward, the rerun
recording and the session database). By default the clock is virtual (the
simulator runs as fast as it can); --realtime uses the wall clock, and a real
robot always does. The robot answers with the [policy] kind (--policy gpt|rules;
--lm picks the GPT's language model); the baseline tree always uses the rules.
Sessions are appended to runs/sessions.sqlite unless --db is given; the
recording goes to runs/<tree>-<persona>-<time>.rrd unless --record.
Exit status: 0 when the conversation ended normally (completed, the person
left, nobody came), 4 when the robot, a served model ([remote] away_limit_s) or
a required bus peer ([bus] peer_wait_s) was lost, 2 for bad arguments or config.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from pepper_app.core.errors import UsageError

if TYPE_CHECKING:
    from pepper_app.session.app_config import AppConfig
    from pepper_app.session.assembly import LaunchOptions
    from pepper_app.session.run_request import RunRequest
    from pepper_app.session.runtime import SessionSummary

BACKENDS = ("sim", "naoqi")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def _sessions(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} must be 0 (until Ctrl-C) or more")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 0 <= value < 2**32:
        raise argparse.ArgumentTypeError(f"{value} must be in [0, 2^32)")
    return value


def add_parser(sub: Any) -> None:
    """Register `pepper-app run` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "run",
        help="hold one conversation (simulator by default) and record it",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n", 2)[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--backend", choices=BACKENDS, help="robot backend (default: sim)")
    parser.add_argument(
        "--tree", metavar="NAME|PATH", help="tree name (session, baseline) or XML file"
    )
    parser.add_argument("--turns", type=_positive_int, metavar="N", help="turn budget")
    parser.add_argument(
        "--sessions",
        type=_sessions,
        metavar="N",
        help="hold N conversations one after another, models loaded once (0: until Ctrl-C)",
    )
    parser.add_argument("--seed", type=_seed, metavar="N", help="seed (policy and simulator)")
    parser.add_argument("--persona", metavar="NAME", help="simulated person (sim backend only)")
    parser.add_argument(
        "--participant",
        metavar="ID",
        help="user id the policy personalises for (default: the perceived person's id)",
    )
    parser.add_argument("--record", type=Path, metavar="FILE.rrd", help="rerun recording")
    parser.add_argument("--no-record", action="store_true", help="keep no rerun recording (faster)")
    parser.add_argument("--db", type=Path, metavar="FILE.sqlite", help="session database")
    parser.add_argument("--config", type=Path, metavar="FILE.toml", help="configuration file")
    parser.add_argument("--realtime", action="store_true", help="run on the wall clock")
    parser.add_argument("--viewer", action="store_true", help="spawn the rerun viewer")
    parser.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    parser.add_argument(
        "--policy",
        choices=("gpt", "rules", "remote"),
        help="response policy (default: [policy] kind); remote: a `pepper-app serve policy`",
    )
    parser.add_argument(
        "--remote",
        metavar="ENDPOINT",
        help="served policy endpoint, e.g. tcp/127.0.0.1:7447 (implies --policy remote)",
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="accept a non-loopback --remote endpoint without TLS",
    )
    parser.add_argument(
        "--lm", metavar="ID_OR_DIR", help="language model for the GPT policy (implies gpt)"
    )
    parser.add_argument("--url", help="NAOqi URL, e.g. tcp://IP:9559 or tcps://IP:9503")
    parser.add_argument("--user", help="NAOqi 2.9 user name")
    parser.add_argument("--token", help="NAOqi 2.9 token (password)")
    parser.add_argument(
        "--quiet", action="store_true", help="do not stream the transcript, only the summary"
    )
    parser.set_defaults(handler=run)


def _check_args(args: argparse.Namespace, backend: str) -> None:
    if args.record is not None and args.no_record:
        raise UsageError("--record and --no-record contradict each other: give one")
    if args.record is not None and args.record.suffix != ".rrd":
        raise UsageError(f"--record {args.record}: expected a file name ending in .rrd")
    if args.db is not None and args.db.exists() and not args.db.is_file():
        raise UsageError(f"--db {args.db}: not a file (expected an SQLite database file)")
    if args.lm is not None and args.policy == "rules":
        raise UsageError("--lm chooses the GPT policy: it cannot be combined with --policy rules")
    if args.remote is not None and args.policy not in (None, "remote"):
        raise UsageError(f"--remote chooses the served policy: not --policy {args.policy}")
    if args.remote is not None and args.lm is not None:
        raise UsageError("--lm is for an in-process GPT policy; a served one has its own")
    if backend != "sim" and args.persona is not None:
        raise UsageError(f"--persona is for the sim backend (this run uses {backend})")
    for flag in ("url", "user", "token"):
        if backend != "naoqi" and getattr(args, flag) is not None:
            raise UsageError(f"--{flag} is for the naoqi backend (this run uses {backend})")


def _request(args: argparse.Namespace, backend: str) -> RunRequest:
    from pepper_app.session.run_request import RunRequest

    return RunRequest(
        backend=backend,
        tree=args.tree,
        turns=args.turns,
        seed=args.seed,
        user_id=args.participant,
        realtime=args.realtime,
        policy=args.policy,
        remote=args.remote,
        lm=args.lm,
        insecure=args.insecure,
        persona=args.persona,
        url=args.url,
        user=args.user,
        token=args.token,
        record=args.record,
        no_record=args.no_record,
        db=args.db,
        viewer=args.viewer,
    )


def run(args: argparse.Namespace) -> int:
    """Hold one conversation with the configured backend, tree and policy.

    Args:
        args: the parsed command line of `pepper-app run`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: contradicting or malformed options (`--record`, `--db`).
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    from pepper_app.cli.output import emit_json
    from pepper_app.session.app_config import load_config
    from pepper_app.session.assembly import run_session
    from pepper_app.session.run_request import prepare_run
    from pepper_app.session.summary_text import session_text

    if args.config is not None and not args.config.is_file():
        raise UsageError(f"--config {args.config}: no such file (expected a TOML file)")
    config = load_config(args.config)
    backend = args.backend or config.backend
    _check_args(args, backend)
    config, options = prepare_run(config, _request(args, backend))
    out = None if args.quiet else sys.stdout
    if args.sessions is not None:
        return _run_many(config, options, args, out)
    summary = run_session(config, options, out=out)
    sys.stdout.write(session_text(summary))
    if args.json:
        emit_json(summary.to_dict())
    return summary.exit_code


def _run_many(
    config: AppConfig, options: LaunchOptions, args: argparse.Namespace, out: TextIO | None
) -> int:
    """`--sessions N`: the lobby loop, one summary line per session and a total."""
    from pepper_app.cli.output import emit_json
    from pepper_app.session.lobby import run_sessions
    from pepper_app.session.summary_text import lobby_session_line, lobby_text

    def line(s: SessionSummary) -> None:
        sys.stdout.write(lobby_session_line(s))
        sys.stdout.flush()

    lobby = run_sessions(config, options, args.sessions, out=out, on_session=line)
    sys.stdout.write(lobby_text(lobby, str(options.db or config.output.db or "runs/")))
    if lobby.interrupted:
        sys.stderr.write("pepper-app run: interrupted\n")
    if args.json:
        emit_json(lobby.to_dict())
    return lobby.exit_code
