"""Leaves that make the robot speak: say, then RUNNING until its SpeechDone arrives.

If the leaf is stopped mid-sentence (a guard pre-empted the turn), `terminate`
stops the speech, so a robot never talks to someone who walked away.

The first robot utterance after the person's words arrived in a turn (Listen
writes `heard_at_s` into the turn's extras) records `first_word_s`, how long
the person waited for the robot to start answering, on the session clock.
"""

from __future__ import annotations

from typing import Any

from py_trees.common import Status

from behaviours.base import PepperLeaf
from hardware.errors import RobotError
from hardware.robot import BodyLanguage
from pepper_app.core.conversation import Said
from pepper_app.core.events import SpeechDone


class SpeakingLeaf(PepperLeaf):
    """Abstract: `start_speech(text)` in `begin`, then `speech_step()` until done."""

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name=name, **kwargs)
        self._speech_mark: int | None = None
        self._speech_started = 0.0
        self._speech_text = ""

    def start_speech(
        self,
        text: str,
        *,
        gesture: str | None = None,
        animated: bool = True,
        body_language: BodyLanguage = "contextual",
        history: bool = True,
    ) -> None:
        """Start saying `text` (after `gesture`, when given).

        Args:
            text: what to say.
            gesture: one of `hardware.robot.GESTURES`, started just before.
            animated: animated speech (the backend's own gestures while speaking).
            body_language: the animated speech's mode.
            history: whether the line joins the dialogue history the policy reads
                (a filler does not); it is in the transcript either way.

        Raises:
            RobotError: the robot refused (the leaf fails, `PepperLeaf.update`).
        """
        robot = self.services.robot
        self._speech_mark = self.perception.mark()
        self._speech_started = self.now()
        self._speech_text = text
        if gesture is not None:
            robot.gesture(gesture)
        robot.say(text, animated=animated, body_language=body_language)
        conversation = self.services.conversation
        if history:
            conversation.say(self._speech_started, "robot", text)
        else:
            conversation.note(Said(self._speech_started, "robot", text))
        draft = conversation.draft
        if draft is not None and "heard_at_s" in draft.extras:
            waited = self._speech_started - draft.extras["heard_at_s"]
            draft.extras.setdefault("first_word_s", waited)

    @property
    def speaking(self) -> bool:
        return self._speech_mark is not None

    def forget_speech(self) -> None:
        """Stop waiting for the speech in progress, without stopping it.

        For a leaf starting over after a lost link: the robot dropped what it was
        saying, and its SpeechDone may never come.
        """
        self._speech_mark = None

    def speech_step(self) -> Status:
        """RUNNING until SpeechDone (or the speech timeout); SUCCESS when finished."""
        if self._speech_mark is None:
            return Status.SUCCESS
        done = self.perception.since(self._speech_mark, SpeechDone)
        elapsed = self.now() - self._speech_started
        if done:
            self._speech_mark = None
            return Status.SUCCESS
        if elapsed > self.services.settings.speech_timeout_s:
            self._speech_mark = None
            self.feedback_message = f"no SpeechDone after {elapsed:.1f} s; going on"
            return Status.SUCCESS
        self.feedback_message = f"saying {_short(self._speech_text)!r} ({elapsed:.1f} s)"
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self._speech_mark is not None:
            self._speech_mark = None
            try:
                self.services.robot.stop()
            except RobotError as exc:
                self.feedback_message = f"could not stop speech: {exc}"


def _short(text: str, limit: int = 40) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"
