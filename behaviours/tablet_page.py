"""One study form on the robot's tablet while a leaf waits for it: show, watch, re-show, give up.

The Questionnaire and SelfReport leaves share this. A form is unanswerable
while the study's tablet server stops answering (`FormFault` "server", from
the forms' own health check) or the tablet cannot load the page (the backend
raises `TabletPageError` on show, or the server never saw the tablet fetch the
page: "page"). Each loss and return is a `TabletOutage` note (the runtime
stores it as a `tablet_lost` / `tablet_back` event and prints it); while the
page does not load it is shown again every `forms.reshow_s`; when the server
comes back the page is shown again (the tablet holds an error page by then);
after `forms.outage_wait_s` unanswerable the leaf gives up and the form is
recorded as missing with the reason (`tablet_missing`). A form the leaf stops
waiting for is closed, so an answer posted later (a page left open, a cached
page) is refused by the server rather than stored behind the leaf's back.

Thread-safety: tick thread only.
"""

from typing import Literal

from behaviours.services import Services
from behaviours.tablet_forms import Form, FormFault, TabletForms
from hardware.errors import TabletPageError
from pepper_app.core.conversation import TabletOutage


class TabletPage:
    """The tablet side of one opened form (module doc); `services.forms` must be set.

    Args:
        services: the leaf's services (robot, clock, conversation, forms).
        form: the opened form.
    """

    def __init__(self, services: Services, form: Form) -> None:
        if services.forms is None:
            raise ValueError("TabletPage needs services.forms (a study's tablet forms)")
        self._services = services
        self._forms: TabletForms = services.forms
        self.form = form
        self._shown_at = float("-inf")
        self._load_error: str | None = None
        self._down_since: float | None = None
        self._fault: FormFault | None = None
        self._open = True

    def _now(self) -> float:
        return self._services.clock.now()

    def _note(self, phase: Literal["lost", "back", "missing"], reason: str, down_s: float) -> None:
        self._services.conversation.note(
            TabletOutage(self._now(), phase, self.form.questionnaire, reason, down_s)
        )

    def show(self) -> None:
        """Show the page; a page the tablet cannot load is an outage, not an error.

        Raises:
            RobotError: any other robot failure (the leaf's usual handling applies).
        """
        self._shown_at = self._now()
        # Before the call: a tablet may fetch the page before show_tablet returns, and
        # a load older than the show would read as a page that never loaded.
        self._forms.shown(self.form)
        try:
            self._services.robot.show_tablet(self.form.url)
        except TabletPageError as exc:
            self._load_error = f"the tablet could not load the page ({exc})"
            return
        self._load_error = None

    def answers(self) -> dict[str, int | None] | None:
        """The submitted answers, or None (yet)."""
        return self._forms.answers(self.form)

    def watch(self) -> str | None:
        """Once per tick: note losses and returns, re-show; the give-up reason when due.

        Returns:
            None while the leaf should go on waiting; the reason once the form
            stayed unanswerable for `outage_wait_s` (the caller then `give_up`s).
        """
        fault = (
            FormFault("page", self._load_error)
            if self._load_error is not None
            else self._forms.health(self.form)
        )
        now = self._now()
        if fault is None:
            if self._down_since is not None:
                was = self._fault
                self._note("back", "answerable again", now - self._down_since)
                self._down_since, self._fault = None, None
                if was is not None and was.kind == "server":
                    self.show()
            return None
        if self._down_since is None:
            self._down_since = now
            self._note("lost", fault.reason, 0.0)
        self._fault = fault
        down = now - self._down_since
        if down >= self._forms.outage_wait_s:
            return f"{fault.reason} for {down:.0f} s"
        if fault.kind == "page" and now - self._shown_at >= self._forms.reshow_s:
            self.show()
        return None

    @property
    def down_reason(self) -> str | None:
        """Why the form is unanswerable now (None while it is answerable)."""
        return None if self._fault is None else self._fault.reason

    def give_up(self, reason: str) -> None:
        """Stop waiting: the form is closed and recorded as missing because of `reason`."""
        if self._open:
            self._open = False
            down = 0.0 if self._down_since is None else self._now() - self._down_since
            self._forms.close(self.form, reason)
            self._note("missing", reason, down)

    def abandon(self) -> None:
        """Stop waiting without recording anything (the leaf was pre-empted, or answered)."""
        if self._open:
            self._open = False
            self._forms.close(self.form)
