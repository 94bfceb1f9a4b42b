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


def view_spec(spec: str, view: str) -> str:
    """The layer spec that reads view ``view`` of the input ``spec`` (``rgbaz merge --views``).

    ``%V`` in ``spec`` is replaced by the view name and ``%v`` by its first
    letter (Nuke's convention: ``renders/%V/beauty.exr``, ``beauty_%v.exr``).
    Otherwise a spec that names no part is read as ``FILE:VIEW`` when the
    file has parts of that view or name or channels prefixed ``VIEW.``, and as
    ``FILE`` when its one part is of that view or the file says nothing of
    views (a layer every view shares).  A file of other views only is an
    InputError; ``FILE:NAME`` is used as it is.

    >>> view_spec("renders/%V/beauty.exr", "left"), view_spec("beauty_%v.exr", "right")
    ('renders/left/beauty.exr', 'beauty_r.exr')
    """
    if "%V" in spec or "%v" in spec:
        return spec.replace("%V", view).replace("%v", view[:1])
    path, name = split_spec(spec)
    if name is not None or path == "-":
        return spec
    import mmap

    from ..errors import InputError
    from .exrheader import parse

    try:
        with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            parts = parse(buf, path).parts
    except (OSError, ValueError):
        return spec  # the reader says what is wrong with it
    views = {p.attributes.get("view") for p in parts} - {None}
    prefixes = {c.name.split(".", 1)[0] for p in parts for c in p.channels if "." in c.name}
    if len(parts) == 1 and views == {view}:
        return spec
    if view in views or view in prefixes or view in {p.name for p in parts}:
        return f"{spec}:{view}"
    if views:
        raise InputError(f"has no view '{view}' (has: {', '.join(sorted(views))})", path)
    return spec
