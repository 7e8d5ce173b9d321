"""Forms on the robot's tablet: what the Questionnaire and SelfReport leaves ask of a study.

A `TabletForms` (the study's tablet server implements it) opens a form for one
questionnaire and later says whether it was answered. The leaves only show the
form's URL on the tablet and poll `answers`; who serves the page and how the
answer travels (HTTP POST with a one-time token) is the implementation's
business. Thread-safety: `answers` may be called on the tick thread while the
implementation receives answers on its own threads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol


@dataclass(frozen=True)
class Form:
    """One opened form: the page to show, and the ticket to ask about."""

    questionnaire: str
    url: str
    ticket: str


@dataclass(frozen=True)
class FormFault:
    """Why a form cannot be answered right now.

    `kind` "server": the server behind the page stopped answering (showing the
    page again cannot help until it is back); "page": the server is fine but the
    tablet did not load the page (showing it again may).
    """

    kind: Literal["server", "page"]
    reason: str


class TabletForms(Protocol):
    """A study's tablet forms; every method may be called from the tick thread.

    Attributes:
        outage_wait_s: how long (session clock) a form may stay unanswerable
            (`health` not None) before the leaf gives up and it is recorded as missing.
        reshow_s: how often (session clock) the leaf shows the page again while
            the tablet cannot load it.
    """

    outage_wait_s: float
    reshow_s: float

    def open(self, questionnaire: str) -> Form:
        """Open a fresh form for `questionnaire` (its own one-time ticket)."""
        ...

    def answers(self, form: Form) -> dict[str, int | None] | None:
        """The raw answers once the form was submitted, else None."""
        ...

    def shown(self, form: Form) -> None:
        """The leaf is about to ask the tablet to show the form's page (the load check restarts)."""
        ...

    def health(self, form: Form) -> FormFault | None:
        """None while the form can be answered, else why not; never blocks.

        Why not: the server behind the page stopped answering, or the tablet did
        not load the page it was shown.
        """
        ...

    def close(self, form: Form, missing: str | None = None) -> None:
        """Stop taking answers for an unanswered form: a later submission is refused.

        `missing`, when given, is why the form is recorded as missing.
        """
        ...


SAM_QUESTIONNAIRE = "sam"
"""The questionnaire id of the SAM form (pepper_app/study/questionnaires/sam.toml)."""
SAM_ITEMS: dict[str, str] = {"valence": "sam_valence", "arousal": "sam_arousal"}
"""SAM's item ids by dimension, as its data file names them."""
