"""Greet: say hello (with a wave) to the person who just arrived."""

from typing import Any

from py_trees.common import Status

from behaviours.base import ports
from behaviours.speech import SpeakingLeaf


class Greet(SpeakingLeaf, register=False):
    """Say hello with a gesture; RUNNING while speaking, SUCCESS once it is said.

    Args:
        name: the node's name in the tree.
        text: the greeting.
        gesture: the animation played with it.
    """

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports()

    def __init__(
        self,
        name: str,
        text: str = "Hello! I am Pepper. It is nice to meet you.",
        gesture: str = "hey",
        **kwargs: Any,
    ) -> None:
        super().__init__(name=name, **kwargs)
        self.text = text
        self.gesture = gesture

    def begin(self) -> Status | None:
        self.start_speech(self.text, gesture=self.gesture)
        self.feedback_message = "greeting"
        return None

    def step(self) -> Status:
        return self.speech_step()
