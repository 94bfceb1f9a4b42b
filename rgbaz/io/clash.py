"""No output overwrites an input: the files a run writes, checked against the files it reads, before any work.

:func:`check_writes` is the one check every command makes (the shot planner,
:mod:`rgbaz.shot.plan`, calls it for every command, single frame or shot; a
command that plans its own files calls it with its own lists).  It takes
every file the run reads (each frame of every input pattern, static inputs,
mattes, ``--static``, sub-frames, ``--light-view``, ``--onto``, a card's
``--like`` and texture) and every file it writes (each frame's output, side
outputs such as ``--debug-coverage`` or ``--report``, the JSON log), and
raises :class:`~rgbaz.core.errors.UsageError` (exit 2), naming both files, for:

* a write that is a read.  Names are compared as the file system resolves
  them, not as they are spelled: each folder by its device and inode (a
  symlinked or bind-mounted folder, ``..`` and relative names are seen
  through), a name that is a symlink by its target (the atomic writer writes
  through symlinks), a name in a folder that ignores case (macOS, Windows
  shares) in lower case, and a written file that exists already by device
  and inode against the inputs (a hard link).  ``in_place`` names writes
  that may be an input: a single frame's ``-o``, whose inputs are read
  completely before the output is renamed into place;
* two writes of one file (``-o`` and ``--json-log``; an output pattern and a
  side output's pattern): one would replace the other;
* a write into a folder that does not exist, or through a name that is not a
  folder: bad usage, said before any work (rgbaz does not create folders).

Streams are not files and are not compared: ``-``, character devices
(``/dev/null``, ``/dev/stdout``), FIFOs and sockets.

Cost, for shots of 100,000 frames: one ``stat`` and one listing
(``os.scandir``, which gives each entry's type and inode number without a
``stat``) per folder, string and set work per file, and a ``stat`` only for
names that are symlinks and for a written file whose inode number is an
input's.

>>> check_writes(["a.exr", "b.exr"], [("out.exr", "-o")])
>>> check_writes(["a.exr"], [("a.exr", "-o")], in_place={"a.exr"})
>>> check_writes(["a.exr"], [("a.exr", "--json-log")])
Traceback (most recent call last):
...
rgbaz.core.errors.UsageError: a.exr: --json-log names the input a.exr: writing it would overwrite the input
"""
from __future__ import annotations

import errno
import itertools
import os
import stat

from ..core.errors import UsageError

__all__ = ["check_writes", "check_folder"]


def _split(path: str) -> tuple[str, str]:
    """(folder, name) of ``path``, as os.path.split but cheaper (it runs once per file of a shot)."""
    head, sep, name = path.rpartition(os.sep)
    return head or sep, name


class _Folder:
    """One folder, listed once: its identity, its symlinks, its regular files (name -> inode number, as
    the listing gives it) and its other entries; ``fold``: the file system ignores case here."""

    def __init__(self, path: str, ident: tuple):
        self.ident = ident
        self.links, self.files, self.other = set(), {}, set()
        self.fold = False
        try:
            with os.scandir(path or ".") as entries:
                for e in entries:
                    try:  # the entry's type and inode come with the listing on Linux: no stat per file
                        if e.is_symlink():
                            self.links.add(e.name)
                        elif e.is_file(follow_symlinks=False):
                            self.files[e.name] = e.inode()
                        else:
                            self.other.add(e.name)
                    except OSError:
                        self.other.add(e.name)
        except OSError:
            return  # unreadable: names are still compared by the folder's identity and their spelling
        self.fold = self._ignores_case(path)
        if self.fold:
            self.links = {n.lower() for n in self.links}
            self.files = {n.lower(): i for n, i in self.files.items()}
            self.other = {n.lower() for n in self.other}

    def _ignores_case(self, path: str) -> bool:
        """True when a name with its case swapped is the same entry (macOS, Windows shares, vfat)."""
        for name in itertools.chain(self.files, self.links, self.other):
            swapped = name.swapcase()
            if swapped == name:
                continue
            if swapped in self.files or swapped in self.links or swapped in self.other:
                return False
            try:
                a, b = os.lstat(os.path.join(path, name)), os.lstat(os.path.join(path, swapped))
            except OSError:
                return False
            return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)
        return False


class _Files:
    """What the check learns of the file system, each thing once: folder identities and listings."""

    def __init__(self):
        self._ids: dict = {}
        self._why: dict = {}
        self._folders: dict = {}  # identity -> _Folder
        self._named: dict = {}  # folder as spelled -> _Folder or None

    def folder_id(self, folder: str):
        """(st_dev, st_ino) of ``folder`` ("" is the working folder), or None when it is not a folder."""
        try:
            return self._ids[folder]
        except KeyError:
            pass
        try:
            st = os.stat(folder or ".")
            ident = (st.st_dev, st.st_ino) if stat.S_ISDIR(st.st_mode) else None
            why = None if ident else f"{folder} is not a folder"
        except OSError as e:
            ident = None
            why = (f"the folder {folder} does not exist" if e.errno == errno.ENOENT
                   else f"{folder} is not a folder" if e.errno == errno.ENOTDIR
                   else f"the folder {folder} cannot be used: {e.strerror or e}")
        self._ids[folder], self._why[folder] = ident, why
        return ident

    def why(self, folder: str) -> str:
        """Why :meth:`folder_id` found no folder there."""
        return self._why.get(folder) or f"the folder {folder} does not exist"

    def folder(self, folder: str) -> _Folder | None:
        """The listed folder ``folder`` names, or None when it is not a folder."""
        try:
            return self._named[folder]
        except KeyError:
            pass
        ident = self.folder_id(folder)
        f = None
        if ident is not None:
            f = self._folders.get(ident)  # by identity: "out", "./out" and a symlink to it are listed once
            if f is None:
                f = self._folders[ident] = _Folder(folder, ident)
        self._named[folder] = f
        return f

    def key(self, path: str):
        """``(key, inode)`` naming the file ``path`` resolves to (``inode``: (st_dev, inode number) when it
        exists as a regular file, else None), or None for a stream (a device, FIFO or socket, not a file)."""
        where, sep, name = path.rpartition(os.sep)
        f = self._named.get(where or sep)
        if f is None:
            f = self.folder(where or sep)
            if f is None:
                return ("path", os.path.abspath(path)), None
        if f.fold:
            name = name.lower()
        if name in f.links:
            return self._link_key(path)
        ino = f.files.get(name)
        if ino is None and name in f.other:
            return None
        return (f.ident, name), (f.ident[0], ino) if ino is not None else None

    def _link_key(self, path: str):
        real = os.path.realpath(path)
        try:
            st = os.stat(real)
        except OSError:
            st = None  # dangling: writing it creates the target
        if st is not None and not stat.S_ISREG(st.st_mode):
            return None
        rwhere, rname = _split(real)
        rf = self.folder(rwhere)
        if rf is None:
            return ("path", real), None
        return (rf.ident, rname.lower() if rf.fold else rname), (st.st_dev, st.st_ino) if st else None


def _shown(path: str, other: str) -> str:
    return other + ("" if other == path else " (the same file)")


def check_folder(path: str, what: str = "-o", files: _Files | None = None) -> None:
    """Refuse (UsageError, exit 2) a written ``path`` whose folder does not exist or is not a folder.

    >>> check_folder("no/such/folder/out.exr")
    Traceback (most recent call last):
    ...
    rgbaz.core.errors.UsageError: no/such/folder/out.exr: cannot write (-o): the folder no/such/folder does not exist
    """
    if not path or path == "-":
        return
    files = files or _Files()
    folder = os.path.dirname(path)
    if files.folder_id(folder) is None:
        raise UsageError(f"cannot write ({what}): {files.why(folder)}", path)


def check_writes(reads, writes, in_place=()) -> None:
    """Refuse, before any work, a run that would overwrite one of its inputs (see the module text).

    ``reads``: the paths of every file the run reads (``None`` and ``-`` are left out).
    ``writes``: ``(path, what)`` for every file it writes, ``what`` the option that names it
    (``-o``, ``--json-log``, ``--debug-coverage``), said in the error.
    ``in_place``: paths among the writes that may be an input too.
    """
    files = _Files()
    read_at: dict = {}
    read_inodes: dict = {}
    for path, _, key, ino in _keyed(files, ((p, None) for p in reads)):
        if key not in read_at:
            read_at[key] = path
            if ino is not None:
                read_inodes.setdefault(ino, path)
    in_place = set(in_place)
    written: dict = {}
    for path, what, key, ino in _keyed(files, writes):
        if key[0] == "path":  # no folder there
            check_folder(path, what, files)
        if key in written:
            other, other_what = written[key]
            raise UsageError(f"{what} and {other_what} both write {_shown(path, other)}: one would replace the "
                             "other", path)
        written[key] = (path, what)
        if path in in_place:
            continue
        if key in read_at:
            raise UsageError(f"{what} names the input {_shown(path, read_at[key])}: writing it would overwrite "
                             "the input", path)
        # the same file under another name (a hard link): the listing's inode numbers say where to look,
        # stat says for sure
        read = read_inodes.get(ino) if ino is not None else None
        if read is not None and _same_file(path, read):
            raise UsageError(f"{what} names the input {read} (the same file: one device and inode): writing it "
                             "would overwrite the input", path)


def _keyed(files: _Files, named):
    """``(path, what, key, inode)`` for each ``(path, what)`` that names a file (``None`` and ``-``,
    the streams, are left out)."""
    for path, what in named:
        if not path or path == "-":
            continue
        k = files.key(path)
        if k is not None:
            yield path, what, *k


def _same_file(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False
