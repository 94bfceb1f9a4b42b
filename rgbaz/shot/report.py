"""What a shot says while it runs and when it ends: progress, the JSON log, one summary, the exit status.

Progress goes to stderr: a bar on a terminal, otherwise one line per
frame in a fixed format a farm's log parser can match::

    rgbaz: frame 1001 (1/10) done 0.412 s

(:data:`PROGRESS_RE` matches it).  ``--json-log FILE`` gets one JSON
object per line and frame: frame, index, total, status, inputs, output,
seconds, warnings (and error, reason, timings).  The summary is one line
naming every frame that was not done.  Exit status: 0 when every frame
was done or deliberately skipped, 2 when a frame's input was missing or
bad (or the usage was), 1 when a frame failed while working.
"""
from __future__ import annotations

import json
import re
import sys
import threading

from ..sequence import frame_ranges
from .task import DONE, FAILED, MISSING, SKIPPED, Outcome

PROGRESS_RE = re.compile(r"^rgbaz: frame (-?\d+) \((\d+)/(\d+)\) (done|skipped|missing|failed) (\d+\.\d+) s$")


class Reporter:
    """Collects outcomes (from any thread) and prints them as they come."""

    def __init__(self, command: str, total: int, *, quiet: bool = False, verbose: int = 0, bar: bool = False,
                 json_log=None, err=None, out=None):
        self.command = command
        self.total = total
        self.quiet = quiet
        self.verbose = verbose
        self.err = err or (lambda s: print(s, file=sys.stderr, flush=True))
        self.out = out or (lambda s: print(s, flush=True))
        self.json_log = json_log  # an open text file or None
        self.outcomes: list[Outcome] = []
        self._lock = threading.Lock()
        self._bar = None
        self._next_stdout = 1
        self._held: dict[int, list] = {}
        if bar and not quiet and total > 1:
            import click
            self._bar = click.progressbar(length=total, label=f"rgbaz {command}", file=click.get_text_stream("stderr"))
            self._bar.__enter__()

    def __call__(self, o: Outcome):
        with self._lock:
            self.outcomes.append(o)
            label = f"frame {o.frame}: " if o.frame is not None else ""
            if not self.quiet:
                for w in o.warnings:
                    self.err(f"rgbaz: warning: {label}{w}")
                for level, msg in o.logs:
                    if self.verbose >= level:
                        self.err(f"rgbaz: {label}{msg}")
            if o.error:
                self.err(f"rgbaz: error: {label}{o.error}")
            elif o.status == SKIPPED and self.verbose and not self.quiet:
                self.err(f"rgbaz: {label}skipped: {o.reason}")
            self._stdout(o)
            if self._bar is not None:
                self._bar.update(1)
            elif not self.quiet:
                self.err(f"rgbaz: frame {o.frame} ({o.index}/{o.total}) {o.status} {o.seconds:.3f} s")
            if self.json_log is not None:
                self.json_log.write(json.dumps(o.record(), allow_nan=False) + "\n")
                self.json_log.flush()

    def _stdout(self, o: Outcome):
        """Standard output (diff's reports) in frame order, whatever order the frames finish in."""
        self._held[o.index] = o.stdout
        while self._next_stdout in self._held:
            for text in self._held.pop(self._next_stdout):
                self.out(text)
            self._next_stdout += 1

    def close(self):
        if self._bar is not None:
            self._bar.__exit__(None, None, None)
            self._bar = None
        for k in sorted(self._held):
            for text in self._held.pop(k):
                self.out(text)

    def exit_code(self) -> int:
        bad = [o for o in self.outcomes if o.status in (MISSING, FAILED)]
        if not bad:
            return 0
        return 2 if any(o.exit_code == 2 for o in bad) else 1

    def summary(self) -> str:
        by = {s: sorted((o for o in self.outcomes if o.status == s), key=lambda o: o.index)
              for s in (DONE, SKIPPED, MISSING, FAILED)}
        parts = [f"{len(by[DONE])} done"]
        if by[SKIPPED]:
            parts.append(f"{len(by[SKIPPED])} skipped ({frame_ranges(o.frame for o in by[SKIPPED])})")
        if by[MISSING]:
            parts.append(f"{len(by[MISSING])} missing an input ({frame_ranges(o.frame for o in by[MISSING])})")
        if by[FAILED]:
            parts.append(f"{len(by[FAILED])} failed ("
                         + "; ".join(f"{o.frame}: {o.error}" for o in by[FAILED]) + ")")
        frames = [o.frame for o in self.outcomes]
        return (f"rgbaz: {self.command}: {len(self.outcomes)} of {self.total} frames "
                f"({frame_ranges(frames)}): " + ", ".join(parts) + f"; exit {self.exit_code()}")
