"""The prompt format the dialogue corpus and the GPT policy share, and response truncation.

A prompt is plain text so that any causal LM (the embedded model, gpt2, DialoGPT)
can continue it::

    [topic: travel] [mood: joy]
    Robot: Shall we talk about travel?
    User: I just got back from Lisbon!
    Robot:

The response is what the LM writes after the final ``Robot:``; it is cut at the
first line break and at the last complete sentence.

A pre-trained base LM (gemma-3-270m) was never taught that format, so it is
prompted few-shot instead (`fewshot_turn` after `FEWSHOT_PREFIX`): a line saying
who Pepper is, then short exchanges of different feelings in a
``Person (mood): ... / Pepper: ...`` script, then the live exchange::

    Person (happy): I just got back from Lisbon!
    Pepper:

The prefix is the same every turn, so an engine can keep its state between turns
(CTranslate2's static prompt); the examples are varied so that no one answer is
copied back.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from pepper_app.core.affect_types import EMOTIONS, FusedAffect
from pepper_app.core.dialogue import DialogueTurn, PolicyContext

ROBOT = "Robot:"
USER = "User:"
PERSON = "Person"
PEPPER = "Pepper:"
# The feeling a person line carries in the few-shot script (none for neutral).
MOODS = {
    "neutral": "",
    "joy": "happy",
    "surprise": "surprised",
    "anger": "angry",
    "sadness": "sad",
    "disgust": "disgusted",
    "fear": "scared",
}
FEWSHOT_EXAMPLES: tuple[tuple[str, str, str], ...] = (
    (
        "joy",
        "I finally finished my first marathon!",
        "Congratulations, that's huge! How do your legs feel?",
    ),
    ("sadness", "My old dog died last night.", "I'm so sorry. He was lucky to have you."),
    (
        "neutral",
        "What's your favourite season?",
        "I like autumn, all those colours. What about you?",
    ),
    (
        "anger",
        "My landlord still hasn't fixed the heating.",
        "That's really unfair, you deserve a warm home.",
    ),
    (
        "fear",
        "I have to give a speech tomorrow.",
        "That sounds nerve-racking, but I bet you'll do well.",
    ),
    (
        "surprise",
        "My brother just told me he's getting married!",
        "Wow, what news! Did you see it coming?",
    ),
)
FEWSHOT_INTRO = (
    "Pepper is a friendly social robot. In these conversations Pepper listens and answers "
    "what the person just said in one short, warm sentence that fits how they feel, "
    "sometimes with a question."
)
MAX_TURNS = 4
# Below this fused confidence the emotion tag says "neutral": a guess the fusion
# itself does not trust should not steer the response.
MIN_CONFIDENCE = 0.2

_SENTENCE_END = re.compile(r"[.!?](?:[\"')\]]*)(?=\s|$)")
_SPACES = re.compile(r"\s+")


def _clean(text: str) -> str:
    return _SPACES.sub(" ", text).strip()


def emotion_tag(affect: FusedAffect | None) -> str:
    """The user's fused emotion as the prompt's mood tag ("neutral" when unknown)."""
    if affect is None or affect.fused.confidence < MIN_CONFIDENCE:
        return "neutral"
    return affect.fused.emotion


def format_prompt(
    topic: str,
    user_text: str,
    emotion: str = "neutral",
    history: Sequence[DialogueTurn] = (),
    *,
    max_turns: int = MAX_TURNS,
) -> str:
    """The prompt for answering `user_text`, with at most `max_turns` earlier turns.

    Raises:
        ValueError: `emotion` is not one of `EMOTIONS`.
    """
    if emotion not in EMOTIONS:
        raise ValueError(f"emotion {emotion!r} is not one of {', '.join(EMOTIONS)}")
    lines = [f"[topic: {_clean(topic)}] [mood: {emotion}]"]
    recent = list(history)[-max_turns:] if max_turns > 0 else []
    for turn in recent:
        label = ROBOT if turn.speaker == "robot" else USER
        lines.append(f"{label} {_clean(turn.text)}")
    lines.append(f"{USER} {_clean(user_text)}")
    lines.append(ROBOT)
    return "\n".join(lines)


def prompt_for_context(ctx: PolicyContext, *, max_turns: int = MAX_TURNS) -> str:
    """The prompt for a live turn: topic, recent history and the fused emotion tag."""
    return format_prompt(
        ctx.topic, ctx.user_text, emotion_tag(ctx.affect), ctx.history, max_turns=max_turns
    )


def person_label(emotion: str) -> str:
    """``Person (mood):`` for a feeling, ``Person:`` for neutral.

    Raises:
        ValueError: `emotion` is not one of `EMOTIONS`.
    """
    if emotion not in EMOTIONS:
        raise ValueError(f"emotion {emotion!r} is not one of {', '.join(EMOTIONS)}")
    mood = MOODS[emotion]
    return f"{PERSON} ({mood}):" if mood else f"{PERSON}:"


def _fewshot_prefix() -> str:
    blocks = [FEWSHOT_INTRO]
    for emotion, said, answer in FEWSHOT_EXAMPLES:
        blocks.append(f"{person_label(emotion)} {said}\n{PEPPER} {answer}")
    return "\n\n".join(blocks) + "\n\n"


# The same text every turn: what a base LM reads before the live exchange.
FEWSHOT_PREFIX = _fewshot_prefix()


def fewshot_turn(ctx: PolicyContext, *, max_turns: int = MAX_TURNS) -> str:
    """The live exchange that follows `FEWSHOT_PREFIX`: recent turns, then the person's line.

    Earlier person lines carry no mood (only the current feeling is known).
    """
    recent = list(ctx.history)[-max_turns:] if max_turns > 0 else []
    lines = [
        f"{PEPPER if turn.speaker == 'robot' else PERSON + ':'} {_clean(turn.text)}"
        for turn in recent
    ]
    lines.append(f"{person_label(emotion_tag(ctx.affect))} {_clean(ctx.user_text)}")
    lines.append(PEPPER)
    return "\n".join(lines)


def training_text(prompt: str, response: str, eos: str) -> str:
    """One pretraining example: the prompt, the response, and the end-of-text token."""
    return f"{prompt} {_clean(response)}{eos}"


def has_sentence_end(text: str) -> bool:
    """Whether `text` holds a complete sentence (a ., ! or ? before a space or the end)."""
    return _SENTENCE_END.search(text) is not None


def truncate_response(text: str) -> str:
    """Cut a sampled continuation at its first line break, then after its last full sentence.

    A continuation with no sentence end at all is kept whole (stripped), so a short
    answer like "Sure" is not thrown away.
    """
    first_line = text.split("\n", 1)[0]
    for marker in (USER, ROBOT, f"{PERSON}:", f"{PERSON} (", PEPPER):
        first_line = first_line.split(marker, 1)[0]
    line = _clean(first_line)
    ends = list(_SENTENCE_END.finditer(line))
    if not ends:
        return line
    return line[: ends[-1].end()].strip()
