"""SelfReport: ask for a SAM rating on the tablet; RUNNING until it arrives or times out.

The rating (valence and arousal, 1..9) is an intrinsic reward for the last
response (a later Learn reads the `sam` port) and goes to the session record.
Without a tablet, or without an answer in time, the leaf succeeds without one.
In a study (`services.forms` set) the tablet shows the study's SAM form, and its
submitted answer becomes the `SamRating` event this leaf consumes; a report the
backend perceives itself (the simulator's person) is taken too, whichever comes first.
A study form that cannot be answered (server down, page not loading) is
watched, shown again and given up as `behaviours.tablet_page` says; one given
up or timed out is closed and recorded as missing with the reason.
"""

from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import ports
from behaviours.speech import SpeakingLeaf
from behaviours.tablet_forms import SAM_ITEMS, SAM_QUESTIONNAIRE
from behaviours.tablet_page import TabletPage
from hardware.errors import RobotError
from pepper_app.core.conversation import SelfReported
from pepper_app.core.events import SamRating

SAM_URL = "pepper-app://sam"


class SelfReport(SpeakingLeaf, register=False):
    """Ask for a SAM rating on the tablet; RUNNING until it arrives or times out.

    SUCCESS in every case (without a tablet or an answer the `sam` port stays
    unwritten); the timeout is `[runtime] self_report_timeout_s`.

    Args:
        name: the node's name in the tree.
        text: what the robot says when it asks.
        url: the page shown outside a study.
    """

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports(sam=PortInformation(SamRating, description="the SAM rating"))

    def __init__(
        self,
        name: str,
        text: str = "Before you go: how do you feel? Please tap on my tablet.",
        url: str = SAM_URL,
        **kwargs: Any,
    ) -> None:
        super().__init__(name=name, **kwargs)
        self.text = text
        self.url = url
        self._mark = 0
        self._started = 0.0
        self._shown = False
        self._page: TabletPage | None = None

    def begin(self) -> Status | None:
        robot = self.services.robot
        if not robot.capabilities.tablet:
            self.feedback_message = "no tablet: skipped"
            return Status.SUCCESS
        self._abandon()
        self._mark = self.perception.mark()
        self._started = self.now()
        self.start_speech(self.text)
        forms = self.services.forms
        if forms is None:
            robot.show_tablet(self.url)
        else:
            self._page = TabletPage(self.services, forms.open(SAM_QUESTIONNAIRE))
            self._page.show()
        self._shown = True
        return None

    def _form_report(self) -> SamRating | None:
        """The study form's answer as the event a perceived report would be."""
        if self._page is None:
            return None
        answers = self._page.answers()
        if answers is None:
            return None
        valence, arousal = answers.get(SAM_ITEMS["valence"]), answers.get(SAM_ITEMS["arousal"])
        if valence is None or arousal is None:
            return None
        return SamRating(self.now(), self.perception.engaged or "", valence, arousal)

    def step(self) -> Status:
        self.speech_step()
        reports = self.perception.since(self._mark, SamRating)
        answered = self._form_report()
        if answered is not None:
            reports = [answered]
            self._page = None  # answered: nothing to close
        if reports:
            sam = reports[-1]
            self._set_output("sam", sam)
            self.services.conversation.note(SelfReported(sam.t, sam.valence, sam.arousal))
            self._abandon()
            self.feedback_message = f"SAM valence {sam.valence}, arousal {sam.arousal}"
            return Status.SUCCESS
        page = self._page
        gave_up = None if page is None else page.watch()
        waited = self.now() - self._started
        limit = self.services.settings.self_report_timeout_s
        if gave_up is None and waited >= limit:
            gave_up = f"no self-report within {limit:.0f} s"
            if page is not None and page.down_reason is not None:
                gave_up += f" ({page.down_reason})"
        if gave_up is not None:
            if page is not None:
                self._page = None
                page.give_up(gave_up)
            self._abandon()
            self.feedback_message = gave_up
            return Status.SUCCESS
        down = None if page is None else page.down_reason
        self.feedback_message = (
            f"waiting for the SAM rating ({waited:.1f} s)"
            if down is None
            else f"waiting for the SAM rating: {down}"
        )
        return Status.RUNNING

    def _abandon(self) -> None:
        """Close a study form still open and hide the tablet, if shown."""
        if self._page is not None:
            page, self._page = self._page, None
            page.abandon()
        if self._shown:
            self._shown = False
            self.services.robot.hide_tablet()

    def terminate(self, new_status: Status) -> None:
        super().terminate(new_status)
        if new_status == Status.INVALID:
            try:
                self._abandon()
            except RobotError as exc:
                self.feedback_message = f"could not hide the tablet: {exc}"
