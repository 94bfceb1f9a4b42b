"""Atomic output: write a temporary file beside the target, then rename it into place.

A reader never sees a half-written frame, and a failed or killed run leaves
the old file as it was.  ``-`` (standard output) is written to a temporary
file first too, and copied out only once it is complete.
"""
from __future__ import annotations

import os
import shutil
import sys
import tempfile
from dataclasses import dataclass

from ..errors import UsageError, WorkError


@dataclass
class AtomicTarget:
    """A temporary file beside ``path`` that becomes ``path`` on :meth:`commit`.

    ``-`` writes to a temporary file that is copied to stdout on commit.
    """

    path: str
    no_clobber: bool = False

    def __post_init__(self):
        if self.path != "-":
            d = os.path.dirname(os.path.abspath(self.path))
            if not os.path.isdir(d):
                raise WorkError("cannot write: folder does not exist", self.path)
            if self.no_clobber and os.path.exists(self.path):
                raise UsageError("exists and --no-clobber was given", self.path)
            fd, self.tmp = tempfile.mkstemp(prefix=".rgbaz-", suffix=".exr.tmp", dir=d)
        else:
            fd, self.tmp = tempfile.mkstemp(prefix="rgbaz-stdout-", suffix=".exr")
        os.close(fd)

    def commit(self):
        if self.path == "-":
            with open(self.tmp, "rb") as fh:
                shutil.copyfileobj(fh, sys.stdout.buffer)
            sys.stdout.buffer.flush()
            os.unlink(self.tmp)
        else:
            # mkstemp creates the file 0600; a finished output gets the mode any new file would
            os.chmod(self.tmp, 0o666 & ~_umask())
            os.replace(self.tmp, self.path)

    def abort(self):
        try:
            os.unlink(self.tmp)
        except OSError:
            pass


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def atomic_write(path: str, fill, no_clobber: bool = False, wrap_errors: bool = True) -> None:
    """Call ``fill(tmp)`` to write a temporary file beside ``path``, then rename it into place.

    On failure the temporary file is removed and the old ``path`` is left as
    it was; OSError (and, with ``wrap_errors``, any other error of the
    writer) becomes a :class:`WorkError` naming ``path``.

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
    target = AtomicTarget(path, no_clobber)
    try:
        fill(target.tmp)
        target.commit()
    except OSError as e:
        target.abort()
        raise WorkError(f"cannot write: {e.strerror or e}", path) from None
    except Exception as e:
        target.abort()
        if not wrap_errors:
            raise
        raise WorkError(f"cannot write: {e}", path) from None
