"""``rgbaz batch``: many command lines in one process, each with its own exit status (docs/batch.md).

The start-up a single ``rgbaz`` command pays (Python, numpy, OpenEXR, click,
the kernels: about 0.15 s) is paid once for the whole batch.  This module is
the batch itself, free of the command line: reading commands
(:func:`parse_line`, :func:`read_commands`), running them one after another,
on worker processes (``-j N``) or for a long-lived client (``--stay-open``),
what a command may not leave behind for the next one (:func:`isolated`), and
what the batch says (each command's output whole, its ``rgbaz:`` lines marked
with its line, the ready lines, the summary).  How one command line runs is
the caller's ``execute(argv) -> (status, stdout bytes, stderr bytes)``
(:func:`rgbaz.cli.batch.run_captured`: the command line's own parser and
error handler), given as a module-level function so that worker processes
can be sent it by name.

>>> [c.argv for c in read_commands(["over a.exr b.exr -o 'my out.exr'  # the comp", "", "# a note"])]
[['over', 'a.exr', 'b.exr', '-o', 'my out.exr']]
>>> mark(b"rgbaz: error: a.exr: no such file\\nUsage: ...\\n", 3)
b'rgbaz: error: line 3: a.exr: no such file\\nUsage: ...\\n'
"""
from __future__ import annotations

import io
import os
import shlex
import sys
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field

from ..core.errors import UsageError, describe


@dataclass
class Command:
    """One command of a batch: where it came from and its arguments (without the leading ``rgbaz``)."""

    line: int  # line number in the batch (1-based), what its messages name
    number: int  # 1-based count of commands (comments and blank lines are not commands): the ready line's
    argv: list = field(default_factory=list)
    error: str | None = None  # the line could not be read as a command (bad quoting): it fails with this


@dataclass
class Result:
    """What became of one command: its exit status and everything it wrote, kept whole."""

    command: Command
    status: int
    stdout: bytes = b""
    stderr: bytes = b""
    seconds: float = 0.0


def parse_line(text: str) -> list[str]:
    """The arguments of one batch line, quoted as in a POSIX shell, ``#`` starting a comment; an
    optional leading ``rgbaz`` is dropped.  A line that cannot be split is a :class:`UsageError`.

    >>> parse_line('rgbaz over "a b.exr" c.exr -o out.exr')
    ['over', 'a b.exr', 'c.exr', '-o', 'out.exr']
    >>> parse_line("   # nothing")
    []
    """
    try:
        argv = shlex.split(_without_comment(text), comments=False, posix=True)
    except ValueError as e:  # "No closing quotation", "No escaped character"
        raise UsageError(f"cannot read the line as a command: {str(e).lower()}") from None
    if argv and argv[0] == "rgbaz":
        argv = argv[1:]
    return argv


def _without_comment(text: str) -> str:
    """``text`` up to its comment, by the shell's rule: ``#`` starts one only at the start of a word and
    outside quotes (shlex's ``comments`` would also cut ``fg.####.exr``, a frame pattern).

    >>> _without_comment("over fg.####.exr '#x' -o a#b.exr  # the comp")
    "over fg.####.exr '#x' -o a#b.exr  "
    """
    quote, escaped, word_start = None, False, True
    for k, ch in enumerate(text):
        if escaped:
            escaped, word_start = False, False
        elif quote == "'":
            quote = None if ch == "'" else quote
        elif ch == "\\":
            escaped = True
        elif quote == '"':
            quote = None if ch == '"' else quote
        elif ch in "'\"":
            quote, word_start = ch, False
        elif ch == "#" and word_start:
            return text[:k]
        else:
            word_start = ch.isspace()
    return text


def read_commands(lines, start: int = 1):
    """The commands of ``lines`` (an iterable of text lines), lazily: a batch read from a pipe
    starts before its last line is written."""
    number = 0
    for k, text in enumerate(lines, start):
        try:
            argv = parse_line(text.rstrip("\r\n"))
        except UsageError as e:
            number += 1
            yield Command(k, number, [], error=e.message)
            continue
        if argv:
            number += 1
            yield Command(k, number, argv)


def mark(err: bytes, line: int) -> bytes:
    """``err`` with each of rgbaz's own lines naming the batch line it came from: ``rgbaz: error: MSG``
    becomes ``rgbaz: error: line N: MSG`` (``warning:`` likewise, and any other ``rgbaz: MSG`` line
    ``rgbaz: line N: MSG``); other lines (a ``--debug`` traceback) are left as they are."""
    out = []
    for text in err.splitlines(keepends=True):
        if text.startswith(b"rgbaz: "):
            head = b"rgbaz: "
            for kind in (b"error: ", b"warning: "):
                if text.startswith(b"rgbaz: " + kind):
                    head = b"rgbaz: " + kind
            text = head + b"line %d: " % line + text[len(head):]
        out.append(text)
    return b"".join(out)


# --------------------------------------------------------------------------- one command's isolation

@contextmanager
def isolated():
    """Run the block (one command of a batch) with this process's settings put back afterwards: a
    command's ``--threads``, ``--max-pixels``, ``--compression-level``, ``-q`` (the compile notice),
    ``--debug`` (``RGBAZ_DEBUG``) and anything else it sets in the environment, the working folder,
    the warnings filters and printer, ``sys.argv``, never reach the next command."""
    from ..core import limits, messages, threads
    from ..io import exrencode

    env = dict(os.environ)
    cwd = os.getcwd()
    filters, show = warnings.filters[:], warnings.showwarning
    argv = sys.argv[:]
    max_pixels, level = limits._override, exrencode._override
    configured = threads._configured
    printer = messages._printer
    aot = sys.modules.get("rgbaz.kernels.aot")
    notify = aot.notify if aot is not None else None
    try:
        yield
    finally:
        if dict(os.environ) != env:
            os.environ.clear()
            os.environ.update(env)
        if os.getcwd() != cwd:
            os.chdir(cwd)
        warnings.filters[:] = filters
        warnings.showwarning = show
        sys.argv[:] = argv
        limits._override, exrencode._override = max_pixels, level
        messages._printer = printer
        if threads._configured != configured:
            threads.configure_threads(configured or threads.default_threads())
        now = sys.modules.get("rgbaz.kernels.aot")
        if now is not None:
            now.notify = notify if aot is not None else now._note


# --------------------------------------------------------------------------- what the batch says

class Output:
    """Where the batch writes: each command's standard output and standard error whole, in the order
    of the commands, and for ``--stay-open`` a ready line after each (on ``ready``: its own descriptor,
    else standard error after the command's own text)."""

    def __init__(self, stdout, stderr, ready=None, stay_open: bool = False, quiet: bool = False):
        self.stdout, self.stderr, self.ready = stdout, stderr, ready
        self.stay_open, self.quiet = stay_open, quiet

    @staticmethod
    def _write(stream, data: bytes) -> None:
        if not data:
            return
        if isinstance(stream, (io.RawIOBase, io.BufferedIOBase)):  # --ready-fd
            stream.write(data)
            stream.flush()
            return
        stream.flush()  # text written through the stream before goes first
        buffer = getattr(stream, "buffer", None)
        if buffer is not None:
            buffer.write(data)
            buffer.flush()
        else:  # a text-only stream (a test's capture)
            stream.write(data.decode("utf-8", "replace"))
            stream.flush()

    def result(self, r: Result) -> None:
        """A finished command: its stdout, its stderr (rgbaz's lines marked with the batch line), then
        with ``--stay-open`` the ready line ``{ready N status=S stdout=BYTES stderr=BYTES}``."""
        err = mark(r.stderr, r.command.line)
        try:
            self._write(self.stdout, r.stdout)
        except BrokenPipeError:
            raise
        except OSError as e:  # a full disk under a redirected stdout: the command failed after all
            msg, _ = describe(e)
            err += b"rgbaz: error: line %d: standard output: %s\n" % (r.command.line, msg.encode())
            r.status = max(r.status, 1)
        self._write(self.stderr, err)
        if self.stay_open:
            line = (f"{{ready {r.command.number} status={r.status} stdout={len(r.stdout)} "
                    f"stderr={len(err)}}}\n").encode()
            self._write(self.ready if self.ready is not None else self.stderr, line)

    def say(self, text: str) -> None:
        self._write(self.stderr, f"rgbaz: {text}\n".encode())


@dataclass
class Summary:
    """The batch's outcome: how many commands ran, which failed, which were not run, its exit status."""

    commands: int = 0
    failed: list = field(default_factory=list)  # line numbers
    not_run: int = 0
    status: int = 0
    interrupted: int | None = None  # the line a signal stopped
    seconds: float = 0.0

    def add(self, r: Result) -> None:
        self.commands += 1
        if r.status:
            self.failed.append(r.command.line)
            self.status = max(self.status, r.status)

    def line(self) -> str:
        """``batch: N commands, K failed (lines 3, 7), M not run, 1.2 s``."""
        n = self.commands + self.not_run
        text = f"batch: {n} command{'s' if n != 1 else ''}, {len(self.failed)} failed"
        if self.failed:
            shown = ", ".join(map(str, self.failed[:10])) + (" ..." if len(self.failed) > 10 else "")
            text += f" (line{'s' if len(self.failed) > 1 else ''} {shown})"
        if self.not_run:
            text += f", {self.not_run} not run"
        if self.interrupted is not None:
            text += f", interrupted at line {self.interrupted}"
        return text + f", {self.seconds:.2f} s"


# --------------------------------------------------------------------------- running

@dataclass
class BatchSettings:
    jobs: int = 1  # worker processes (1: this process)
    stop_on_error: bool = False
    threads: int = 0  # --threads of the batch: shared out over the workers


def _failed_to_read(c: Command) -> Result:
    return Result(c, 2, stderr=f"rgbaz: error: {c.error}\n".encode())


def run_batch(commands, execute, out: Output, settings: BatchSettings | None = None) -> Summary:
    """Run ``commands`` (an iterable of :class:`Command`) with ``execute`` and say each one's result
    through ``out`` as it finishes, in order; ends with the summary line (on stderr) and returns it.

    A signal stops the batch: the command running says so (its temporary files are removed by the
    writer's clean-up), the summary names the line, and the signal is raised again."""
    settings = settings or BatchSettings()
    summary = Summary()
    t = time.perf_counter()
    commands = iter(commands)
    try:
        if settings.jobs > 1:
            _run_workers(commands, execute, out, settings, summary)
        else:
            for c in commands:
                if settings.stop_on_error and summary.status:
                    summary.not_run += 1
                    continue
                summary.interrupted = c.line
                started = time.perf_counter()
                try:
                    r = _failed_to_read(c) if c.error else Result(c, *execute(c.argv))
                except BaseException as e:
                    if getattr(e, "output", None):  # what the command said before the signal stopped it
                        r = Result(c, *e.output)
                        out.result(r)
                        summary.add(r)
                    raise
                summary.interrupted = None
                r.seconds = time.perf_counter() - started
                out.result(r)
                summary.add(r)
    except BaseException as e:
        from ..core.errors import Interrupted

        summary.seconds = time.perf_counter() - t
        if not isinstance(e, (Interrupted, KeyboardInterrupt)):
            summary.interrupted = None  # a broken pipe: said by the caller, after the summary
        _say_summary(out, summary)
        raise
    summary.seconds = time.perf_counter() - t
    _say_summary(out, summary)
    return summary


def _say_summary(out: Output, summary: Summary) -> None:
    if not out.quiet or summary.status or summary.interrupted is not None:
        try:
            out.say(summary.line())
        except (OSError, ValueError):
            pass


def _run_workers(commands, execute, out: Output, settings: BatchSettings, summary: Summary) -> None:
    """``-j N``: the commands on N worker processes (spawned, as ``--parallel``'s: rgbaz.shot.runner),
    at most 2N queued at a time; each command's output comes out whole, in the order of the lines."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    from ..core.threads import configured_threads
    from ..shot.runner import _stop_pool, _worker_init

    jobs = settings.jobs
    per_worker = max(1, (settings.threads or configured_threads()) // jobs)
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init,
                               initargs=(per_worker, os.getpid(), None))
    running: dict = {}  # future -> Command
    done: dict[int, Result] = {}  # number -> a finished result waiting for the ones before it
    order: list[Command] = []  # submitted, in order
    said = 0  # order[:said] are said
    exhausted = stopping = False
    try:
        while True:
            while not exhausted and not stopping and len(running) < 2 * jobs:
                c = next(commands, None)
                if c is None:
                    exhausted = True
                    break
                order.append(c)
                if c.error:
                    done[c.number] = _failed_to_read(c)
                else:
                    running[pool.submit(_timed, execute, c.argv)] = c
            while not stopping and said < len(order) and order[said].number in done:
                r = done.pop(order[said].number)
                out.result(r)
                summary.add(r)
                said += 1
                if settings.stop_on_error and r.status:
                    stopping = True  # the queued ones are dropped, the running ones end unsaid
                    for f in list(running):
                        if f.cancel():
                            running.pop(f)
            if not running and (stopping or (exhausted and said == len(order))):
                break
            if not running:
                continue
            finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for f in finished:
                c = running.pop(f)
                try:
                    status, stdout, stderr, seconds = f.result()
                    r = Result(c, status, stdout, stderr, seconds)
                except Exception as e:  # noqa: BLE001 - a worker that died, an unpicklable result
                    msg, code = describe(e)
                    r = Result(c, code, stderr=f"rgbaz: error: {msg}\n".encode())
                done[c.number] = r
        if stopping:
            summary.not_run += len(order) - said + sum(1 for _ in commands)
    except BaseException:
        summary.interrupted = order[said].line if said < len(order) else None
        _stop_pool(pool, dict(getattr(pool, "_processes", None) or {}))
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _timed(execute, argv):
    """What a worker runs for one command: ``execute(argv)`` and how long it took."""
    t = time.perf_counter()
    try:
        status, stdout, stderr = execute(argv)
    except BaseException as e:  # noqa: BLE001 - the batch is stopping this worker (SIGTERM)
        # its command has cleaned up while unwinding; the worker ends now rather than take the next
        # command queued for it, which would run with the signals ignored until it is killed
        os._exit(getattr(e, "exit_code", 1) if isinstance(getattr(e, "exit_code", None), int) else 1)
    return status, stdout, stderr, time.perf_counter() - t
