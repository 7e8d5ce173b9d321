"""The leaf harness of tests/behaviours, for the tablet-fault tests that tick a study leaf."""

from ...behaviours.conftest import estimator, harness  # noqa: F401 (fixtures)
