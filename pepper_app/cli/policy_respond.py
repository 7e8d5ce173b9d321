r"""`pepper-app policy respond`: the policy's answer to each line of a file (or stdin).

Examples::

    printf 'I just got back from Lisbon!\nfood\tMy favourite cafe closed.\n' \
        | pepper-app policy respond --json
    pepper-app policy respond --policy rules --input lines.txt
    pepper-app policy respond --model runs/ppo --input lines.txt

Each input line is a user utterance, or `topic<TAB>utterance`; without a topic
the nearest one (MiniLM similarity to the topic names) is used. The text model
reads the person's affect from the words, as it does live. Lines are answered
independently (no history). One JSON object per line comes out, with `user`,
`topic`, `emotion` (the mood the policy was given), `response`, `candidates`
(best first, with the ranking's score), `source`, `latency_ms` and `rejected`
(safety rejections); `--json` adds a summary line last.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pepper_app.core.errors import DataError, UsageError

if TYPE_CHECKING:
    from pepper_app.policy.responder import Responder


def add_policy_arguments(parser: argparse.ArgumentParser) -> None:
    """--policy, --lm, --model, --candidates, --seed, --config (shared with `chat`)."""
    parser.add_argument(
        "--policy", choices=("gpt", "rules"), help="response policy (default: [policy] kind)"
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--lm", metavar="ID_OR_DIR", help="language model for the GPT policy")
    group.add_argument(
        "--model",
        type=Path,
        metavar="DIR",
        help="a `policy train` output (checkpoint.json) or a model directory",
    )
    parser.add_argument("--candidates", type=int, help="candidates sampled per turn")
    parser.add_argument("--seed", type=int, default=0, help="sampling seed")
    parser.add_argument("--config", type=Path, help="TOML config whose [policy] table is used")


def add_parser(sub: Any) -> None:
    """Register `pepper-app policy respond` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "respond",
        help="answer each line of a file or stdin with the policy (JSON lines)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_policy_arguments(parser)
    parser.add_argument("--input", type=Path, help="utterances, one per line (default: stdin)")
    parser.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    parser.set_defaults(handler=run)


def _model_lm(model: Path) -> str:
    from pepper_app.policy.checkpoint import model_lm_dir

    lm = model_lm_dir(model)
    if lm is None:
        raise UsageError(
            f"--model {model}: neither a `policy train` output (checkpoint.json) "
            "nor a model directory (config.json)"
        )
    return lm


def build_responder(args: argparse.Namespace, *, keep_history: bool) -> Responder:
    """The policy the arguments name, with the text model reading affect and topics."""
    from dataclasses import replace

    from pepper_app.policy.responder import make_responder
    from pepper_app.session.app_config import load_config

    if args.config is not None and not args.config.is_file():
        raise UsageError(f"--config {args.config}: no such file (expected a TOML file)")
    lm = _model_lm(args.model) if args.model is not None else args.lm
    if lm is not None and args.policy == "rules":
        raise UsageError("--lm/--model choose the GPT policy: not with --policy rules")
    policy_config = replace(load_config(args.config).policy, personalise=False)
    if lm is not None:
        policy_config = replace(policy_config, kind="gpt", lm=lm)
    elif args.policy is not None:
        policy_config = replace(policy_config, kind=args.policy)
    if args.candidates is not None:
        policy_config = replace(policy_config, candidates=args.candidates)
    policy_config.validate()
    return make_responder(policy_config, seed=args.seed, keep_history=keep_history)


def run(args: argparse.Namespace) -> int:
    """Print the policy's response to each context line of the input.

    Args:
        args: the parsed command line of `pepper-app policy respond`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: `--model` or `--config` does not name what it should.
        DataError: the input cannot be read, is not UTF-8 (the line named), holds
            no utterance, or names an unknown topic.
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    from pepper_app.cli.output import emit_json
    from pepper_app.policy.responder import ReplyTally
    from pepper_app.policy.utterance_lines import utterances

    if args.input is not None and not args.input.is_file():
        raise UsageError(f"--input {args.input}: no such file (expected one utterance a line)")
    if args.input is not None:
        try:
            data = args.input.read_bytes()
        except OSError as exc:
            raise DataError(f"--input {args.input}: cannot read it ({exc})") from exc
        lines = utterances(data, f"--input {args.input}")
    else:
        buffer = getattr(sys.stdin, "buffer", None)
        # A text stream without bytes underneath: its lone surrogates (undecodable
        # bytes kept by surrogateescape) come back as bytes that are not UTF-8.
        data = (
            buffer.read()
            if buffer is not None
            else sys.stdin.read().encode("utf-8", "surrogatepass")
        )
        lines = utterances(data, "stdin")
    responder = build_responder(args, keep_history=False)
    tally = ReplyTally()
    for topic, text in lines:
        reply = responder.answer(text, topic)
        tally.add(reply)
        sys.stdout.write(json.dumps(reply.to_json(), ensure_ascii=False) + "\n")
        sys.stdout.flush()
    if args.json:
        emit_json({"policy": responder.policy.name, **tally.to_dict()})
    return 0
