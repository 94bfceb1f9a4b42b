"""What the library says without a caller's callback: records of the stdlib :mod:`logging` logger ``rgbaz``.

An operation given ``warn``/``log`` callbacks (the command line's, a shot
frame's :class:`~rgbaz.shot.task.Messages`) calls them; without one, a
warning is a ``WARNING`` record and a ``-v`` line an ``INFO`` (level 1) or
``DEBUG`` (level 2 and up) record of the logger ``rgbaz``, so that a script
routes them as it routes any library's (``logging.basicConfig``, a handler of
its own).  With no logging configured at all, Python's last-resort handler
prints warnings on stderr, as :mod:`warnings` would.

The command line (and each of its worker processes) puts :class:`OneLineHandler`
on the logger instead, which prints ``rgbaz: warning: MESSAGE`` as one line.

>>> import logging
>>> seen = []
>>> class Keep(logging.Handler):
...     def emit(self, record):
...         seen.append((record.levelname, record.getMessage()))
>>> handler = Keep()
>>> LOGGER.addHandler(handler)
>>> warn("a.exr: 3 NaN pixels")
>>> warn("said to the callback", seen.append)
>>> LOGGER.removeHandler(handler)
>>> seen
[('WARNING', 'a.exr: 3 NaN pixels'), 'said to the callback']
"""
from __future__ import annotations

import logging
import sys

#: the library's one logger (``logging.getLogger("rgbaz")``)
LOGGER = logging.getLogger("rgbaz")


def warn(message: str, callback=None) -> None:
    """``callback(message)`` when the caller gave one, else a ``WARNING`` record of :data:`LOGGER`."""
    if callback is not None:
        callback(message)
    else:
        LOGGER.warning(message)


def log(message: str, level: int = 1, callback=None) -> None:
    """A ``-v`` line: ``callback(message, level)``, else an ``INFO`` (level 1) or ``DEBUG`` record."""
    if callback is not None:
        callback(message, level)
    else:
        LOGGER.log(logging.INFO if level <= 1 else logging.DEBUG, message)


class OneLineHandler(logging.Handler):
    """Warnings (and worse) of :data:`LOGGER` as ``rgbaz: warning: MESSAGE``, one line on stderr; used by the
    command line and its worker processes, where the library's warnings are the command's."""

    def __init__(self, quiet=lambda: False):
        super().__init__(logging.WARNING)
        self._quiet = quiet

    def emit(self, record: logging.LogRecord) -> None:
        if self._quiet():
            return
        text = " ".join(record.getMessage().split())
        try:
            print(f"rgbaz: warning: {text}", file=sys.stderr, flush=True)
        except (OSError, ValueError):
            pass


def install_one_line(quiet=lambda: False) -> None:
    """Put a :class:`OneLineHandler` (only one) on :data:`LOGGER`, which then no longer propagates: a
    command's warnings are printed once, in its own format."""
    for h in list(LOGGER.handlers):
        if isinstance(h, OneLineHandler):
            LOGGER.removeHandler(h)
    LOGGER.addHandler(OneLineHandler(quiet))
    LOGGER.propagate = False
