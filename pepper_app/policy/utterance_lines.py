"""Typed utterances as the policy may read them: UTF-8 text, one a line, with an optional topic.

`utterances(data, where)` is what `policy respond` answers: the bytes decoded
as UTF-8 (a byte that is not is a `DataError` naming its line, so no undecodable
text reaches the tokenizers, which reject surrogates), each non-blank line read
as `topic<TAB>utterance` or just the utterance. `is_text` tells a line typed in
a terminal (`chat`) that holds undecodable bytes.
"""

from __future__ import annotations

from pepper_app.core.errors import DataError
from pepper_app.policy.vocabulary import TOPICS


def parse_line(line: str, number: int) -> tuple[str | None, str]:
    """(topic or None, utterance) of one input line `topic<TAB>utterance` or `utterance`.

    Raises:
        DataError: the topic is not one of TOPICS.
    """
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


def utterances(data: bytes, where: str) -> list[tuple[str | None, str]]:
    """(topic or None, utterance) for each non-blank line of `data`.

    Raises:
        DataError: a byte that is not UTF-8, an unknown topic (the line named), or
            no utterance at all.
    """
    lines = [
        parse_line(text, n) for n, text in enumerate(utf8_lines(data, where), 1) if text.strip()
    ]
    if not lines:
        raise DataError("no utterances to answer: expected one utterance a line")
    return lines


def is_text(line: str) -> bool:
    """Whether `line` is text: it has no lone surrogate (a byte the decoder could not read)."""
    try:
        line.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True
