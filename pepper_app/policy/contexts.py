"""The prompts PPO trains and evaluates on: the shipped corpus or MELD, by a spec string.

`corpus` is the shipped dialogue corpus (its training split, or the held-out split
for evaluation); `meld:DIR` is MELD's train (or dev) utterances in DIR as the
user's line, the previous utterance as the robot's turn before it.

A prompt style says how the exchange is written, as the live policy prompts the
same LM (`pepper_app.policy.gpt.prompt_style`): "corpus" in the corpus's own
format (the embedded GPT was pre-trained on it), "fewshot" after the few-shot
prefix a pre-trained base is prompted with (`pepper_app.policy.prompting`), so
that PPO tunes the base on the prompts it answers live.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from pepper_app.core.errors import UsageError

if TYPE_CHECKING:
    from pepper_app.core.dialogue import DialogueTurn, PolicyContext

PROMPT_STYLES: tuple[str, ...] = ("corpus", "fewshot")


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


def load_contexts(spec: str, *, held_out: bool, style: str = "corpus") -> list[str]:
    """Prompts in `style` (`PROMPT_STYLES`): the training split, or the held-out one for eval.

    Raises:
        UsageError: `spec` is malformed or `style` unknown.
    """
    from pepper_app.core.dialogue import DialogueTurn
    from pepper_app.policy.prompting import FEWSHOT_PREFIX, fewshot_turn, format_prompt

    if style not in PROMPT_STYLES:
        raise UsageError(f"prompt style {style!r}: expected one of {', '.join(PROMPT_STYLES)}")
    kind, directory = parse_contexts(spec)
    if kind == "corpus":
        from pepper_app.policy.corpus import load_corpus

        exchanges = load_corpus(split="held_out" if held_out else "train")
        if style == "fewshot":
            return [FEWSHOT_PREFIX + fewshot_turn(e.context()) for e in exchanges]
        return [e.prompt() for e in exchanges]
    from pepper_app.affect.meld import dialogue_contexts, load_meld, split_path

    assert directory is not None
    utterances = load_meld(split_path(directory, "dev" if held_out else "train"))
    previous = dialogue_contexts(utterances, 1)
    out: list[str] = []
    for u, before in zip(utterances, previous, strict=True):
        history = tuple(DialogueTurn("robot", text) for text in before)
        if style == "fewshot":
            out.append(FEWSHOT_PREFIX + fewshot_turn(_labelled(u.text, u.emotion, history)))
        else:
            out.append(format_prompt("chat", u.text, u.emotion, history))
    return out


def _labelled(text: str, emotion: str, history: tuple[DialogueTurn, ...]) -> PolicyContext:
    """A context whose fused affect is the labelled emotion, certain (as corpus exchanges)."""
    from pepper_app.affect.circumplex import CIRCUMPLEX
    from pepper_app.core.affect_types import EMOTIONS, Affect, FusedAffect
    from pepper_app.core.dialogue import PolicyContext

    probs = tuple(1.0 if e == emotion else 0.0 for e in EMOTIONS)
    valence, arousal = CIRCUMPLEX[emotion]
    affect = FusedAffect(fused=Affect(probs, valence, arousal, 1.0, "label"))
    return PolicyContext(
        user_id="meld", topic="chat", user_text=text, history=history, affect=affect
    )
