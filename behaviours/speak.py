"""Speak: say the chosen response (animated speech); RUNNING until it is spoken."""

from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import ports
from behaviours.speech import SpeakingLeaf
from pepper_app.core.dialogue import PolicyResponse

BODY_LANGUAGE = ("contextual", "random", "disabled")


class Speak(SpeakingLeaf, register=False):
    """Say the chosen response; RUNNING until it is spoken, then SUCCESS.

    The response is remembered by the safety filter (no repeats) and recorded as
    the turn's robot text.

    Args:
        name: the node's name in the tree.
        animated: animated speech (gestures while speaking).
        body_language: one of `BODY_LANGUAGE`.

    Raises:
        ValueError: unknown `body_language` (the tree fails to load).
    """

    INPUT_PORTS = ports(response=PortInformation(PolicyResponse, description="what to say"))
    OUTPUT_PORTS = ports()

    def __init__(
        self, name: str, animated: bool = True, body_language: str = "contextual", **kwargs: Any
    ) -> None:
        super().__init__(name=name, **kwargs)
        if body_language not in BODY_LANGUAGE:
            raise ValueError(
                f"body_language={body_language!r}: expected one of {', '.join(BODY_LANGUAGE)}"
            )
        self.animated = animated
        self.body_language = body_language

    def begin(self) -> Status | None:
        response: PolicyResponse = self.get_input("response")
        self.start_speech(
            response.text,
            animated=self.animated,
            body_language=self.body_language,  # type: ignore[arg-type]
        )
        self.services.safety.remember(response.text)
        draft = self.services.conversation.draft
        if draft is not None:
            draft.robot_text = response.text
        return None

    def step(self) -> Status:
        return self.speech_step()
