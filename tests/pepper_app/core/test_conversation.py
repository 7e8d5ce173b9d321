"""The conversation model's end reasons: an enum, the first reason wins, each has an exit code."""

from __future__ import annotations

import pytest

from pepper_app.core.conversation import Conversation, EndReason
from pepper_app.session.runtime import EXIT_CODES


def test_the_first_end_reason_wins_and_keeps_its_detail() -> None:
    conversation = Conversation(budget=3)
    conversation.end(EndReason.ROBOT_ERROR, "ALMotion: not awake")
    conversation.end(EndReason.PERSON_LEFT)
    assert conversation.end_reason is EndReason.ROBOT_ERROR
    assert conversation.end_text == "robot error: ALMotion: not awake"


def test_an_open_conversation_reads_as_a_tree_that_finished() -> None:
    conversation = Conversation(budget=3)
    assert conversation.end_reason is None
    assert conversation.end_text == "tree finished"


@pytest.mark.parametrize("reason", list(EndReason))
def test_every_end_reason_has_a_status_with_an_exit_code(reason: EndReason) -> None:
    assert reason.status in EXIT_CODES


def test_the_reasons_that_end_a_normal_conversation_exit_zero() -> None:
    normal = {
        EndReason.TURN_BUDGET,
        EndReason.COMPLETE,
        EndReason.PERSON_LEFT,
        EndReason.NOBODY_CAME,
    }
    assert {r for r in EndReason if EXIT_CODES[r.status] == 0} == normal
