"""The one writer of every `MODEL_CARD.md`: a title, a lead, `## ` sections, a footer.

Every trained artefact of the project (the embedded LM, the PPO policy, the text
affect model, the affect fusion) carries a card in its directory saying what it
was trained on, how, and how well it does. The cards differ in content only;
their shape is one: ``# title``, a lead paragraph (or bullet list), then
``## heading`` sections each followed by a blank line and its body, then an
optional footer (a date, a reproduce line). `bullets` and `table` render the two
kinds of body the cards share. The file is replaced whole or not at all
(`pepper_app.core.atomic.write_text`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from pepper_app.core.atomic import write_text

MODEL_CARD = "MODEL_CARD.md"


@dataclass(frozen=True)
class CardSection:
    """One ``## heading`` of a model card and its Markdown body."""

    heading: str
    body: str


def bullets(items: Iterable[str]) -> str:
    """A Markdown bullet list, one ``- item`` line per item (continuations kept)."""
    return "\n".join(f"- {item}" for item in items)


def table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A Markdown table: `header`, its rule, and one line per row of cells."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def render_model_card(
    title: str, lead: str, sections: Sequence[CardSection] = (), *, footer: str = ""
) -> str:
    """The card's Markdown text: blocks separated by one blank line, ending in a newline."""
    blocks = [f"# {title}", lead.strip("\n")]
    blocks += [f"## {s.heading}\n\n{s.body.strip(chr(10))}" for s in sections]
    if footer.strip():
        blocks.append(footer.strip("\n"))
    return "\n\n".join(blocks) + "\n"


def write_model_card(
    out_dir: Path,
    title: str,
    lead: str,
    sections: Sequence[CardSection] = (),
    *,
    footer: str = "",
) -> Path:
    """Write `out_dir`/MODEL_CARD.md (atomically) and return its path.

    Args:
        out_dir: the artefact's directory (it must exist).
        title: the card's ``#`` heading, without the ``# ``.
        lead: what the artefact is, before the first section.
        sections: the ``##`` sections in order.
        footer: text after the last section (a date, how to load it); none when empty.
    """
    path = out_dir / MODEL_CARD
    write_text(path, render_model_card(title, lead, sections, footer=footer))
    return path
