"""Who writes to file descriptors 1 and 2: Python's standard streams apart from the C libraries.

OpenEXR and OpenImageIO print their complaints about a damaged file straight
onto descriptors 1 and 2 (the OpenEXR bindings print theirs through
``sys.stdout``); :func:`rgbaz.io.quiet.library_output` catches that text by
pointing both descriptors at a scratch file for the length of one decode.
Those descriptors belong to the whole process, so anything another thread
printed through them meanwhile (a shot's progress lines, ``diff``'s reports,
the JSON lines on stdout) would land in the scratch file and be lost.

The rule, so that a capture never takes another thread's output:

* :func:`separate_streams` (the command line runs inside it) gives
  ``sys.stdout`` and ``sys.stderr`` descriptors of their own, duplicates of
  1 and 2 (the same terminal, pipe or file, the same encoding, buffering and
  ``isatty()``).  From then on Python-level output (``print``, ``click.echo``,
  warnings, tracebacks, the progress bar) never passes through 1 and 2, and a
  capture may redirect them while other threads run.  It takes what C code
  writes on 1 and 2, and what the capturing thread alone writes to
  ``sys.stdout`` and ``sys.stderr`` (:func:`python_output_to`).
* Without it (rgbaz imported by a script, a notebook, a Dask worker) rgbaz
  redirects 1 and 2 only while the capturing thread is the only Python
  thread: nobody else can print meanwhile.  With other threads alive it does
  not redirect them at all, and what C code prints reaches the terminal as it
  was written; what the capturing thread writes to ``sys.stdout`` and
  ``sys.stderr`` (the bindings' warning that a chunk is damaged, which
  :func:`rgbaz.io.exr._read_whole_part` looks for) is still taken, and only
  that thread's.
* Every capture holds :data:`capture_lock` (re-entrant), so the captured text
  belongs to exactly one block on one thread.

What may still reach a capture: text that C code on another thread writes on
descriptors 1 and 2 during it (rgbaz calls nothing that prints outside a
damaged read), and writes through a stream object made on descriptor 1 or 2
before :func:`separate_streams` (``sys.__stdout__``, ``os.write(1, ...)``).
"""
from __future__ import annotations

import io
import os
import sys
import threading
from contextlib import contextmanager

#: held for the whole of every capture of descriptors 1 and 2 (re-entrant on the same thread)
capture_lock = threading.RLock()

_separated = 0  # how many separate_streams() blocks are open (with neither stream on 1 or 2)
_local = threading.local()  # .fd: where this thread's sys.stdout/sys.stderr text goes while it captures


def _writes_to(stream, fd: int) -> bool:
    """True when ``stream`` writes to descriptor ``fd`` itself."""
    try:
        return stream is not None and stream.fileno() == fd
    except Exception:  # noqa: BLE001 - io.UnsupportedOperation, a closed stream, rgbaz's _ClosedStream
        return False


def _duplicate(stream, fd: int) -> io.TextIOWrapper:
    """A text stream like ``stream`` on a new duplicate of ``fd`` (not inherited by child processes)."""
    new = os.dup(fd)
    try:
        raw = io.FileIO(new, "w", closefd=True)
    except OSError:
        os.close(new)
        raise
    text = io.TextIOWrapper(io.BufferedWriter(raw), encoding=stream.encoding, errors=stream.errors,
                            line_buffering=stream.line_buffering,
                            write_through=getattr(stream, "write_through", False))
    raw.name = getattr(stream, "name", new)  # '<stdout>', as repr() showed it
    text.mode = "w"
    return text


class _Routed:
    """``sys.stdout`` / ``sys.stderr`` inside :func:`separate_streams`: text goes to ``stream`` (the
    duplicate descriptor, or a stream that was never on 1 or 2), except on a thread that is capturing
    (:func:`python_output_to`), whose text is the library's it called: the OpenEXR bindings print their
    warnings through ``sys.stdout``, not on descriptor 1."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        fd = getattr(_local, "fd", None)
        if fd is None:
            return self._stream.write(text)
        data = text.encode("utf-8", "replace") if isinstance(text, str) else bytes(text)
        while data:
            data = data[os.write(fd, data):]
        return len(text)

    def writelines(self, lines):
        for line in lines:
            self.write(line)

    def __getattr__(self, name):  # flush, fileno, isatty, encoding, buffer, rgbaz_closed ...
        return getattr(self._stream, name)

    def __repr__(self):
        return repr(self._stream)


@contextmanager
def python_output_to(fd: int):
    """What this thread writes to ``sys.stdout`` and ``sys.stderr`` goes to descriptor ``fd`` for the block;
    other threads' text goes where it always goes (call with :data:`capture_lock` held).  Outside
    :func:`separate_streams` the streams are wrapped in :class:`_Routed` for the block only."""
    installed = []
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if stream is not None and not isinstance(stream, _Routed):
            routed = _Routed(stream)
            setattr(sys, name, routed)
            installed.append((name, stream, routed))
    old = getattr(_local, "fd", None)
    _local.fd = fd
    try:
        yield
    finally:
        _local.fd = old
        for name, stream, routed in installed:
            if getattr(sys, name) is routed:  # unless someone replaced it meanwhile (then it stays a router)
                setattr(sys, name, stream)


def streams_separated() -> bool:
    """True inside :func:`separate_streams`."""
    return _separated > 0


def may_redirect() -> bool:
    """True when descriptors 1 and 2 may point elsewhere for a moment without taking anyone's output
    (call with :data:`capture_lock` held): the streams are separated, or this is the only Python thread."""
    return _separated > 0 or threading.active_count() == 1


@contextmanager
def separate_streams():
    """Run the block with ``sys.stdout`` and ``sys.stderr`` routed per thread (:class:`_Routed`), each on a
    duplicate of descriptor 1 or 2 when it wrote there (a stream that did not, such as a test's capture,
    rgbaz's stand-in for a closed stdout or /dev/null for a closed stderr, keeps its target).  At the end
    the original streams are put back (each duplicate flushed and closed), once no capture is running.
    """
    global _separated
    swapped = []
    with capture_lock:
        for name, fd in (("stdout", 1), ("stderr", 2)):
            stream = getattr(sys, name)
            if stream is None:
                continue
            inner = stream
            if _writes_to(stream, fd):
                try:
                    stream.flush()  # what it holds goes out before what the duplicate will write
                except (OSError, ValueError):
                    pass
                try:
                    inner = _duplicate(stream, fd)
                except OSError:  # no descriptor left: it stays on fd (captures then wait for one thread)
                    pass
            routed = _Routed(inner)
            setattr(sys, name, routed)
            swapped.append((name, stream, routed, inner is not stream))
        counted = not (_writes_to(sys.stdout, 1) or _writes_to(sys.stderr, 2))
        _separated += counted
    try:
        yield
    finally:
        # A capture still running on a daemon thread (a read stopped mid-way) must not see the originals
        # back while 1 and 2 are redirected: wait a little for it, else keep the duplicates in place.
        if capture_lock.acquire(timeout=5.0):
            try:
                _separated -= counted
                for name, stream, routed, owned in reversed(swapped):
                    if getattr(sys, name) is routed:
                        setattr(sys, name, stream)
                    try:
                        if owned:
                            routed.close()  # flushes; a reader that went away (a closed pipe) loses that text
                        else:
                            routed.flush()
                    except (OSError, ValueError):
                        pass
            finally:
                capture_lock.release()
        else:  # pragma: no cover - a decode that hangs on another thread
            for _, _, routed, _ in swapped:
                try:
                    routed.flush()
                except (OSError, ValueError):
                    pass
