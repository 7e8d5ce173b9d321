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
from typing import Protocol


@dataclass(frozen=True)
class Form:
    """One opened form: the page to show, and the ticket to ask about."""

    questionnaire: str
    url: str
    ticket: str


class TabletForms(Protocol):
    """A study's tablet forms; both methods may be called from the tick thread."""

    def open(self, questionnaire: str) -> Form:
        """Open a fresh form for `questionnaire` (its own one-time ticket)."""
        ...

    def answers(self, form: Form) -> dict[str, int | None] | None:
        """The raw answers once the form was submitted, else None."""
        ...


SAM_QUESTIONNAIRE = "sam"
"""The questionnaire id of the SAM form (pepper_app/study/questionnaires/sam.toml)."""
SAM_ITEMS: dict[str, str] = {"valence": "sam_valence", "arousal": "sam_arousal"}
"""SAM's item ids by dimension, as its data file names them."""
