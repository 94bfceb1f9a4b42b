"""Layer specs and the paths behind them.

A layer is named ``FILE`` or ``FILE:NAME`` (NAME is a part name, a view or
a channel prefix; the readers resolve it).  ``-`` is standard input, which
is spooled to a temporary file once, because both readers need to seek.
"""
from __future__ import annotations

import os
import shutil
import sys
import tempfile


def split_spec(spec: str) -> tuple[str, str | None]:
    """Split ``FILE:NAME`` into its path and NAME (None if there is none).

    A colon is only a separator when the whole string is not an existing
    file and the part before the last colon is (paths with colons work).

    >>> split_spec("-")
    ('-', None)
    >>> split_spec("-:left")
    ('-', 'left')
    >>> split_spec("no/such/file.exr:left")
    ('no/such/file.exr:left', None)
    """
    if spec == "-" or os.path.exists(spec):
        return spec, None
    if ":" in spec:
        path, name = spec.rsplit(":", 1)
        if path and (os.path.exists(path) or path == "-") and name:
            return path, name
    return spec, None


_stdin_cache: dict[str, str] = {}


def local_path(path: str) -> str:
    """A path the readers can open; ``-`` spools standard input to a temporary file once.

    >>> local_path("beauty.exr")
    'beauty.exr'
    """
    if path != "-":
        return path
    if "-" not in _stdin_cache:
        fd, tmp = tempfile.mkstemp(suffix=".exr", prefix="rgbaz-stdin-")
        with os.fdopen(fd, "wb") as out:
            shutil.copyfileobj(sys.stdin.buffer, out)
        _stdin_cache["-"] = tmp
    return _stdin_cache["-"]
