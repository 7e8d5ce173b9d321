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
    if (model / "checkpoint.json").is_file():
        from pepper_app.policy.checkpoint import POLICY_DIR

        return str(model / POLICY_DIR)
    if (model / "config.json").is_file():
        return str(model)
    raise UsageError(
        f"--model {model}: neither a `policy train` output (checkpoint.json) "
        "nor a model directory (config.json)"
    )


def build_responder(args: argparse.Namespace, *, keep_history: bool) -> Responder:
    """The policy the arguments name, with the text model reading affect and topics."""
    from dataclasses import replace

    from pepper_app.affect.text import TextAffectModel
    from pepper_app.policy.coherence import embed
    from pepper_app.policy.factory import build_policy
    from pepper_app.policy.responder import Responder, text_affect_reader, topic_guesser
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
    text_model = TextAffectModel.load_default()
    policy = build_policy(policy_config, seed=args.seed, user_id="cli", text_model=text_model)
    return Responder(
        policy,
        read_affect=text_affect_reader(text_model) if policy_config.kind == "gpt" else None,
        guess_topic=topic_guesser(embed),
        keep_history=keep_history,
    )


def parse_line(line: str, number: int) -> tuple[str | None, str]:
    """(topic or None, utterance) of one input line `topic<TAB>utterance` or `utterance`.

    Raises:
        DataError: the topic is not one of TOPICS.
    """
    from pepper_app.policy.vocabulary import TOPICS

    if "\t" not in line:
        return None, line.strip()
    topic, text = line.split("\t", 1)
    topic = topic.strip()
    if topic not in TOPICS:
        raise DataError(
            f"input line {number}: topic {topic!r} is not one of {', '.join(TOPICS)} "
            "(expected 'topic<TAB>utterance' or just the utterance)"
        )
    return topic, text.strip()


def utf8_lines(data: bytes, where: str) -> list[str]:
    """`data` decoded as UTF-8 and split into lines.

    Args:
        data: the bytes of a file or of stdin.
        where: what a `DataError` names (`stdin`, `--input FILE`).

    Raises:
        DataError: a byte that is not UTF-8, named with its line, so that no
            undecodable text reaches the tokenizers (which reject surrogates).
    """
    try:
        return data.decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise DataError(
            f"{where}: line {line}: byte {data[exc.start]:#04x} is not UTF-8: "
            "expected UTF-8 text, one utterance a line"
        ) from None


def is_text(line: str) -> bool:
    """Whether `line` is text: it has no lone surrogate (a byte the decoder could not read)."""
    try:
        line.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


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
    from pepper_app.policy.quality import percentile

    if args.input is not None and not args.input.is_file():
        raise UsageError(f"--input {args.input}: no such file (expected one utterance a line)")
    if args.input is not None:
        try:
            data = args.input.read_bytes()
        except OSError as exc:
            raise DataError(f"--input {args.input}: cannot read it ({exc})") from exc
        raw = utf8_lines(data, f"--input {args.input}")
    else:
        buffer = getattr(sys.stdin, "buffer", None)
        # A text stream without bytes underneath: its lone surrogates (undecodable
        # bytes kept by surrogateescape) come back as bytes that are not UTF-8.
        data = (
            buffer.read()
            if buffer is not None
            else sys.stdin.read().encode("utf-8", "surrogatepass")
        )
        raw = utf8_lines(data, "stdin")
    lines = [(parse_line(text, n), n) for n, text in enumerate(raw, 1) if text.strip()]
    if not lines:
        raise DataError("no utterances to answer: expected one utterance a line")
    responder = build_responder(args, keep_history=False)
    latencies: list[float] = []
    rejected = 0
    sources: dict[str, int] = {}
    for (topic, text), _ in lines:
        reply = responder.answer(text, topic)
        latencies.append(reply.latency_ms)
        rejected += len(reply.rejected)
        kind = reply.source.split("(", 1)[0]
        sources[kind] = sources.get(kind, 0) + 1
        sys.stdout.write(json.dumps(reply.to_json(), ensure_ascii=False) + "\n")
        sys.stdout.flush()
    if args.json:
        emit_json(
            {
                "policy": responder.policy.name,
                "answered": len(latencies),
                "latency_p50_ms": round(percentile(latencies, 50), 2),
                "latency_p95_ms": round(percentile(latencies, 95), 2),
                "safety_rejections": rejected,
                "sources": sources,
            }
        )
    return 0
