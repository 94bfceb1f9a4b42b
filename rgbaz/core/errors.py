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


class RgbazWarning(UserWarning):
    """The category of rgbaz's own warnings where they meet Python's :mod:`warnings` (the CLI's one-line
    printer, ``rgbaz: warning: what``).  The library says them through callbacks or the logger ``rgbaz``
    (:mod:`rgbaz.core.messages`), not ``warnings.warn``: a script routes them with :mod:`logging`."""


def describe(error: BaseException) -> tuple[str, int]:
    """``(one-line message, exit status)`` of any error: the one place an error becomes what the user reads.

    The CLI prints ``rgbaz: error: MESSAGE`` and exits with the status; a shot's failed frame
    reports the same message in its progress line and JSON record; ``rgbaz batch`` and ``info``
    use it per command and per file.

    >>> describe(InputError("no such file", "a.exr"))
    ('a.exr: no such file', 2)
    >>> describe(FileNotFoundError(2, "No such file or directory", "b.exr"))
    ('b.exr: No such file or directory', 1)
    >>> describe(KeyError("x"))[1]
    1
    """
    if isinstance(error, RgbazError):
        return str(error).replace("\n", " "), error.exit_code
    if isinstance(error, Interrupted):
        what = "interrupted" if error.name == "SIGINT" else "terminated"
        return f"{what} ({error.name}); no partial output was left", error.exit_code
    if isinstance(error, MemoryError):
        return "out of memory (a smaller --max-pixels refuses such inputs before they are read)", 1
    if isinstance(error, OSError):
        where = f"{error.filename}: " if getattr(error, "filename", None) else ""
        return f"{where}{error.strerror or error}".replace("\n", " "), 1
    return f"internal error: {type(error).__name__}: {error}".replace("\n", " "), 1


class Interrupted(BaseException):
    """SIGINT, SIGTERM or SIGHUP arrived (raised by the CLI's signal handler, so that every
    ``finally`` and the atomic writer's clean-up run; exit status 128 + the signal number).

    A BaseException, like KeyboardInterrupt: ``except Exception`` must not swallow it.
    """

    def __init__(self, signum: int):
        import signal

        super().__init__(signum)
        self.signum = signum
        try:
            self.name = signal.Signals(signum).name
        except ValueError:
            self.name = f"signal {signum}"
        self.exit_code = 128 + signum
