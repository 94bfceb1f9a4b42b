"""What one frame of a shot is: a picklable task, the messages it gives, and its outcome.

A :class:`FrameTask` names everything a frame needs (the command, its
input files for this frame, its output, the other options), so it can be
run in this process, in a worker process or on a Dask worker alike.
"""
from __future__ import annotations

from dataclasses import dataclass, field

#: outcome statuses: the frame was written / not made because its output exists or an input is
#: missing and --missing skip was given / not made because an input is missing / it failed
DONE, SKIPPED, MISSING, FAILED = "done", "skipped", "missing", "failed"


@dataclass(frozen=True)
class FrameTask:
    """One frame of a command: picklable, with no open files or arrays."""

    command: str
    frame: int | None  # None: a plain run with no frame pattern anywhere
    index: int  # 1-based position in the shot
    total: int
    inputs: tuple  # the positional input specs of this frame
    output: str | None
    files: dict = field(default_factory=dict)  # file options of this frame (None, a spec or a tuple)
    options: dict = field(default_factory=dict)  # the command's other options
    static: frozenset = frozenset()  # specs that are the same file for every frame: read once
    black: dict = field(default_factory=dict)  # missing input spec -> an existing frame of it (--missing black)

    @property
    def label(self) -> str:
        return "" if self.frame is None else f"frame {self.frame}"

    def all_inputs(self) -> list[str]:
        """Every file this frame reads (for the JSON log)."""
        out = list(self.inputs)
        for v in self.files.values():
            if isinstance(v, (tuple, list)):
                out.extend(_spec(x) for x in v)
            elif v is not None:
                out.append(_spec(v))
        return out


def _spec(value) -> str:
    """A file option's spec: itself, or an attachment's (a matte: rgbaz.ops.composite.Attachment)."""
    return str(getattr(value, "value", value))


class Messages:
    """Where a frame's warnings, -v lines and standard output go.

    In a plain run they are printed at once (``warn``/``log``/``echo``
    callbacks); in a shot they are collected and travel back with the
    outcome, from a thread, a worker process or a Dask worker.
    """

    def __init__(self, warn=None, log=None, echo=None):
        self.warnings: list[str] = []
        self.logs: list[tuple[int, str]] = []
        self.stdout: list[str] = []
        self._warn, self._log, self._echo = warn, log, echo

    def warn(self, msg: str):
        self.warnings.append(msg)
        if self._warn:
            self._warn(msg)

    def log(self, msg: str, level: int = 1):
        self.logs.append((level, msg))
        if self._log:
            self._log(msg, level)

    def echo(self, text: str):
        self.stdout.append(text)
        if self._echo:
            self._echo(text)


@dataclass
class Outcome:
    """What became of one frame; comes back from wherever the frame ran."""

    frame: int | None
    index: int
    total: int
    status: str
    inputs: list
    output: str | None
    seconds: float = 0.0
    warnings: list = field(default_factory=list)
    logs: list = field(default_factory=list)
    stdout: list = field(default_factory=list)
    error: str | None = None
    exit_code: int = 0
    reason: str | None = None  # why a frame was skipped or missing
    timings: dict = field(default_factory=dict)  # read / compute / write seconds
    traceback: str | None = None  # a failed frame's traceback as text (printed with --debug, not logged)

    def record(self) -> dict:
        """The frame's JSON log line."""
        rec = dict(frame=self.frame, index=self.index, total=self.total, status=self.status,
                   inputs=self.inputs, output=self.output, seconds=round(self.seconds, 4),
                   warnings=self.warnings)
        if self.error:
            rec["error"] = self.error
        if self.reason:
            rec["reason"] = self.reason
        if self.timings:
            rec["timings"] = {k: round(v, 4) for k, v in self.timings.items()}
        return rec
