"""Frame-numbered file patterns: ``sub.####.exr``, ``sub.%04d.exr``, ``sub.@.exr``.

Renderers and farms write one file per (sub-)frame; a pattern names them
all.  ``#`` and ``@`` each stand for one digit of zero-padded frame number
(Nuke's ``####``), ``%0Nd`` is printf style.  A frame list is ``1-64``,
``1-64x2`` (every second), ``1,5,9-12`` or a single number; negative frames
are written ``-3--1``.

>>> expand_pattern("sub.####.exr", parse_frames("1-3"))
['sub.0001.exr', 'sub.0002.exr', 'sub.0003.exr']
>>> expand_pattern("sub.%03d.exr", [7])
['sub.007.exr']
"""
from __future__ import annotations

import os
import re

from .errors import UsageError

_TOKEN = re.compile(r"%0?(\d*)d|#+|@+")
_RANGE = re.compile(r"^(-?\d+)(?:-(-?\d+)(?:x(\d+))?)?$")


def is_pattern(name: str) -> bool:
    """True when ``name`` holds a frame-number token (``#``, ``@`` or ``%0Nd``)."""
    return _TOKEN.search(name) is not None


def parse_frames(text: str) -> list[int]:
    """Frame numbers of ``1-64``, ``1-64x2``, ``10-1`` (descending), ``1,3,5-9``; order kept.

    >>> parse_frames("1-7x3,10")
    [1, 4, 7, 10]
    """
    frames: list[int] = []
    for part in str(text).replace(" ", "").split(","):
        m = _RANGE.match(part)
        if not m:
            raise UsageError(f"bad frame list '{text}' (use e.g. 1-64, 1-64x2 or 1,3,5)")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        step = int(m.group(3) or 1)
        if step < 1:
            raise UsageError(f"bad frame step in '{text}'")
        frames.extend(range(a, b + 1, step) if b >= a else range(a, b - 1, -step))
    return frames


def expand_pattern(pattern: str, frames) -> list[str]:
    """One file name per frame; the (last) frame token of ``pattern`` is replaced."""
    matches = list(_TOKEN.finditer(pattern))
    if not matches:
        raise UsageError(f"'{pattern}' has no frame token (#, @ or %04d)")
    m = matches[-1]
    tok = m.group(0)
    width = int(m.group(1) or 0) if tok.startswith("%") else len(tok)
    head, tail = pattern[:m.start()], pattern[m.end():]
    out = []
    for f in frames:
        digits = str(abs(int(f))).zfill(width)
        out.append(f"{head}{'-' if f < 0 else ''}{digits}{tail}")
    return out


def expand_inputs(names, frames: str | None) -> list[str]:
    """File names with patterns expanded over ``frames``; plain names are kept as they are.

    A pattern without ``frames`` (or ``frames`` without any pattern) is a
    usage error: guessing which frames exist would silently skip missing ones.
    """
    names = list(names)
    # a file that exists under its literal name is never a pattern
    patterned = [n for n in names if is_pattern(n) and not os.path.exists(n)]
    if frames is None:
        if patterned:
            raise UsageError(f"'{patterned[0]}' is a frame pattern: give --frames (e.g. --frames 1-64)")
        return names
    if not patterned:
        raise UsageError("--frames was given but no input is a frame pattern (e.g. sub.####.exr)")
    nums = parse_frames(frames)
    out: list[str] = []
    for n in names:
        out.extend(expand_pattern(n, nums) if n in patterned else [n])
    return out
