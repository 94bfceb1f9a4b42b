"""What a shot says while it runs and when it ends: progress, the JSON log, one summary, the exit status.

Progress goes to stderr: a bar on a terminal, otherwise one line per
frame in a fixed format a farm's log parser can match::

    rgbaz: frame 1001 (1/10) done 0.412 s

(:data:`PROGRESS_RE` matches it).  ``--json-log FILE`` gets one JSON
object per line and frame: frame, index, total, status, inputs, output,
seconds, warnings (and error, reason, timings).  The summary is one line
naming every frame that was not done; with ``--debug`` a failed frame's
traceback is printed before its error line.  Exit status: 0 when every frame
was done or deliberately skipped, 2 when a frame's input was missing or
bad (or the usage was), 1 when a frame failed while working.

If the JSON log cannot be written (a full disk), the run stops: the
reporter raises :class:`StopShot` from whichever thread gave it the
outcome, the scheduler drops the frames not started, and the summary
names the log (exit 1).  If stderr or stdout is gone (``2>&1 | head -1``),
what would be printed there is dropped and the work goes on; the exit
status is what it would have been.
"""
from __future__ import annotations

import errno
import json
import os
import re
import sys
import threading

from ..core.errors import WorkError
from ..core.sequence import frame_ranges
from .task import DONE, FAILED, MISSING, SKIPPED, Outcome

PROGRESS_RE = re.compile(r"^rgbaz: frame (-?\d+) \((\d+)/(\d+)\) (done|skipped|missing|failed) (\d+\.\d+) s$")


class StopShot(BaseException):
    """The run must stop now (the JSON log cannot be written): raised by the reporter.  A BaseException,
    like :class:`~rgbaz.core.errors.Interrupted`, so that no frame's ``except Exception`` takes it for that
    frame's failure."""

    def __init__(self, error: WorkError):
        super().__init__(str(error))
        self.error = error


def _gone(e: BaseException) -> bool:
    """A write failed because the reader of a pipe went away (or the stream was closed)."""
    return isinstance(e, BrokenPipeError) or isinstance(e, ValueError) or (
        isinstance(e, OSError) and e.errno in (errno.EPIPE, errno.ECONNRESET))


def _silence(fd: int) -> None:
    """Point standard descriptor ``fd`` (1 or 2) whose reader is gone at /dev/null: the text still
    buffered, and every later write (a warning, the interpreter's flush at exit), then go nowhere instead
    of failing.  It is the descriptor the stream writes to (the command line's streams write to
    duplicates of 1 and 2, see :mod:`rgbaz.core.stdio`), changed while no capture has 1 and 2 redirected."""
    from ..core.stdio import capture_lock

    stream = sys.stdout if fd == 1 else sys.stderr
    try:
        fd = stream.fileno()
    except Exception:  # noqa: BLE001 - no descriptor of its own (a test's capture): the standard one
        pass
    with capture_lock:
        try:
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, fd)
            os.close(null)
        except OSError:
            pass


class Reporter:
    """Collects outcomes (from any thread) and prints them as they come.

    ``single``: the run is one frame of a command with no frame pattern (on a Dask cluster): it says
    what the single-frame command says (warnings, errors, stdout), with no progress line or summary.
    """

    def __init__(self, command: str, total: int, *, quiet: bool = False, verbose: int = 0, bar=None,
                 json_log=None, err=None, out=None, json_log_path: str | None = None, single: bool = False,
                 debug: bool = False):
        self.command = command
        self.total = total
        self.quiet = quiet
        self.verbose = verbose
        self.single = single
        self._err = err or (lambda s: print(s, file=sys.stderr, flush=True))
        self._out = out or (lambda s: print(s, flush=True))
        self._err_gone = self._out_gone = False
        self.debug = debug  # a failed frame's traceback before its error line (--debug)
        self.json_log = json_log  # an open text file or None
        self.json_log_path = json_log_path
        #: the failure that stopped the run (the JSON log could not be written), or None
        self.failure: WorkError | None = None
        self.outcomes: list[Outcome] = []
        self._lock = threading.Lock()
        self._bar = None
        self._next_stdout = 1
        self._held: dict[int, list] = {}
        if bar is not None and bar is not False and not quiet and total > 1 and not single:
            # ``bar(total, label)`` comes from the front end (the CLI's draws click's bar): the library draws none
            self._bar = bar(total, f"rgbaz {command}")
            self._bar.__enter__()

    def err(self, line: str) -> None:
        """A line on stderr; once its reader is gone, nothing (the work goes on)."""
        if self._err_gone:
            return
        try:
            self._err(line)
        except (OSError, ValueError) as e:
            if not _gone(e):
                raise
            self._err_gone = True
            _silence(2)

    def out(self, text: str) -> None:
        """Text on stdout (diff's reports); once its reader is gone, nothing."""
        if self._out_gone:
            return
        try:
            self._out(text)
        except (OSError, ValueError) as e:
            if not _gone(e):
                raise
            self._out_gone = True
            _silence(1)

    def __call__(self, o: Outcome):
        with self._lock:
            if self.failure is not None:  # the run is stopping: a frame still in flight is not reported
                raise StopShot(self.failure)
            self.outcomes.append(o)
            label = f"frame {o.frame}: " if o.frame is not None else ""
            if not self.quiet:
                for w in o.warnings:
                    self.err(f"rgbaz: warning: {label}{w}")
                for level, msg in o.logs:
                    if self.verbose >= level:
                        self.err(f"rgbaz: {label}{msg}")
            if o.error:
                if self.debug and o.traceback:
                    self.err(o.traceback)
                o.traceback = None  # printed or not wanted: a long shot's failures do not pile up
                self.err(f"rgbaz: error: {label}{o.error}")
            elif o.status == SKIPPED and self.verbose and not self.quiet:
                self.err(f"rgbaz: {label}skipped: {o.reason}")
            self._stdout(o)
            if self._bar is not None:
                try:
                    self._bar.update(1)
                except (OSError, ValueError) as e:
                    if not _gone(e):
                        raise
                    self._err_gone, self._bar = True, None
                    _silence(2)
            elif not self.quiet and not self.single:
                self.err(f"rgbaz: frame {o.frame} ({o.index}/{o.total}) {o.status} {o.seconds:.3f} s")
            if self.json_log is not None:
                try:
                    self.json_log.write(json.dumps(o.record(), allow_nan=False) + "\n")
                    self.json_log.flush()
                except OSError as e:
                    self.failure = WorkError(f"cannot write the JSON log: {e.strerror or e}",
                                             self.json_log_path or getattr(self.json_log, "name", None))
                    self.err(f"rgbaz: error: {self.failure}; the run stops")
                    raise StopShot(self.failure) from None

    def _stdout(self, o: Outcome):
        """Standard output (diff's reports) in frame order, whatever order the frames finish in."""
        self._held[o.index] = o.stdout
        while self._next_stdout in self._held:
            for text in self._held.pop(self._next_stdout):
                self.out(text)
            self._next_stdout += 1

    def close(self):
        if self._bar is not None:
            try:
                self._bar.__exit__(None, None, None)
            except (OSError, ValueError) as e:
                if not _gone(e):
                    raise
                self._err_gone = True
                _silence(2)
            self._bar = None
        for k in sorted(self._held):
            for text in self._held.pop(k):
                self.out(text)

    def exit_code(self) -> int:
        bad = [o for o in self.outcomes if o.status in (MISSING, FAILED)]
        if not bad:
            return 1 if self.failure is not None else 0
        return 2 if any(o.exit_code == 2 for o in bad) else 1

    def summary(self) -> str:
        by = {s: sorted((o for o in self.outcomes if o.status == s), key=lambda o: o.index)
              for s in (DONE, SKIPPED, MISSING, FAILED)}
        parts = [f"{len(by[DONE])} done"]
        if by[SKIPPED]:
            parts.append(f"{len(by[SKIPPED])} skipped ({_ranges(by[SKIPPED])})")
        if by[MISSING]:
            parts.append(f"{len(by[MISSING])} missing an input ({_ranges(by[MISSING])})")
        if by[FAILED]:
            parts.append(f"{len(by[FAILED])} failed ("
                         + "; ".join(o.error if o.frame is None else f"{o.frame}: {o.error}" for o in by[FAILED])
                         + ")")
        if self.failure is not None:
            parts.append(f"stopped ({self.failure})")
        # frame None: a command with no frame pattern (one frame, on a cluster)
        frames = [o.frame for o in self.outcomes if o.frame is not None]
        where = f" ({frame_ranges(frames)})" if frames else ""
        return (f"rgbaz: {self.command}: {len(self.outcomes)} of {self.total} frames{where}: "
                + ", ".join(parts) + f"; exit {self.exit_code()}")


def _ranges(outcomes) -> str:
    return frame_ranges(o.frame for o in outcomes if o.frame is not None)
