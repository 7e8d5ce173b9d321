"""The prompts PPO trains and evaluates on: the shipped corpus or MELD, by a spec string.

`corpus` is the shipped dialogue corpus (its training split, or the held-out split
for evaluation); `meld:DIR` is MELD's train (or dev) utterances in DIR as the
user's line, the previous utterance as the robot's turn before it.
"""

from __future__ import annotations

from pathlib import Path

from pepper_app.core.errors import UsageError


def parse_contexts(spec: str) -> tuple[str, Path | None]:
    """'corpus' or 'meld:DIR' -> (kind, directory).

    Raises:
        UsageError: `spec` is neither.
    """
    if spec == "corpus":
        return "corpus", None
    if spec.startswith("meld:") and len(spec) > 5:
        return "meld", Path(spec[5:])
    raise UsageError(f"--contexts {spec!r}: expected 'corpus' or 'meld:DIR'")


def load_contexts(spec: str, *, held_out: bool) -> list[str]:
    """Prompts in the corpus format: the training split, or the held-out one for eval."""
    from pepper_app.core.dialogue import DialogueTurn
    from pepper_app.policy.prompting import format_prompt

    kind, directory = parse_contexts(spec)
    if kind == "corpus":
        from pepper_app.policy.corpus import load_corpus

        return [e.prompt() for e in load_corpus(split="held_out" if held_out else "train")]
    from pepper_app.affect.meld import dialogue_contexts, load_meld, split_path

    assert directory is not None
    utterances = load_meld(split_path(directory, "dev" if held_out else "train"))
    previous = dialogue_contexts(utterances, 1)
    return [
        format_prompt(
            "chat",
            u.text,
            u.emotion,
            tuple(DialogueTurn("robot", text) for text in before),
        )
        for u, before in zip(utterances, previous, strict=True)
    ]
