"""Fixtures shared by every test package: a virtual clock, seeded randomness, and a
child process that takes SIGINT."""

from __future__ import annotations

import random
import signal
from collections.abc import Callable

import numpy as np
import pytest

from pepper_app.clock import VirtualClock


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture(autouse=True)
def _seeded() -> None:
    random.seed(0)
    np.random.seed(0)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="session")
def interruptible() -> Callable[[], None]:
    """A `preexec_fn` for children the test stops with SIGINT (Ctrl-C).

    A shell starts a background job with SIGINT ignored, a child inherits that,
    and Python then installs no KeyboardInterrupt handler: under a CI job run in
    the background the Ctrl-C tests' children ignored the signal.
    """
    return _default_sigint
