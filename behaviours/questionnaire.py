"""Questionnaire: show one study questionnaire on the tablet; RUNNING until answered.

Which questionnaire is the XML attribute `questionnaire` (an id of a study
questionnaire file, e.g. `nars`, `ues_sf`). The form comes from the study's
`services.forms`; the leaf says `text`, shows the form's URL and polls for the
submitted answers, which the study stores itself. Outside a study, without a
tablet, or without an answer within `timeout_s`, the leaf succeeds without
one (the study then records those answers as missing) and says why in its
feedback message.
"""

from typing import Any

from py_trees.common import Status

from behaviours.base import ports
from behaviours.speech import SpeakingLeaf
from behaviours.tablet_forms import Form
from hardware.errors import RobotError


class Questionnaire(SpeakingLeaf, register=False):
    """Show one study questionnaire on the tablet; RUNNING until answered or timed out.

    Always SUCCESS in the end (a skipped or unanswered form is recorded as missing
    by the study); the feedback message says which. `answered` holds the raw answers.

    Args:
        name: the node's name in the tree.
        questionnaire: the study questionnaire id (e.g. "nars").
        text: what the robot says when it shows the form.
        timeout_s: how long to wait for the answers (session clock).

    Raises:
        ValueError: no `questionnaire`, or `timeout_s` <= 0 (the tree fails to load).
    """

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports()

    def __init__(
        self,
        name: str,
        questionnaire: str = "",
        text: str = "Please answer a few questions on my tablet.",
        timeout_s: float = 900.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(name=name, **kwargs)
        if not questionnaire.strip():
            raise ValueError("Questionnaire needs a questionnaire attribute (e.g. 'nars')")
        if timeout_s <= 0:
            raise ValueError(f"timeout_s={timeout_s}: expected a positive number of seconds")
        self.questionnaire = questionnaire
        self.text = text
        self.timeout_s = timeout_s
        self._form: Form | None = None
        self._started = 0.0
        self.answered: dict[str, int | None] | None = None

    def begin(self) -> Status | None:
        forms = self.services.forms
        if forms is None:
            self.feedback_message = "not in a study: skipped"
            return Status.SUCCESS
        if not self.services.robot.capabilities.tablet:
            self.feedback_message = "no tablet: skipped"
            return Status.SUCCESS
        self.answered = None
        self._form = forms.open(self.questionnaire)
        self._started = self.now()
        self.start_speech(self.text)
        self.services.robot.show_tablet(self._form.url)
        return None

    def step(self) -> Status:
        self.speech_step()
        forms = self.services.forms
        if self._form is not None and forms is not None:
            answers = forms.answers(self._form)
            if answers is not None:
                self.answered = answers
                self._hide()
                given = sum(1 for v in answers.values() if v is not None)
                self.feedback_message = f"{self.questionnaire}: {given}/{len(answers)} answered"
                return Status.SUCCESS
        waited = self.now() - self._started
        if waited >= self.timeout_s:
            self._hide()
            self.feedback_message = f"{self.questionnaire}: no answer within {self.timeout_s:.0f} s"
            return Status.SUCCESS
        self.feedback_message = f"waiting for {self.questionnaire} ({waited:.0f} s)"
        return Status.RUNNING

    def _hide(self) -> None:
        if self._form is not None:
            self._form = None
            self.services.robot.hide_tablet()

    def terminate(self, new_status: Status) -> None:
        super().terminate(new_status)
        if new_status == Status.INVALID:
            try:
                self._hide()
            except RobotError as exc:
                self.feedback_message = f"could not hide the tablet: {exc}"
