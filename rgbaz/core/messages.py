"""What the library says without a caller's callback: records of the stdlib :mod:`logging` logger ``rgbaz``.

An operation given ``warn``/``log`` callbacks (the command line's, a shot
frame's :class:`~rgbaz.shot.task.Messages`) calls them.  Without one, a
warning is a ``WARNING`` record and a ``-v`` line an ``INFO`` (level 1) or
``DEBUG`` (level 2 and up) record of the logger ``rgbaz``, so that a script
routes them as it routes any library's (``logging.basicConfig``, a handler of
its own).  With no logging configured at all, Python's last-resort handler
prints warnings on stderr.

The command line (and each of its worker processes) prints warnings itself
instead, as ``rgbaz: warning: MESSAGE`` on one line (:func:`print_warnings`):
it then never imports :mod:`logging`, which would cost every command's
start-up several milliseconds.

>>> import logging
>>> seen = []
>>> class Keep(logging.Handler):
...     def emit(self, record):
...         seen.append((record.levelname, record.getMessage()))
>>> handler = Keep()
>>> logger().addHandler(handler)
>>> warn("a.exr: 3 NaN pixels")
>>> warn("said to the callback", seen.append)
>>> logger().removeHandler(handler)
>>> seen
[('WARNING', 'a.exr: 3 NaN pixels'), 'said to the callback']
"""
from __future__ import annotations

import sys

#: the command line's printer of warnings (None: logging records); see :func:`print_warnings`
_printer = None


def logger():
    """The library's one logger, ``logging.getLogger("rgbaz")`` (logging imported on first use)."""
    import logging

    return logging.getLogger("rgbaz")


def warn(message: str, callback=None) -> None:
    """``callback(message)`` when the caller gave one, else the command line's printer when it set one
    (:func:`print_warnings`), else a ``WARNING`` record of the logger ``rgbaz``."""
    if callback is not None:
        callback(message)
    elif _printer is not None:
        _printer(message)
    else:
        logger().warning(message)


def log(message: str, level: int = 1, callback=None) -> None:
    """A ``-v`` line: ``callback(message, level)``, else an ``INFO`` (level 1) or ``DEBUG`` record."""
    if callback is not None:
        callback(message, level)
    else:
        import logging

        logger().log(logging.INFO if level <= 1 else logging.DEBUG, message)


def one_line(message: str) -> None:
    """Print ``rgbaz: warning: MESSAGE`` as one line on stderr (a worker process's printer)."""
    text = " ".join(message.split())
    try:
        print(f"rgbaz: warning: {text}", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def print_warnings(printer=one_line) -> None:
    """Have the warnings said without a callback printed by ``printer(message)`` (None: logging records
    again): what the command line and its worker processes do, where they are the command's warnings."""
    global _printer
    _printer = printer
