"""Typed errors of the runtime core.

Every error a user can cause derives from `PepperAppError`, so the CLI can turn it
into a one-line message and a non-zero exit instead of a traceback.
"""

from __future__ import annotations


class PepperAppError(Exception):
    """Base of every error the CLI reports as a message (exit code `exit_code`)."""

    exit_code: int = 1


class ConfigError(PepperAppError):
    """A configuration value is missing, of the wrong type or out of range."""

    exit_code = 2

    def __init__(self, where: str, field: str, value: object, expected: str) -> None:
        self.where = where
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{where}: field '{field}' = {value!r}: expected {expected}")


class UsageError(PepperAppError):
    """A command-line argument is invalid."""

    exit_code = 2


class DataError(PepperAppError):
    """An input file (dataset, corpus, model directory) is missing or malformed."""

    exit_code = 3
