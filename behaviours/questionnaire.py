"""Questionnaire: show one study questionnaire on the tablet; RUNNING until answered.

Which questionnaire is the XML attribute `questionnaire` (an id of a study
questionnaire file, e.g. `nars`, `ues_sf`). The form comes from the study's
`services.forms`; the leaf says `text`, shows the form's URL and polls for the
submitted answers, which the study stores itself. Outside a study or without
a tablet the leaf succeeds at once. Without an answer within `timeout_s`, or
with the form unanswerable (server down, page not loading) for the study's
`outage_wait_s` (`behaviours.tablet_page`), it succeeds without one: the form
is closed and recorded as missing with the reason, and the feedback message
says which.
"""

from typing import Any

from py_trees.common import Status

from behaviours.base import ports
from behaviours.speech import SpeakingLeaf
from behaviours.tablet_page import TabletPage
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
        self._page: TabletPage | None = None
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
        self._abandon()
        self._page = TabletPage(self.services, forms.open(self.questionnaire))
        self._started = self.now()
        self.start_speech(self.text)
        self._page.show()
        return None

    def step(self) -> Status:
        self.speech_step()
        page = self._page
        if page is None:
            return Status.SUCCESS
        answers = page.answers()
        if answers is not None:
            self.answered = answers
            self._page = None
            self.services.robot.hide_tablet()
            given = sum(1 for v in answers.values() if v is not None)
            self.feedback_message = f"{self.questionnaire}: {given}/{len(answers)} answered"
            return Status.SUCCESS
        gave_up = page.watch()
        waited = self.now() - self._started
        if gave_up is None and waited >= self.timeout_s:
            gave_up = f"no answer within {self.timeout_s:.0f} s"
            if page.down_reason is not None:
                gave_up += f" ({page.down_reason})"
        if gave_up is not None:
            self._page = None
            page.give_up(gave_up)
            self.services.robot.hide_tablet()
            self.feedback_message = f"{self.questionnaire}: recorded as missing: {gave_up}"
            return Status.SUCCESS
        down = page.down_reason
        self.feedback_message = (
            f"waiting for {self.questionnaire} ({waited:.0f} s)"
            if down is None
            else f"waiting for {self.questionnaire}: {down}"
        )
        return Status.RUNNING

    def _abandon(self) -> None:
        """Close a form still open (pre-empted, or begun again after a lost link)."""
        if self._page is not None:
            page, self._page = self._page, None
            page.abandon()
            self.services.robot.hide_tablet()

    def terminate(self, new_status: Status) -> None:
        super().terminate(new_status)
        if new_status == Status.INVALID:
            try:
                self._abandon()
            except RobotError as exc:
                self.feedback_message = f"could not hide the tablet: {exc}"
