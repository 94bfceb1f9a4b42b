"""rgbaz's temporary files: named so that a later run can tell they are stale, and removed on exit.

Every temporary file is named ``.rgbaz-HOST-PID-XXXXXXXX.tmp...`` (beside an
output) or ``rgbaz-HOST-PID-...`` (in ``$TMPDIR``).  The ones this process
made are removed at exit (and, through the CLI's signal handler, on
SIGINT/SIGTERM/SIGHUP); after a SIGKILL, :func:`clean_stale` in the next run
removes those whose process is gone.  Spools of inputs that can be read only
once are :func:`anonymous_file` s: unlinked at once on Linux, so not even a
SIGKILL leaves them behind.
"""
from __future__ import annotations

import atexit
import os
import re
import shutil
import tempfile
import time

#: a dead process's temporary file is removed once it is this old (seconds)
STALE_SECONDS = 300
TEMP_PREFIX = ".rgbaz-"
_STALE_NAME = re.compile(r"^\.?rgbaz-(?P<host>[A-Za-z0-9_]*)-(?P<pid>\d+)-[^/]*\.tmp")
#: the staging folders that ``--parallel`` and ``--scheduler`` runs of earlier versions made beside the
#: outputs (``.rgbaz-staging-PID-XXXXXXXX``, no host in the name): removed once stale, like the files
_STALE_STAGING = re.compile(r"^\.rgbaz-staging-(?P<pid>\d+)-[0-9a-f]{8}\Z")

#: temporary files of this process that are not yet renamed into place or removed
live_temps: set[str] = set()


def remove_live_temps() -> None:
    """Remove this process's temporary files now (at exit, and in a ``--parallel`` worker told to stop)."""
    for p in list(live_temps):
        try:
            os.unlink(p)
        except OSError:
            pass
        live_temps.discard(p)


atexit.register(remove_live_temps)


def _host_tag() -> str:
    # uname's node name is what socket.gethostname() returns on POSIX, without importing socket (start-up)
    return re.sub(r"[^A-Za-z0-9]", "_", os.uname().nodename or "host")[:32]


def temp_prefix(dotted: bool = True) -> str:
    """``.rgbaz-HOST-PID-``: what every temporary file of this process is named with."""
    return f"{TEMP_PREFIX if dotted else TEMP_PREFIX[1:]}{_host_tag()}-{os.getpid()}-"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        return True
    except OSError:
        return True
    return True


def clean_stale(folder: str, now: float | None = None, pids=None) -> list[str]:
    """Remove rgbaz temporary files in ``folder`` left by killed runs; returns the names removed.

    Only files of this host whose PID is not alive and that were last
    modified :data:`STALE_SECONDS` or more ago: a run writing on another
    machine (a shared folder) or still alive is never touched.  ``pids``: the
    PIDs of processes that this run started and saw end (``--parallel``'s
    workers): their files go at once, whatever their age.  Staging folders of
    earlier versions' ``--parallel`` runs (``.rgbaz-staging-PID-*``) whose
    process is gone go too, under the same age rule.
    """
    removed = []
    host = _host_tag()
    now = time.time() if now is None else now
    ours = set(pids or ())
    try:
        entries = os.scandir(folder)
    except OSError:
        return removed
    with entries:
        for e in entries:
            if not e.name.startswith((TEMP_PREFIX, TEMP_PREFIX[1:])):
                continue
            m = _STALE_NAME.match(e.name)
            if not m:
                _clean_staging(e, now, removed)
                continue
            pid = int(m["pid"])
            if m["host"] != host or _pid_alive(pid):
                continue
            try:
                if not e.is_file(follow_symlinks=False):
                    continue
                if pid not in ours and now - e.stat(follow_symlinks=False).st_mtime < STALE_SECONDS:
                    continue
                os.unlink(e.path)
                removed.append(e.name)
            except OSError:
                pass
    return removed


def _clean_staging(e: os.DirEntry, now: float, removed: list) -> None:
    m = _STALE_STAGING.match(e.name)
    if not m or _pid_alive(int(m["pid"])):
        return
    try:
        if not e.is_dir(follow_symlinks=False) or now - e.stat(follow_symlinks=False).st_mtime < STALE_SECONDS:
            return
    except OSError:
        return
    shutil.rmtree(e.path, ignore_errors=True)
    if not os.path.lexists(e.path):
        removed.append(e.name)


def anonymous_file(prefix: str = "rgbaz-") -> tuple[int, str]:
    """A read-write temporary file that leaves nothing behind: ``(fd, path to open it by)``.

    On Linux the file is unlinked at once and opened through
    ``/proc/self/fd/N`` (even SIGKILL leaves no copy); elsewhere it keeps a
    name in ``$TMPDIR`` that is removed at exit.  The fd stays open for the
    life of the process, or until :func:`close_anonymous`.
    """
    folder = tempfile.gettempdir()
    clean_stale(folder)
    fd, name = tempfile.mkstemp(prefix=temp_prefix(dotted=False) + prefix, suffix=".tmp", dir=folder)
    proc = f"/proc/self/fd/{fd}"
    if os.path.exists(proc):
        os.unlink(name)
        return fd, proc
    live_temps.add(name)
    return fd, name


def close_anonymous(fd: int, path: str) -> None:
    try:
        os.close(fd)
    except OSError:
        pass
    if not path.startswith("/proc/"):
        try:
            os.unlink(path)
        except OSError:
            pass
        live_temps.discard(path)
