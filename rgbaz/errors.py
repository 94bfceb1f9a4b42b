"""One exception tree for the whole library.

The CLI converts any :class:`RgbazError` into one line on stderr,
``rgbaz: error: FILE: what is wrong``, and the exit code carried by the class.
"""
from __future__ import annotations


class RgbazError(Exception):
    """Base of every error rgbaz raises on purpose."""

    exit_code = 1

    def __init__(self, message: str, path: str | None = None):
        super().__init__(message)
        self.message = message
        self.path = path

    def __str__(self) -> str:
        if self.path:
            return f"{self.path}: {self.message}"
        return self.message


class InputError(RgbazError):
    """Bad input: unreadable, damaged, mismatched, missing channel (exit 2)."""

    exit_code = 2


class UsageError(RgbazError):
    """Bad usage: options that contradict each other or make no sense (exit 2)."""

    exit_code = 2


class WorkError(RgbazError):
    """A failure while working, e.g. a write that failed (exit 1)."""

    exit_code = 1
