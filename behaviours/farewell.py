"""Farewell: say goodbye; the session's last words, whoever is still there."""

from typing import Any

from py_trees.common import Status

from behaviours.base import ports
from behaviours.speech import SpeakingLeaf
from pepper_app.core.conversation import EndReason


class Farewell(SpeakingLeaf, register=False):
    """Say goodbye and end the conversation as complete; RUNNING while speaking.

    FAILURE at once when the robot is disconnected (nobody to say it to).

    Args:
        name: the node's name in the tree.
        text: the goodbye line.
        gesture: the animation played with it.
    """

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports()

    def __init__(
        self,
        name: str,
        text: str = "Thank you for talking with me. Goodbye!",
        gesture: str = "bow",
        **kwargs: Any,
    ) -> None:
        super().__init__(name=name, **kwargs)
        self.text = text
        self.gesture = gesture

    def begin(self) -> Status | None:
        if not self.services.robot.is_connected:
            self.feedback_message = "robot disconnected: no goodbye"
            return Status.FAILURE
        self.services.conversation.end(EndReason.COMPLETE)
        self.start_speech(self.text, gesture=self.gesture)
        self.feedback_message = "saying goodbye"
        return None

    def step(self) -> Status:
        return self.speech_step()
