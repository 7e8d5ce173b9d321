"""`pepper-app chat`: talk to the robot's policy in a terminal, as the person.

Example::

    pepper-app chat                    # the embedded GPT policy
    pepper-app chat --policy rules     # the control condition
    pepper-app chat --lm gpt2 --topic travel

You type what the person says; the text model reads your affect from your words
(shown in brackets), the policy answers through the same safety cascade as a
live turn, and the conversation so far is the policy's history. A line
`/topic NAME` changes the topic (otherwise it is guessed from each line).
Ctrl-D (end of input) ends the chat; `--json` then prints a one-line summary.
"""

from __future__ import annotations

import argparse
import io
import sys
from typing import Any

from pepper_app.cli.policy_respond import add_policy_arguments
from pepper_app.core.errors import UsageError


def add_parser(sub: Any) -> None:
    """Register `pepper-app chat` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "chat",
        help="talk to the response policy in the terminal (Ctrl-D ends)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_policy_arguments(parser)
    parser.add_argument("--topic", help="the topic to keep to (default: guessed per line)")
    parser.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    parser.set_defaults(handler=run)


NOT_TEXT = "(that line is not UTF-8 text, so it was not sent; type it again)"


def _read(prompt: str) -> str | None:
    """One line typed by the person, None at end of input; never a line that is not text.

    A line holding bytes that are not UTF-8 (a terminal or pipe in another
    encoding) is refused with `NOT_TEXT` on stdout and the next line is read, so
    the policy's tokenizers only ever see text.
    """
    from pepper_app.policy.utterance_lines import is_text

    while True:
        try:
            line = input(prompt)
        except EOFError:
            return None
        if is_text(line):
            return line
        sys.stdout.write(NOT_TEXT + "\n")
        sys.stdout.flush()


def run(args: argparse.Namespace) -> int:
    """Hold a conversation with the policy on stdin/stdout until end of input.

    Args:
        args: the parsed command line of `pepper-app chat`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: an unknown `--topic`.
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    from pepper_app.cli.output import emit_json
    from pepper_app.policy.quality import percentile
    from pepper_app.policy.vocabulary import TOPICS

    if args.topic is not None and args.topic not in TOPICS:
        raise UsageError(f"--topic {args.topic!r}: expected one of {', '.join(TOPICS)}")
    if isinstance(sys.stdin, io.TextIOWrapper):
        # Undecodable bytes become lone surrogates, which `_read` refuses, instead of
        # a UnicodeDecodeError that would drop the rest of the buffered input.
        sys.stdin.reconfigure(errors="surrogateescape")
    if sys.stdin.isatty():
        import readline  # noqa: F401 - line editing for input()
    sys.stdout.write("loading the policy...\n")
    sys.stdout.flush()
    from pepper_app.cli.policy_respond import build_responder

    responder = build_responder(args, keep_history=True)
    topic: str | None = args.topic
    sys.stdout.write(f"chatting with the {responder.policy.name} policy; Ctrl-D ends\n")
    latencies: list[float] = []
    while (line := _read("you> ")) is not None:
        text = line.strip()
        if not text:
            continue
        if text.startswith("/topic"):
            name = text.removeprefix("/topic").strip()
            if name in TOPICS:
                topic = name
                sys.stdout.write(f"(topic: {topic})\n")
            else:
                sys.stdout.write(f"(topics: {', '.join(TOPICS)})\n")
            continue
        reply = responder.answer(text, topic)
        latencies.append(reply.latency_ms)
        sys.stdout.write(f"robot> {reply.response}   [{reply.emotion}, {reply.topic}]\n")
        sys.stdout.flush()
    sys.stdout.write("\n")
    if args.json:
        emit_json(
            {
                "verb": "chat",
                "policy": responder.policy.name,
                "turns": len(latencies),
                "latency_p50_ms": round(percentile(latencies, 50), 2),
                "latency_p95_ms": round(percentile(latencies, 95), 2),
            }
        )
    return 0
