"""Atomic output: write a temporary file beside the target, check it, then rename it into place.

What a run promises about its output (docs/reliability.md):

* **complete or untouched**: the temporary file is flushed and fsync'ed, its
  size read back and its structure checked (an EXR's headers and chunk
  tables with :func:`rgbaz.io.validate.check_written`, another format by
  reading it back with OpenImageIO) before it is renamed over the output.
  A full disk, a quota or an I/O error is a :class:`~rgbaz.core.errors.WorkError`
  naming the output (exit 1), and the old file stays as it was;
* **the path is what it says**: a symlink is written through (its target
  gets the atomic write); a character device or a FIFO is streamed to (the
  complete file is made first, then copied; never replaced by a regular
  file); a folder, block device or socket is refused; ``-`` is standard
  output, refused when it is a terminal or closed; an empty path is refused;
* ``no_clobber`` creates the output with a hard link, which fails if the
  name exists, so of two concurrent runs exactly one wins (the other gets a
  :class:`~rgbaz.core.errors.UsageError`, exit 2);
* **nothing left behind**: every temporary file this process made is removed
  on failure, on exit and on SIGINT/SIGTERM (the CLI turns those into
  exceptions that unwind through here).  Temporary files are named
  ``.rgbaz-HOST-PID-XXXXXXXX.tmp.EXT``; after a SIGKILL the next run writing
  into that folder removes the ones whose process is gone (same host, PID
  not alive) and that are older than :data:`STALE_SECONDS`.

``RGBAZ_TEST_COMMIT_DELAY=SECONDS`` (for tests only) sleeps after the
temporary file is complete and checked, before the rename: the moment a
signal test wants to hit.
"""
from __future__ import annotations

import errno
import os
import stat
import sys
import tempfile
import time

from ..core.errors import RgbazError, UsageError, WorkError
from .tempfiles import live_temps, anonymous_file, clean_stale, close_anonymous, temp_prefix

# --------------------------------------------------------------------------- the output path

#: how an output path is written
FILE, STDOUT, STREAM = "file", "stdout", "stream"


def _stdout_closed() -> bool:
    out = sys.stdout
    return out is None or getattr(out, "rgbaz_closed", False)


def resolve_output(path: str, no_clobber: bool = False) -> tuple[str, str]:
    """``(kind, where)`` for an output path, or the error that refuses it.

    kind :data:`FILE` (``where``: the regular file to replace, symlinks
    resolved), :data:`STDOUT` or :data:`STREAM` (a character device or FIFO,
    written in place).  Checked before any work is done, and again when the
    output is written.
    """
    if path is None or path == "":
        raise UsageError("the output path is empty (-o '')")
    if path == "-":
        if _stdout_closed():
            raise WorkError("standard output is closed: nothing can be written to it", "-")
        try:
            tty = sys.stdout.isatty()
        except (ValueError, OSError):
            tty = False
        if tty:
            raise UsageError("standard output is a terminal: redirect it (-o - > out.exr) or give a file name",
                             "-")
        return STDOUT, "-"
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise UsageError("is a symlink loop", path) from None
        if e.errno == errno.ENOTDIR:
            raise WorkError("cannot write: a part of the path is not a folder", path) from None
        raise WorkError(f"cannot write: {e.strerror or e}", path) from None
    if st is not None:
        mode = st.st_mode
        if stat.S_ISDIR(mode):
            raise UsageError("is a folder, not a file name", path)
        if stat.S_ISCHR(mode):
            _refuse_terminal(path)
            return STREAM, path
        if stat.S_ISFIFO(mode):
            return STREAM, path
        if not stat.S_ISREG(mode):
            kind = "block device" if stat.S_ISBLK(mode) else "socket" if stat.S_ISSOCK(mode) else "special file"
            raise UsageError(f"is a {kind}; rgbaz writes regular files, character devices and FIFOs only", path)
    real = os.path.realpath(path) if os.path.islink(path) else path
    folder = os.path.dirname(os.path.abspath(real))
    if not os.path.isdir(folder):
        raise WorkError("cannot write: folder does not exist", path)
    if no_clobber and st is not None:
        raise UsageError("exists and --no-clobber was given", path)
    return FILE, real


def _refuse_terminal(path: str) -> None:
    try:
        fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK | os.O_NOCTTY)
    except OSError as e:
        raise WorkError(f"cannot write: {e.strerror or e}", path) from None
    try:
        if os.isatty(fd):
            raise UsageError("is a terminal; redirect the output to a file", path)
    finally:
        os.close(fd)


def same_output(a: str | None, b: str | None) -> bool:
    """True when two output paths name the same file (after symlinks), or are both ``-``."""
    if not a or not b:
        return False
    if a == "-" or b == "-":
        return a == b
    ra, rb = os.path.realpath(a), os.path.realpath(b)
    if ra == rb:
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


# --------------------------------------------------------------------------- checking what was written

def check_image(tmp: str, path: str) -> None:
    """Another image format: OpenImageIO can open and read back every pixel of it."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(tmp)
    if inp is None:
        oiio.geterror()
        raise WorkError("cannot write: the written file cannot be read back; is the disk full?", path)
    try:
        ok = inp.read_image("uint8") is not None
        inp.geterror()
    finally:
        inp.close()
    if not ok:
        raise WorkError("cannot write: the written file is incomplete; is the disk full?", path)


CHECKS = {"image": check_image, None: None}


def _sync_and_size(fd: int, path: str) -> int:
    try:
        os.fsync(fd)
    except OSError as e:
        if e.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EROFS):  # a file system without fsync
            raise WorkError(f"cannot write: {e.strerror or e}", path) from None
    return os.fstat(fd).st_size


def _test_delay() -> None:
    delay = os.environ.get("RGBAZ_TEST_COMMIT_DELAY")
    if delay:
        time.sleep(float(delay))


# --------------------------------------------------------------------------- the target

class AtomicTarget:
    """A temporary file that becomes ``path`` on :meth:`commit` (see the module text).

    ``tmp`` is the name the writer writes to; ``check`` is a function
    ``check(tmp, path)`` raising :class:`WorkError` (the EXR writers pass
    :func:`rgbaz.io.validate.check_written`), ``"image"`` (read it back with
    OpenImageIO) or None (only flushed, and not empty).  ``suffix`` is the
    temporary file's extension (default: the output's), for writers that
    choose the format by the name.
    """

    def __init__(self, path: str, no_clobber: bool = False, check=None, suffix: str | None = None):
        self.path = path
        self.no_clobber = no_clobber
        self.check = CHECKS.get(check, check) if not callable(check) else check
        self.kind, self.real = resolve_output(path, no_clobber)
        ext = suffix if suffix is not None else (os.path.splitext(path)[1] if self.kind == FILE else ".exr")
        if self.kind == FILE:
            folder = os.path.dirname(os.path.abspath(self.real))
            clean_stale(folder)
            try:
                fd, self.tmp = tempfile.mkstemp(prefix=temp_prefix(), suffix=".tmp" + ext, dir=folder)
            except OSError as e:
                raise WorkError(f"cannot write: {e.strerror or e}", path) from None
            live_temps.add(self.tmp)
            os.close(fd)
            self._fd = None
        else:
            self._fd, self.tmp = anonymous_file("out-")

    # the streaming kinds write the finished file to the stream
    def _stream_out(self, fd: int) -> None:
        if self.kind == STDOUT:
            if _stdout_closed():
                raise WorkError("standard output is closed: nothing can be written to it", "-")
            out = sys.stdout.buffer
            _copy_fd(fd, out.write)
            out.flush()
            return
        dest = os.open(self.real, os.O_WRONLY | os.O_NOCTTY)  # a FIFO: waits for its reader
        try:
            _copy_fd(fd, lambda b: _write_all(dest, b))
        finally:
            os.close(dest)

    def commit(self) -> None:
        """Check the finished temporary file and put it in place (or stream it out)."""
        try:
            fd = os.open(self.tmp, os.O_RDONLY) if self._fd is None else os.dup(self._fd)
        except OSError as e:
            raise WorkError(f"cannot write: {e.strerror or e}", self.path) from None
        try:
            size = _sync_and_size(fd, self.path)
            if size == 0:
                raise WorkError("cannot write: nothing was written (0 bytes); is the disk full?", self.path)
            if self.check is not None:
                self.check(self.tmp, self.path)
            _test_delay()
            if self.kind != FILE:
                os.lseek(fd, 0, os.SEEK_SET)
                try:
                    self._stream_out(fd)
                except OSError as e:
                    raise WorkError(f"cannot write: {e.strerror or e}", self.path) from None
                self.abort()
                return
        finally:
            os.close(fd)
        # mkstemp creates the file 0600; a finished output gets the mode any new file would
        os.chmod(self.tmp, 0o666 & ~_umask())
        if self.no_clobber:
            self._link_new()
        else:
            try:
                os.replace(self.tmp, self.real)
            except IsADirectoryError:
                raise UsageError("is a folder, not a file name", self.path) from None
        live_temps.discard(self.tmp)

    def _link_new(self) -> None:
        """Give the temporary file the output's name only if that name does not exist (no race)."""
        try:
            os.link(self.tmp, self.real)
        except FileExistsError:
            raise UsageError("exists and --no-clobber was given (another run wrote it meanwhile)",
                             self.path) from None
        except OSError as e:
            if e.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
                raise
            # a file system without hard links: claim the name exclusively, then rename over the claim
            try:
                os.close(os.open(self.real, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            except FileExistsError:
                raise UsageError("exists and --no-clobber was given (another run wrote it meanwhile)",
                                 self.path) from None
            os.replace(self.tmp, self.real)
            return
        os.unlink(self.tmp)

    def abort(self) -> None:
        """Remove the temporary file (the output is left as it was)."""
        if self._fd is not None:
            close_anonymous(self._fd, self.tmp)
            self._fd = None
            return
        try:
            os.unlink(self.tmp)
        except OSError:
            pass
        live_temps.discard(self.tmp)


def _write_all(fd: int, data) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _copy_fd(fd: int, write) -> None:
    while True:
        block = os.read(fd, 1 << 20)
        if not block:
            return
        write(block)


def _without(msg: str, tmp: str) -> str:
    """A library's message without the temporary file's name (the error already names the output)."""
    for name in (f' "{tmp}"', f" '{tmp}'", f" {tmp}", tmp, f' "{os.path.abspath(tmp)}"', os.path.abspath(tmp)):
        msg = msg.replace(name, "")
    return " ".join(msg.split()) or "write failed"


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def atomic_write(path: str, fill, no_clobber: bool = False, wrap_errors: bool = True, check=None,
                 suffix: str | None = None) -> None:
    """Call ``fill(tmp)`` to write a temporary file, check it, then rename it to ``path``.

    On any failure (and on SIGINT/SIGTERM, which the CLI raises as
    exceptions) the temporary file is removed and the old ``path`` is left as
    it was; OSError (and, with ``wrap_errors``, any other error of the
    writer) becomes a :class:`WorkError` naming ``path``.  ``check`` and
    ``suffix``: see :class:`AtomicTarget`.

    >>> import os, tempfile
    >>> def fill(tmp):
    ...     with open(tmp, "w") as fh:
    ...         fh.write("done")
    >>> with tempfile.TemporaryDirectory() as d:
    ...     atomic_write(os.path.join(d, "a.txt"), fill)
    ...     with open(os.path.join(d, "a.txt")) as fh:
    ...         print(fh.read(), os.listdir(d))
    done ['a.txt']
    """
    target = AtomicTarget(path, no_clobber, check=check, suffix=suffix)
    try:
        try:
            fill(target.tmp)
        except OSError as e:
            raise WorkError(f"cannot write: {_without(e.strerror or str(e), target.tmp)}", path) from None
        except RgbazError:
            raise
        except Exception as e:
            if not wrap_errors:
                raise
            raise WorkError(f"cannot write: {_without(str(e), target.tmp)}", path) from None
        target.commit()
    except BaseException:
        target.abort()
        raise
