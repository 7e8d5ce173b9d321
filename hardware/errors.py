"""Typed robot errors, so callers can tell a lost link from a slow robot."""

from __future__ import annotations

from pepper_app.core.errors import PepperAppError


class RobotError(PepperAppError):
    """Base of every backend error."""

    exit_code = 4


class RobotNotConnected(RobotError):
    """A call needed a connection that is absent or was lost."""


class RobotTimeout(RobotError):
    """The robot did not answer within the call's timeout."""


class RobotServiceMissing(RobotError):
    """A service the call needs is not offered by this robot."""


class TabletPageError(RobotError):
    """The tablet could not load the page it was asked to show (its Wi-Fi, the server).

    Not fatal to a conversation: the tablet leaves wait and show the page again.
    """


class BackendUnavailable(RobotError):
    """The backend name is unknown, or its dependencies cannot be imported."""
