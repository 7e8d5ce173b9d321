"""Chat-template prompts for instruction-tuned LMs (SmolLM2-Instruct and the like).

An LM whose tokenizer carries a chat template is prompted in its own format
rather than the corpus's plain text (`pepper_app.policy.prompting`): a system turn
with the robot's persona, the topic and the person's mood, then the conversation
so far as user/assistant turns, then the generation prompt for the assistant. The
response is what the LM writes before its end-of-turn token or a line break.
"""

from __future__ import annotations

from typing import Any

from pepper_app.core.dialogue import PolicyContext
from pepper_app.policy.prompting import MAX_TURNS, emotion_tag

PERSONA = (
    "You are Pepper, a friendly social robot making small talk with a person about "
    "{topic}. They seem to feel {mood}. Answer what they just said in one or two short, "
    "warm sentences that fit their mood, and you may ask one question."
)


def uses_chat_template(tokenizer: Any) -> bool:
    """Whether `tokenizer` has a chat template to prompt with."""
    return bool(getattr(tokenizer, "chat_template", None))


def chat_prompt(tokenizer: Any, ctx: PolicyContext, *, max_turns: int = MAX_TURNS) -> str:
    """The chat-template prompt for answering `ctx` with at most `max_turns` earlier turns."""
    messages = [
        {"role": "system", "content": PERSONA.format(topic=ctx.topic, mood=emotion_tag(ctx.affect))}
    ]
    recent = list(ctx.history)[-max_turns:] if max_turns > 0 else []
    for turn in recent:
        role = "assistant" if turn.speaker == "robot" else "user"
        messages.append({"role": role, "content": turn.text})
    messages.append({"role": "user", "content": ctx.user_text})
    prompt: str = tokenizer.apply_chat_template(
        messages, tokenize=False, add_generation_prompt=True
    )
    return prompt
