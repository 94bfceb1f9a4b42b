"""Layer specs and the paths behind them.

A layer is named ``FILE`` or ``FILE:NAME`` (NAME is a part name, a view or
a channel prefix; the readers resolve it).  The readers open a file more
than once and seek in it, so an input that can be read only once is spooled
into a temporary file first, once per run: ``-`` (standard input), a named
FIFO, a character device such as ``/dev/stdin``, or a process substitution
(``<(cat a.exr)``).  The spool is unlinked as soon as it is made (on Linux;
elsewhere removed at exit), so no copy is ever left behind.
"""
from __future__ import annotations

import os
import stat
import sys

from ..core.errors import InputError
from .tempfiles import anonymous_file

#: bytes every EXR file starts with
EXR_MAGIC = b"\x76\x2f\x31\x01"


def as_spec(x, what: str = "input") -> str:
    """A layer spec (``FILE[:NAME]``) from a ``str`` or an :class:`os.PathLike`; anything else (a layer, an
    array) is a :class:`~rgbaz.core.errors.UsageError` naming ``what``: the operations that stream their
    inputs from files take only paths.

    >>> import pathlib
    >>> as_spec(pathlib.Path("a.exr"))
    'a.exr'
    """
    from ..core.errors import UsageError

    if isinstance(x, str):
        return x
    if isinstance(x, os.PathLike):
        path = os.fspath(x)
        return path if isinstance(path, str) else os.fsdecode(path)
    raise UsageError(f"{what} must be a file name (str or path), got {type(x).__name__}")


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


#: path -> the spool it was read into (kept open for the life of the process)
_spooled: dict[str, str] = {}


def _read_once(path: str) -> bool:
    """True for inputs that can be read only once: stdin, FIFOs, character devices, sockets."""
    if path == "-":
        return True
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISFIFO(mode) or stat.S_ISCHR(mode) or stat.S_ISSOCK(mode)


def _spool(path: str) -> str:
    if path == "-":
        src = sys.stdin.buffer if sys.stdin is not None else None
        if src is None or getattr(sys.stdin, "rgbaz_closed", False):
            raise InputError("standard input is closed", "-")
        close = False
    else:
        try:
            src = open(path, "rb")
        except OSError as e:
            raise InputError(f"cannot be opened: {e.strerror or e}", path) from None
        close = True
    fd, real = anonymous_file("in-")
    try:
        # not an EXR: keep only the first bytes, so /dev/zero or a text stream is refused at once
        head = src.read(len(EXR_MAGIC))
        os.write(fd, head)
        if head == EXR_MAGIC:
            while True:
                block = src.read(1 << 20)
                if not block:
                    break
                view = memoryview(block)
                while view:
                    view = view[os.write(fd, view):]
    except OSError as e:
        raise InputError(f"cannot be read: {e.strerror or e}", path) from None
    finally:
        if close:
            src.close()
    return real


def local_path(path: str) -> str:
    """A path the readers can open and seek in; an input that can be read only once is spooled once.

    >>> local_path("beauty.exr")
    'beauty.exr'
    """
    if path in _spooled:
        return _spooled[path]
    if not _read_once(path):
        return binding_path(path)
    _spooled[path] = _spool(path)
    return _spooled[path]


def binding_path(path: str) -> str:
    """A name of ``path`` the C++ bindings take.  They take only UTF-8 text, while a POSIX file name
    is any bytes (Python keeps the others as surrogates, os.fsdecode): such a file is read through a
    UTF-8 symbolic link to it in the temporary folder, with the same extension (OpenImageIO picks the
    format by it), made once per run and removed at exit."""
    try:
        path.encode("utf-8")
        return path
    except UnicodeEncodeError:
        pass
    if path in _aliases:
        return _aliases[path]
    import tempfile
    import uuid

    from .tempfiles import live_temps, temp_prefix

    ext = os.path.splitext(path)[1]
    try:
        ext.encode("utf-8")
    except UnicodeEncodeError:
        ext = ""
    alias = os.path.join(tempfile.gettempdir(), f"{temp_prefix(False)}{uuid.uuid4().hex[:8]}.tmp{ext}")
    try:
        os.symlink(os.path.abspath(path), alias)
    except OSError as e:
        raise InputError(f"cannot be read: its name is not UTF-8 and no link to it can be made ({e.strerror or e})",
                         path) from None
    live_temps.add(alias)
    _aliases[path] = alias
    return alias


#: path (not UTF-8) -> the UTF-8 link the bindings read it through
_aliases: dict[str, str] = {}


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

    from ..core.errors import InputError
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
