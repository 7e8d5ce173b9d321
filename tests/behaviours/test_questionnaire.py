"""The Questionnaire leaf and SelfReport with a study's tablet forms: show the form's URL,
wait for its answers, time out, skip outside a study; a SAM form's answer becomes the
self-report the tree consumes."""

from __future__ import annotations

import pytest
from py_trees.common import Status

from behaviours.tablet_forms import Form
from pepper_app.bt.loader import TreeError

from .conftest import ScriptedRobot


class Forms:
    """A `TabletForms` whose answers the test sets (after `answer_after` polls)."""

    def __init__(self, answers: dict[str, int | None] | None, answer_after: int = 3) -> None:
        self.opened: list[Form] = []
        self.polls = 0
        self.values = answers
        self.answer_after = answer_after
        self.closed: list[tuple[str, str | None]] = []

    def open(self, questionnaire: str) -> Form:
        form = Form(
            questionnaire, f"http://tablet/q/{questionnaire}?token=t{len(self.opened)}", "t"
        )
        self.opened.append(form)
        return form

    outage_wait_s = 60.0
    reshow_s = 5.0

    def answers(self, form: Form) -> dict[str, int | None] | None:
        self.polls += 1
        return self.values if self.polls >= self.answer_after else None

    def shown(self, form: Form) -> None:
        """The fake's tablet always loads the page."""

    def health(self, form: Form) -> None:
        return None

    def close(self, form: Form, missing: str | None = None) -> None:
        self.closed.append((form.questionnaire, missing))


def test_questionnaire_shows_the_form_and_waits_for_its_answers(harness, clock) -> None:
    robot = ScriptedRobot(clock)
    h = harness('<Questionnaire name="q" questionnaire="nars" text="Please answer."/>', robot=robot)
    forms = Forms({"nars_1": 3, "nars_2": None})
    h.services.forms = forms
    assert h.run() == Status.SUCCESS
    assert [f.questionnaire for f in forms.opened] == ["nars"]
    assert f"show:{forms.opened[0].url}" in robot.calls and robot.calls[-1] == "hide"
    assert h.node("q").answered == {"nars_1": 3, "nars_2": None}
    assert "1/2 answered" in h.node("q").feedback_message
    assert robot.said == ["Please answer."]


def test_questionnaire_times_out_and_skips_outside_a_study(harness, clock) -> None:
    h = harness('<Questionnaire name="q" questionnaire="ues_sf" timeout_s="20"/>')
    h.services.forms = Forms(None)
    start = clock.now()
    assert h.run() == Status.SUCCESS
    assert clock.now() - start == pytest.approx(20.0, abs=0.5)
    assert "no answer within 20 s" in h.node("q").feedback_message
    h2 = harness('<Questionnaire name="q" questionnaire="nars"/>')
    assert h2.run() == Status.SUCCESS and "not in a study" in h2.node("q").feedback_message


def test_questionnaire_needs_its_attribute(harness) -> None:
    with pytest.raises((TreeError, ValueError), match="questionnaire"):
        harness('<Questionnaire name="q"/>')


def test_self_report_takes_the_sam_form_answer(harness, clock) -> None:
    robot = ScriptedRobot(clock)
    h = harness('<SelfReport name="sam" sam="{sam}"/>', robot=robot)
    forms = Forms({"sam_valence": 8, "sam_arousal": 2})
    h.services.forms = forms
    assert h.run() == Status.SUCCESS
    assert forms.opened[0].questionnaire == "sam"
    assert f"show:{forms.opened[0].url}" in robot.calls
    assert "valence 8, arousal 2" in h.node("sam").feedback_message
    sam = h.node("sam").get_last_output("sam")
    assert (sam.valence, sam.arousal) == (8, 2)
    assert any(getattr(n, "valence", None) == 8 for n in h.notes)
