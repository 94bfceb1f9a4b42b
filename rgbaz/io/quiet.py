"""What the C++ libraries print, kept out of the terminal.

OpenEXR (inside OpenImageIO and the OpenEXR bindings) prints its own
messages on file descriptors 1 and 2 when it meets a damaged chunk, several
lines per file, before rgbaz has said anything.  :func:`library_output`
points both descriptors at a scratch file around a decode call and hands the
text back, so the caller can put the library's first line into its own
one-line error (or warning).

>>> with library_output() as said:
...     _ = os.write(2, b"file.exr: (EXR_ERR_CORRUPT_CHUNK) Unable to decompress\\n")
>>> said.text
'file.exr: (EXR_ERR_CORRUPT_CHUNK) Unable to decompress\\n'
>>> said.first_line("file.exr")
'Unable to decompress'
"""
from __future__ import annotations

import os
import re
import sys
import tempfile
from contextlib import contextmanager

_depth = 0
_sink: int | None = None


class Said:
    """The text printed during a :func:`library_output` block (set when the block ends)."""

    text = ""

    def first_line(self, *names: str) -> str:
        """The first non-empty line, without the file name and OpenEXR's ``(EXR_ERR_...)`` tag."""
        for line in self.text.splitlines():
            line = line.strip()
            for n in names:
                if n and line.startswith(n):
                    line = line[len(n):].lstrip(" :")
            line = re.sub(r"^\(EXR_ERR_[A-Z_]+\)\s*", "", line).strip()
            if line:
                return line
        return ""


def _flush_c_stdio() -> None:
    """Flush the C library's stdout buffer into the scratch file, not into the real stdout later."""
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, ImportError):  # pragma: no cover - no libc to ask
        pass


@contextmanager
def library_output():
    """Capture file descriptors 1 and 2 for the block; yields a :class:`Said` (re-entrant)."""
    global _depth, _sink
    said = Said()
    if _depth:
        yield said
        return
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    if _sink is None:
        fd, name = tempfile.mkstemp(prefix="rgbaz-said-")
        os.unlink(name)
        _sink = fd
    os.ftruncate(_sink, 0)
    os.lseek(_sink, 0, os.SEEK_SET)
    saved = [os.dup(1), os.dup(2)]
    os.dup2(_sink, 1)
    os.dup2(_sink, 2)
    _depth += 1
    try:
        yield said
    finally:
        _flush_c_stdio()
        _depth -= 1
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])
        size = os.lseek(_sink, 0, os.SEEK_END)
        os.lseek(_sink, 0, os.SEEK_SET)
        said.text = os.read(_sink, min(size, 1 << 16)).decode("utf-8", "replace") if size else ""


def library_warning(said: Said, path: str, *names: str) -> None:
    """What a library printed during a read that still succeeded, as one rgbaz warning."""
    import warnings

    from ..errors import RgbazWarning

    line = said.first_line(path, *names)
    if line:
        warnings.warn(RgbazWarning(f"{path}: {line}"), stacklevel=3)
