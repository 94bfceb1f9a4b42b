"""What the C++ libraries print, kept out of the terminal.

OpenEXR (inside OpenImageIO and the OpenEXR bindings) prints its own
messages on file descriptors 1 and 2 when it meets a damaged chunk, several
lines per file, before rgbaz has said anything.  :func:`library_output`
points both descriptors at a scratch file around a decode call and hands the
text back, so the caller can put the library's first line into its own
one-line error (or warning).

>>> from rgbaz.core.stdio import separate_streams
>>> with separate_streams(), library_output() as said:  # as the command line runs
...     _ = os.write(2, b"file.exr: (EXR_ERR_CORRUPT_CHUNK) Unable to decompress\\n")
>>> said.text
'file.exr: (EXR_ERR_CORRUPT_CHUNK) Unable to decompress\\n'
>>> said.first_line("file.exr")
'Unable to decompress'

Descriptors 1 and 2 belong to the whole process, so a capture must not take
what other threads print meanwhile: captures hold one lock (so the text
belongs to exactly one block), and the descriptors are redirected only when
that is safe, by the rule of :mod:`rgbaz.core.stdio`: the command line runs with
Python's own streams on descriptors of their own (:func:`rgbaz.core.stdio.separate_streams`),
and a script's process is redirected only while one Python thread runs.
Otherwise the descriptors are left alone (:attr:`Said.redirected` is False):
what C code prints reaches the terminal, and the block takes only what its
own thread writes to ``sys.stdout`` and ``sys.stderr``, which is where the
OpenEXR bindings say that a chunk is damaged.  A block inside another block
on the same thread gets the text printed during it (the outer block gets
all of it).
"""
from __future__ import annotations

import functools
import os
import re
import sys
import tempfile
from contextlib import contextmanager

from ..core.stdio import capture_lock, may_redirect, python_output_to, streams_separated

_depth = 0  # blocks open on the thread that holds capture_lock
_redirected = False  # whether the outermost open block redirected descriptors 1 and 2
_sink: int | None = None


class Said:
    """The text printed during a :func:`library_output` block (set when the block ends)."""

    text = ""
    #: whether descriptors 1 and 2 were redirected (False: only this thread's ``sys.stdout`` and
    #: ``sys.stderr`` text was taken, because other threads were running; see the module's doc)
    redirected = True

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


@functools.cache
def _c_fflush():
    """libc's ``fflush``, looked up once (each ``ctypes.CDLL`` makes new function classes: memory that
    grew with every read), or None where there is no libc to ask."""
    try:
        import ctypes

        return ctypes.CDLL(None).fflush
    except (OSError, AttributeError, ImportError):  # pragma: no cover
        return None


def _flush_c_stdio() -> None:
    """Flush the C library's stdout buffer into the scratch file, not into the real stdout later."""
    fflush = _c_fflush()
    if fflush is not None:
        fflush(None)


def _read_sink(start: int) -> str:
    size = os.lseek(_sink, 0, os.SEEK_END) - start
    if size <= 0:
        return ""
    os.lseek(_sink, start, os.SEEK_SET)
    return os.read(_sink, min(size, 1 << 16)).decode("utf-8", "replace")


@contextmanager
def library_output():
    """Capture file descriptors 1 and 2 for the block; yields a :class:`Said` (re-entrant)."""
    global _depth, _sink, _redirected
    said = Said()
    with capture_lock:
        if _depth:  # inside a capture on this thread: this block's share of the same scratch file
            said.redirected = _redirected
            _flush_c_stdio()
            start = os.lseek(_sink, 0, os.SEEK_END)
            try:
                yield said
            finally:
                _flush_c_stdio()
                said.text = _read_sink(start)
            return
        if _sink is None:
            fd, name = tempfile.mkstemp(prefix="rgbaz-said-")
            os.unlink(name)
            _sink = fd
        os.ftruncate(_sink, 0)
        os.lseek(_sink, 0, os.SEEK_SET)
        _redirected = said.redirected = may_redirect()
        if not said.redirected:
            _depth += 1
            try:
                with python_output_to(_sink):
                    yield said
            finally:
                _depth -= 1
                said.text = _read_sink(0)
            return
        if not streams_separated():  # Python's streams write to 1 and 2: what they hold goes out first
            for stream in (sys.stdout, sys.stderr):
                try:
                    if stream is not None:
                        stream.flush()
                except (OSError, ValueError, AttributeError):
                    pass
        _flush_c_stdio()  # the C library's buffers too: printed before the block, not in it
        saved = [os.dup(1), os.dup(2)]
        os.dup2(_sink, 1)
        os.dup2(_sink, 2)
        _depth += 1
        try:
            with python_output_to(_sink):  # this thread's sys.stdout/sys.stderr text (the bindings' warnings)
                yield said
        finally:
            _flush_c_stdio()
            _depth -= 1
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            said.text = _read_sink(0)


def library_warning(said: Said, path: str, *names: str) -> None:
    """What a library printed during a read that still succeeded, as one rgbaz warning."""
    from ..core.messages import warn

    line = said.first_line(path, *names)
    if line:
        warn(f"{path}: {line}")
