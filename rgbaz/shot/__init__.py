"""Shots: every command over frame sequences, in a pipeline, in worker processes or on a Dask cluster.

A command line becomes a :class:`~rgbaz.shot.plan.ShotRequest`;
:func:`~rgbaz.shot.plan.plan` turns it into one picklable
:class:`~rgbaz.shot.task.FrameTask` per frame (or an outcome already known:
output exists, input missing); each task runs the command's read, compute
and write stages (:mod:`rgbaz.shot.commands`), scheduled by
:mod:`rgbaz.shot.runner`.  A command with no frame pattern anywhere is a
shot of one frame run by the same stages, so a frame of a shot is the same
bytes as the single-frame command.

>>> from rgbaz.shot.plan import ShotRequest, plan
>>> plan(ShotRequest("over", ["a.exr", "b.exr"], "out.exr")).shot
False
"""
from __future__ import annotations

import json
import os
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass

from ..core.errors import UsageError
from .plan import Plan, ShotRequest, no_clobber_of, output_done, plan
from .task import DONE, FAILED, MISSING, SKIPPED, FrameTask, Messages, Outcome

__all__ = ["ShotRequest", "ShotSettings", "Plan", "plan", "run_shot", "dry_run", "dry_run_lines",
           "run_items", "run_task", "FrameTask",
           "Outcome", "Messages", "Reporter", "PROGRESS_RE", "SCHEDULERS", "DONE", "SKIPPED", "MISSING",
           "FAILED"]

#: names taken from the runner and the reporter when first used: a plain single-frame run needs neither
#: (their threads, queues and shutil are part of every command's start-up otherwise)
_LAZY = {"Reporter": "report", "PROGRESS_RE": "report", "SCHEDULERS": "runner", "run_items": "runner",
         "run_task": "runner"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass
class ShotSettings:
    """How to run a shot: where frames run and what is said about them."""

    parallel: int = 0  # worker processes (0 or 1: this process, pipelined)
    scheduler: object = None  # a Dask scheduler address (or a distributed.Client)
    quiet: bool = False
    verbose: int = 0
    debug: bool = False  # print a failed frame's traceback (--debug)
    bar: object = None  # ``bar(total, label)``: a progress bar over frames (a context manager with update(n))
    json_log: str | None = None
    pipeline: bool = True  # False: the serial loop (for measuring)
    warn: object = None  # plain runs: print a warning / a -v line / stdout now
    log: object = None
    echo: object = None
    err: object = None  # shots: how a line reaches stderr / stdout (default: print)
    out: object = None
    outcomes: list | None = None  # a list: every frame's Outcome is appended to it (rgbaz.run_shot's result)


def _which(settings: ShotSettings) -> str:
    if settings.scheduler is not None:
        if settings.parallel and settings.parallel > 1:
            raise UsageError("--parallel runs frames on this machine, --scheduler on a Dask cluster: give one")
        from .runner import check_scheduler_address

        check_scheduler_address(settings.scheduler)
        return "dask"
    if settings.parallel and settings.parallel > 1:
        return "processes"
    return "pipeline" if settings.pipeline else "serial"


def run_plain(task: FrameTask, settings: ShotSettings) -> Outcome:
    """A plain single-frame run: the same stages, messages printed at once, errors raised as they are;
    returns the frame's outcome."""
    from .commands import StaticCache, stages

    read, compute, write = stages(task.command)
    msgs = Messages(settings.warn, settings.log, settings.echo)
    t = time.perf_counter()
    try:
        result = compute(task, read(task, StaticCache()), msgs)
        write(task, result, msgs)
    except Exception as e:
        _record_failure(_plain_record, task, settings, msgs, t, e)
        raise
    _plain_record(task, settings, msgs, t, None)
    return _outcome_of(task.frame, 1, 1, task.all_inputs(), task.output, msgs, t, None)


def _record_failure(write, *args) -> None:
    """Log a failed single run; the run's own error is the one reported (a log that cannot be written
    as well is secondary: the exit status is the work's)."""
    from ..core.errors import RgbazError

    try:
        write(*args)
    except (RgbazError, OSError):
        pass


def _plain_record(task: FrameTask, settings: ShotSettings, msgs: Messages, t: float, error):
    """``--json-log`` of a plain run: its one line."""
    if settings.json_log:
        _write_record(settings.json_log, _outcome_of(task.frame, 1, 1, task.all_inputs(), task.output, msgs, t,
                                                     error), no_clobber_of(task.options))


def _outcome_of(frame, index: int, total: int, inputs, output, msgs: Messages, t: float, error) -> Outcome:
    """The outcome of work that started at ``t`` and ended now, with ``error`` (None: done)."""
    o = Outcome(frame, index, total, FAILED if error else DONE, list(inputs), output,
                seconds=time.perf_counter() - t, warnings=list(msgs.warnings), logs=list(msgs.logs),
                stdout=list(msgs.stdout))
    if error is not None:
        from ..core.errors import describe
        from .runner import format_traceback

        o.error, o.exit_code = describe(error)
        o.traceback = format_traceback(error)
    return o


def _write_record(path: str, outcome: Outcome, no_clobber: bool = False) -> None:
    """A single run's JSON log: its one line, written atomically (a full disk leaves the old log, or none,
    and the error names the log)."""
    from ..io.atomic import atomic_write

    text = json.dumps(outcome.record(), allow_nan=False) + "\n"

    def fill(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    atomic_write(path, fill, no_clobber=no_clobber)


def check_json_log(settings: ShotSettings, no_clobber: bool = False) -> None:
    """``--json-log`` that cannot be written is a usage error naming it, before any work: a missing folder,
    a folder, a path through a file, a block device, ``no_clobber`` (the run's write options) and it exists."""
    path = settings.json_log
    if path is None:
        return
    from ..core.errors import RgbazError
    from ..io.atomic import FILE, resolve_output

    if path == "":
        raise UsageError("the JSON log path is empty (--json-log '')")
    if path == "-":
        return  # a file named '-' (the log is never standard output)
    try:
        kind, real = resolve_output(path, no_clobber)
    except RgbazError as e:
        raise UsageError(f"cannot write the JSON log: {e.message.removeprefix('cannot write: ')}", path) from None
    if kind == FILE:
        folder = os.path.dirname(os.path.abspath(real))
        if not os.access(folder, os.W_OK) or (os.path.exists(real) and not os.access(real, os.W_OK)):
            raise UsageError("cannot write the JSON log: permission denied", path)


@contextmanager
def _reporting(command: str, total: int, settings: ShotSettings, single: bool = False):
    """A :class:`~rgbaz.shot.report.Reporter` for ``total`` frames with the JSON log open, closed after.

    Every run that reports frames goes through here (shots, card shots, one frame on a cluster), so the
    JSON log was checked before any work (:func:`run_shot`) and a log that cannot be written stops the run
    with the summary (:class:`~rgbaz.shot.report.StopShot`, from whichever thread or process gave the outcome)."""
    from .report import Reporter, StopShot

    log_file = None
    if settings.json_log:
        try:
            log_file = open(settings.json_log, "w", encoding="utf-8")
        except OSError as e:
            raise UsageError(f"cannot write the JSON log: {e.strerror or e}", settings.json_log) from None
    reporter = Reporter(command, total, quiet=settings.quiet, verbose=settings.verbose, bar=settings.bar,
                        json_log=log_file, err=settings.err, out=settings.out, json_log_path=settings.json_log,
                        single=single, debug=settings.debug)
    try:
        yield reporter
    except StopShot:
        pass  # the reporter said why; the summary follows
    finally:
        reporter.close()
        if log_file is not None:
            try:
                log_file.close()
            except OSError as e:
                if reporter.failure is None:
                    from ..core.errors import WorkError

                    reporter.failure = WorkError(f"cannot write the JSON log: {e.strerror or e}", settings.json_log)
                    reporter.err(f"rgbaz: error: {reporter.failure}")
            if reporter.failure is not None:
                _remove_if_empty(settings.json_log)


def _remove_if_empty(path: str) -> None:
    """A log that could not take its first line is not left behind as an empty file."""
    try:
        if os.path.isfile(path) and not os.path.islink(path) and os.path.getsize(path) == 0:
            os.unlink(path)
    except OSError:
        pass


def _summary(reporter, settings: ShotSettings) -> int:
    """Print the shot's summary line (always when it failed) and return its exit status."""
    code = reporter.exit_code()
    if not reporter.single and (not settings.quiet or code):
        reporter.err(reporter.summary())
    return code


def run_shot(req: ShotRequest, settings: ShotSettings | None = None) -> int:
    """Plan and run ``req``; returns the exit status (0, 1 or 2, see :mod:`rgbaz.shot.report`).

    A plain run (no frame pattern) raises its error as the single-frame
    command always did; a shot reports each frame and goes on.
    """
    settings = settings or ShotSettings()
    scheduler, p = _checked_plan(req, settings)
    if not p.shot:
        item = p.items[0]
        if isinstance(item, Outcome):
            _keep(settings, item)
            return 0
        if _skipped_single(req, item):
            if settings.log:
                settings.log(f"skipped: {item.output} exists (--skip-existing)", 1)
            skipped = Outcome(item.frame, 1, 1, SKIPPED, item.all_inputs(), item.output, reason="output exists")
            if settings.json_log:  # the frame's record says so, as a shot's would
                _write_record(settings.json_log, skipped, req.no_clobber)
            _keep(settings, skipped)
            return 0
        if scheduler in ("pipeline", "serial", "processes"):  # --parallel has nothing to share out
            _keep(settings, run_plain(item, settings))
            return 0
        # one frame on a cluster: it says what the single-frame command says; callbacks stay here
        from dataclasses import replace
        p = Plan([replace(item, options={k: v for k, v in item.options.items() if k != "progress"})], shot=True)
    shot_id = uuid.uuid4().hex
    items = [i if isinstance(i, Outcome) else _with_shot_id(i, shot_id) for i in p.items]
    from .runner import run_items

    with _reporting(req.command, len(items), settings, single=not p.shot or items[0].frame is None) as reporter:
        run_items(items, reporter, scheduler=scheduler, workers=settings.parallel,
                  address=settings.scheduler)
    for o in sorted(reporter.outcomes, key=lambda o: o.index):
        _keep(settings, o)
    return _summary(reporter, settings)


def _checked_plan(req: ShotRequest, settings: ShotSettings) -> tuple[str, Plan]:
    """What a run does before any work, a real one and a dry run alike: the scheduler, the JSON log and
    the plan checked (every frame's files, the clashes between what it reads and writes), its notes said."""
    scheduler = _which(settings)
    check_json_log(settings, req.no_clobber)
    if settings.json_log and req.json_log is None:
        req.json_log = settings.json_log  # the plan checks it with the outputs: it may not name an input
    p = plan(req)
    for note in p.notes:
        if settings.warn and note.startswith("warning: "):
            settings.warn(note[len("warning: "):])
        elif settings.log and note.startswith("log: "):
            settings.log(note[len("log: "):])
    return scheduler, p


def _skipped_single(req: ShotRequest, item: FrameTask) -> bool:
    """A plain run's --skip-existing: its output is there and complete."""
    return req.skip_existing and item.output not in (None, "-") and output_done(item.output)


def dry_run(req: ShotRequest, settings: ShotSettings | None = None) -> dict:
    """What ``run_shot(req, settings)`` would do, with nothing written (``--dry-run``): the same checks
    before any work (an error is raised as the real run raises it) and, per frame, what it would read
    and write or why it would not.  Returns ``{"command", "frames": [{"frame", "action", "inputs",
    "outputs", "reason"}], "json_log", "status"}``; ``action`` is write, skip, missing or fail, and
    ``status`` the exit status the run would give for what is known before work (a missing input's 2).

    >>> dry_run(ShotRequest("over", ["fg.exr", "bg.exr"], "out.exr"))
    Traceback (most recent call last):
    rgbaz.core.errors.InputError: fg.exr: no such file
    """
    settings = settings or ShotSettings()
    _, p = _checked_plan(req, settings)
    rows, bad = [], []
    for item in p.items:
        if isinstance(item, Outcome):
            action = {SKIPPED: "skip", MISSING: "missing"}.get(item.status, "fail")
            rows.append(dict(frame=item.frame, action=action, inputs=list(item.inputs),
                             outputs=[item.output] if item.output else [], reason=item.reason or item.error))
            if item.status in (MISSING, FAILED):
                bad.append(item)
            continue
        side = [n for n in req.side_outputs if item.files.get(n) not in (None, "-")]
        reads = FrameTask(item.command, item.frame, item.index, item.total, item.inputs, item.output,
                          {k: v for k, v in item.files.items() if k not in req.side_outputs}).all_inputs()
        outputs = ([item.output] if item.output else []) + [item.files[n] for n in side]
        skip = not p.shot and _skipped_single(req, item)
        if not p.shot and not skip:  # the real run's read would stop at a missing input: so does this
            from ..core.errors import InputError
            from ..io import split_spec

            for spec in reads:
                if spec != "-" and not os.path.exists(split_spec(spec)[0]):
                    raise InputError("no such file", split_spec(spec)[0])
        rows.append(dict(frame=item.frame, action="skip" if skip else "write", inputs=reads, outputs=outputs,
                         reason="output exists" if skip else None))
    status = (2 if any(o.exit_code == 2 for o in bad) else 1) if bad else 0
    return dict(command=req.command, frames=rows, json_log=settings.json_log, status=status)


def dry_run_lines(d: dict) -> list[str]:
    """:func:`dry_run`'s answer as the lines ``--dry-run`` prints (file lists shell-quoted):

    >>> print("\\n".join(dry_run_lines(dict(command="over", frames=[dict(frame=None, action="write",
    ...     inputs=["fg.exr", "my bg.exr"], outputs=["out.exr"], reason=None)], json_log=None, status=0))))
    over: dry run: 1 file to write, nothing written
    write out.exr from fg.exr 'my bg.exr'
    """
    import shlex

    rows = d["frames"]
    counts = {}
    for r in rows:
        counts[r["action"]] = counts.get(r["action"], 0) + 1
    n = counts.get("write", 0)
    parts = [f"{n} file{'s' if n != 1 else ''} to write"]
    parts += [f"{counts[a]} {w}" for a, w in (("skip", "skipped"), ("missing", "missing an input"),
                                               ("fail", "failing")) if counts.get(a)]
    head = f"{d['command']}: dry run: {', '.join(parts)}"
    if d.get("json_log"):
        head += f", JSON log {shlex.quote(d['json_log'])}"
    lines = [head + ", nothing written"]
    for r in rows:
        where = "" if r["frame"] is None else f"frame {r['frame']}: "
        outs = shlex.join(r["outputs"]) or "(nothing)"
        text = f"{where}{r['action']} {outs}"
        if r["action"] == "write":
            text += f" from {shlex.join(r['inputs'])}" if r["inputs"] else ""
        elif r["reason"]:
            text += f": {r['reason']}"
        lines.append(text)
    return lines


def _keep(settings: ShotSettings, outcome: Outcome) -> None:
    if settings.outcomes is not None:
        settings.outcomes.append(outcome)




def _with_shot_id(task: FrameTask, shot_id: str) -> FrameTask:
    opts = dict(task.options)
    opts["shot_id"] = shot_id
    from dataclasses import replace
    return replace(task, options=opts)
