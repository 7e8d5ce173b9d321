"""A service lookup waits for a listed service that libqi has not bound yet.

libqi announces a service (lists it, fires `serviceRegistered`) before its server
binds the object to its sockets, and refuses a lookup in that window with "The call
request could not be handled.". No real part can hold that window open on demand,
so the session here is a stand-in whose lookups answer with real qi futures.
"""

from __future__ import annotations

from typing import Any

import pytest
import qi  # type: ignore[import-untyped]

from hardware.errors import RobotError
from hardware.naoqi.connection import _lookup

UNHANDLED = "The call request could not be handled."


class _Session:
    """Answers `service()` from a script of outcomes: an error text, else the proxy."""

    def __init__(self, *outcomes: str) -> None:
        self.outcomes = list(outcomes)
        self.asked = 0

    def service(self, name: str, _async: bool = False) -> Any:
        self.asked += 1
        promise = qi.Promise()
        if self.outcomes:
            promise.setError(self.outcomes.pop(0))
        else:
            promise.setValue(f"proxy of {name}")
        return promise.future()


def test_a_service_not_bound_yet_is_looked_up_again() -> None:
    session = _Session(UNHANDLED, UNHANDLED)
    assert _lookup(session, "ALPeoplePerception", 2.0) == "proxy of ALPeoplePerception"
    assert session.asked == 3


def test_another_lookup_failure_is_raised_at_once() -> None:
    session = _Session("Cannot find service 'ALMood' in index")
    with pytest.raises(RobotError, match=r"looking up ALMood failed: .*Cannot find service"):
        _lookup(session, "ALMood", 2.0)
    assert session.asked == 1


def test_a_service_never_bound_fails_at_the_deadline() -> None:
    session = _Session(*[UNHANDLED] * 1000)
    with pytest.raises(RobotError, match="could not be handled"):
        _lookup(session, "ALMood", 0.1)
    assert 1 < session.asked < 1000
