"""``rgbaz batch [FILE|-]``: many rgbaz commands in one process (the batch itself: rgbaz.apps.batch)."""
from __future__ import annotations

import io
import os
import sys

import click

from .options import Command, PATH, common


class _Captured(io.TextIOWrapper):
    """A command's standard output or error while it runs in a batch: kept whole (bytes), said after it.
    ``isatty()`` is the real stream's, so that ``-o -`` refuses a terminal as it does on its own."""

    def __init__(self, raw: io.BytesIO, tty: bool = False):
        super().__init__(raw, encoding="utf-8", errors="replace", write_through=True)
        self._tty = tty

    def isatty(self):
        return self._tty


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (OSError, ValueError, AttributeError):
        return False


def dry_runs(name: str) -> bool:
    """True when the command ``name`` has ``--dry-run`` (the commands that write)."""
    from .main import COMMANDS, cli

    if name not in COMMANDS:
        return True  # unknown: run, so that its usage error is the one a real run gives
    cmd = cli.get_command(None, name)
    return any(p.name == "dry_run" for p in cmd.params)


def run_captured(argv, dry_run: bool = False, stdin_taken: bool = False):
    """Run one command line of a batch in this process, as ``rgbaz ARGV`` would run on its own (the same
    parser, error handler and exit status: :func:`rgbaz.cli.main.execute`), with everything it writes
    kept: returns ``(status, stdout bytes, stderr bytes)``.  Nothing it sets reaches the next command
    (:func:`rgbaz.apps.batch.isolated`).  A signal is raised again, carrying that tuple as ``.output``."""
    from rgbaz.apps.batch import isolated

    from . import main as M

    argv = list(argv)
    if argv and argv[0] == "batch":
        return 2, b"", b"rgbaz: error: a batch cannot run 'batch'\n"
    if dry_run and argv and not argv[0].startswith("-"):
        if not dry_runs(argv[0]):
            return 0, b"", f"rgbaz: dry run: {argv[0]} writes nothing: not run\n".encode()
        argv = [argv[0], "--dry-run", *argv[1:]]
    out, err = io.BytesIO(), io.BytesIO()
    saved = sys.stdout, sys.stderr, sys.stdin, M._state
    real_out = sys.stdout
    captured = [_Captured(err)]
    with isolated():
        sys.argv[:] = ["rgbaz", *argv]  # the rgbaz:commandLine its outputs record is its own
        if not getattr(real_out, "rgbaz_closed", False):  # a closed stdout stays closed: -o - fails as alone
            captured.append(_Captured(out, tty=_isatty(real_out)))
            sys.stdout = captured[-1]
        sys.stderr = captured[0]
        if stdin_taken:
            sys.stdin = M._ClosedStream("standard input (it holds the batch's commands)")
        try:
            status = M.execute(argv, interrupts=True)
        except SystemExit as e:
            status = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except BaseException as e:
            e.output = (getattr(e, "exit_code", 130), *_taken(out, err))
            raise
        finally:
            sys.stdout, sys.stderr, sys.stdin, M._state = saved
            for c in captured:  # flushed, and let go of without closing the bytes they hold
                try:
                    c.detach()
                except (OSError, ValueError):
                    pass
    return status, *_taken(out, err)


def _taken(out: io.BytesIO, err: io.BytesIO) -> tuple[bytes, bytes]:
    return out.getvalue(), err.getvalue()


def _ready_stream(fd):
    """``--ready-fd N`` as a binary stream; descriptors 0 and 1 hold the commands and their output."""
    from rgbaz.core.errors import UsageError

    if fd is None:
        return None
    if fd in (0, 1):
        raise UsageError(f"--ready-fd {fd}: descriptor {fd} is standard {'input' if fd == 0 else 'output'}; "
                         "give another (2, or one the client opened)")
    try:
        os.fstat(fd)
    except OSError:
        raise UsageError(f"--ready-fd {fd}: no such open descriptor") from None
    return os.fdopen(os.dup(fd), "wb", buffering=0)


@click.command(name="batch", cls=Command)
@click.argument("source", required=False, default="-", metavar="[FILE|-]", type=PATH)
@click.option("--keep-going/--stop-on-error", default=True, show_default=True,
              help="After a command fails, go on with the next one (the default), or stop there.")
@click.option("-j", "--jobs", type=click.IntRange(1, 256), default=1, show_default=True, metavar="N",
              help="Run the commands on N worker processes (each command's output still comes out whole, "
                   "in the order of the lines).")
@click.option("--stay-open", is_flag=True,
              help="For a long-lived client: after each command write a ready line "
                   "'{ready N status=S stdout=BYTES stderr=BYTES}' (on standard error after the command's "
                   "own text, or on --ready-fd); see docs/batch.md.")
@click.option("--ready-fd", type=click.IntRange(0), metavar="FD",
              help="With --stay-open: write the ready lines on this open file descriptor instead.")
@common(output=False, dry_run=True)
def command(source, keep_going, jobs, stay_open, ready_fd, run):
    """Run rgbaz commands, one per line (without the leading 'rgbaz'), in one process.

    FILE ('-' or nothing: standard input) holds one command a line, quoted
    as in a shell; '#' starts a comment, blank lines are ignored.  Each
    command has its own exit status, its output comes out whole and its
    error lines name their line ('rgbaz: error: line 3: ...'); nothing it
    sets (-v, -q, --threads, environment) reaches the next one.  The batch
    ends with one summary line on stderr and exits with the highest status
    of its commands.  Start-up is paid once: 100 small commands take a
    fraction of 100 processes' time.

    \b
    Examples:
      rgbaz batch jobs.txt
      printf '%s\\n' 'over fg.exr bg.exr -o a.exr' 'zmin a.exr c.exr -o b.exr' | rgbaz batch
      rgbaz batch -j 2 --stop-on-error shots.txt
      rgbaz batch -n jobs.txt
      rgbaz batch --stay-open --ready-fd 3 3>ready.fifo
    """
    import functools

    from rgbaz.apps.batch import BatchSettings, Output, read_commands, run_batch
    from rgbaz.core.errors import InputError, UsageError

    if ready_fd is not None and not stay_open:
        raise UsageError("--ready-fd is where --stay-open writes its ready lines: give --stay-open too")
    if stay_open and jobs > 1:
        raise UsageError("--stay-open runs each command as it arrives: give -j 1 (the default)")
    ready = _ready_stream(ready_fd)
    if source == "-":
        if getattr(sys.stdin, "rgbaz_closed", False):
            raise UsageError("standard input is closed: give the batch as a FILE")
        lines = iter(sys.stdin.readline, "")
    else:
        try:
            fh = open(source, encoding="utf-8")  # noqa: SIM115 - read lazily while the batch runs
        except OSError as e:
            raise InputError(e.strerror or str(e), source) from None
        lines = fh
    execute = functools.partial(run_captured, dry_run=run.dry_run, stdin_taken=source == "-")
    out = Output(sys.stdout, sys.stderr, ready=ready, stay_open=stay_open, quiet=run.quiet)
    try:
        summary = run_batch(read_commands(lines), execute, out,
                            BatchSettings(jobs=jobs, stop_on_error=not keep_going, threads=run.threads))
    finally:
        if source != "-":
            lines.close()
        if ready is not None:
            ready.close()
    if summary.status:
        raise click.exceptions.Exit(summary.status)
