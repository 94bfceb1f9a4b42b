"""``rgbaz``: the command group, lazy command loading and the one error handler.

Commands are imported only when invoked, so ``rgbaz --help`` and
``rgbaz info`` never import numba.
"""
from __future__ import annotations

import importlib
import os
import signal
import sys

import click

# name -> (module in rgbaz.cli, one-line help shown by ``rgbaz --help``)
COMMANDS = {
    "over": ("over", "Porter-Duff over of layers, front-most first."),
    "zmin": ("zmin", "Per-pixel nearest layer by Z (Duff's zmin)."),
    "comp": ("comp", "Duff's comp: depth composite with sub-pixel coverage of crossing layers."),
    "merge": ("merge", "Deep merge (tidy) of deep and flat layers; deep output."),
    "flatten": ("flatten", "Flatten a deep image front to back."),
    "holdout": ("holdout", "Hold a deep image out by others (Nuke's DeepHoldout); deep or flat output."),
    "deepen": ("deepen", "Turn a flat image into a deep one, one sample per pixel (oiiotool --deepen)."),
    "recolor": ("recolor", "Deep opacity with a flat image's colour (Nuke's DeepRecolor)."),
    "blur": ("blur", "Motion blur: accumulate sub-frames or blur along motion vectors."),
    "shadow": ("shadow", "Drop-shadow layer from caster layers, a light and a ground plane."),
    "card": ("card", "Billboard card: a textured quad placed in a layer's world, as a layer."),
    "cards": ("cards", "Many billboard cards from a JSON list into one layer (flat or deep)."),
    "info": ("info", "Describe EXR files: parts, channels, windows, Z and deep statistics."),
    "diff": ("diff", "Per-channel error between two images (RMSE, max, PSNR)."),
    "batch": ("batch", "Run many rgbaz commands, one per line, in one process (start-up paid once)."),
    "bench": ("bench", "Speed against error of every method on scenes with ground truth."),
}


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return list(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        module, _ = COMMANDS[name]
        return importlib.import_module(f"{__package__}.{module}").command

    def resolve_command(self, ctx, args):
        """An unknown command is one line with the nearest names, as git says it: ``rgbaz ovr`` ->
        ``No such command 'ovr' (did you mean 'over'?)``, exit 2."""
        name = args[0] if args else None
        if name is not None and name not in COMMANDS and not name.startswith("-"):
            import difflib

            near = difflib.get_close_matches(name, list(COMMANDS), n=3, cutoff=0.5)
            hint = (" (did you mean " + " or ".join(f"'{n}'" for n in near) + "?)") if near else ""
            raise click.UsageError(f"No such command '{name}'{hint}; 'rgbaz --help' lists them", ctx)
        return super().resolve_command(ctx, args)

    def format_commands(self, ctx, formatter):
        rows = [(name, help_) for name, (_, help_) in COMMANDS.items()]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


#: every distribution rgbaz imports, which ``--version`` names (read from their metadata, nothing
#: imported: numba alone would cost 0.4 s): the required ones, then the optional ones (rgbaz[dask]
#: for --scheduler, matplotlib for bench's plot), "not installed" when absent
VERSION_OF = ("numpy", "numba", "llvmlite", "OpenEXR", "OpenImageIO", "click", "fileseq", "deflate",
              "dask", "distributed", "matplotlib")


def _print_version(ctx, param, value):
    """--version: rgbaz's, Python's and the libraries' versions, and which kernels commands will run."""
    if not value or ctx.resilient_parsing:
        return
    import platform
    from importlib.metadata import PackageNotFoundError, version

    from rgbaz import __version__
    from rgbaz.kernels.aot import status

    def of(name):
        try:
            return version(name)
        except PackageNotFoundError:
            return "not installed"

    import zlib

    click.echo(f"rgbaz, version {__version__} (Python {platform.python_version()})\n"
               + ", ".join(f"{name} {of(name)}" for name in VERSION_OF)
               + f", zlib {zlib.ZLIB_RUNTIME_VERSION}\nkernels: {status()}")
    ctx.exit()


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--version", is_flag=True, expose_value=False, is_eager=True, callback=_print_version,
              help="Show the version and which kernels are in use, and exit.")
@click.option("--debug", is_flag=True, help="Show tracebacks for errors.")
@click.pass_context
def cli(ctx, debug):
    """rgbaz: a compositor for EXR layer stacks (flat RGBA+Z and deep).

    \b
    Examples:
      rgbaz over fg.exr bg.exr -o out.exr
      rgbaz comp a.exr b.exr -o out.exr
      rgbaz info render.exr --json
    """
    if debug:
        os.environ["RGBAZ_DEBUG"] = "1"
        if isinstance(ctx.obj, State):
            ctx.obj.debug = True


class State:
    """What the whole run knows about how much to say, on the group's context object (as ``rio``
    does): ``verbosity`` = -v count - (1 for -q) and ``debug`` (--debug of the group or the command,
    or RGBAZ_DEBUG=1), set while the command line is read and read by :func:`main`'s error handler.
    An error raised before a command has read its options finds the defaults (RGBAZ_DEBUG)."""

    def __init__(self):
        self.verbosity = 0
        self.debug = os.environ.get("RGBAZ_DEBUG") == "1"

    @property
    def quiet(self) -> bool:
        return self.verbosity < 0


_state = State()


class _ClosedStream:
    """Stands in for a standard stream that was closed when rgbaz started (``rgbaz info x.exr >&-``):
    writing to it is an error, not a silent no-op (its descriptor now points at /dev/null, so
    no file opened later can take its number and receive the output)."""

    rgbaz_closed = True

    def __init__(self, what: str):
        self.what = what

    def _fail(self, *args, **kwargs):
        from rgbaz.core.errors import WorkError

        raise WorkError(f"{self.what} is closed: nothing can be written to it")

    write = writelines = read = readline = _fail

    @property
    def buffer(self):
        self._fail()

    def flush(self):
        pass

    def isatty(self):
        return False

    def fileno(self):
        self._fail()


def _guard_std_fds():
    """Give closed descriptors 0-2 /dev/null, so a file rgbaz opens never becomes 'stdout'."""
    closed = []
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            closed.append(fd)
    for fd in closed:
        null = os.open(os.devnull, os.O_RDWR)
        if null != fd:
            os.dup2(null, fd)
            os.close(null)
    if 1 in closed or sys.stdout is None:
        sys.stdout = _ClosedStream("standard output")
    if 0 in closed or sys.stdin is None:
        sys.stdin = _ClosedStream("standard input")
    if 2 in closed or sys.stderr is None:
        sys.stderr = open(os.devnull, "w")  # noqa: SIM115 - for the life of the process


def _on_signal(signum, frame):
    from rgbaz.core.errors import Interrupted

    # one clean-up per run: a second signal while unwinding must not interrupt the clean-up
    for s in _SIGNALS:
        signal.signal(s, signal.SIG_IGN)
    raise Interrupted(signum)


_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


def _install_signal_handlers():
    for s in _SIGNALS:
        try:
            if signal.getsignal(s) is signal.SIG_IGN:
                continue  # nohup, a shell's background job: an ignored signal stays ignored
            signal.signal(s, _on_signal)
        except (ValueError, OSError):  # not the main thread (rgbaz called from a library)
            pass


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Every warning (rgbaz's own and the libraries') as one line: ``rgbaz: warning: ...``."""
    from rgbaz.core.errors import RgbazWarning

    if _state.quiet:
        return
    text = " ".join(str(message).split()) or category.__name__
    if not issubclass(category, RgbazWarning):
        text = f"{text} ({category.__name__})"
    try:
        click.echo(f"rgbaz: warning: {text}", err=True)
    except (OSError, ValueError):
        pass


def _error(text: str):
    click.echo(f"rgbaz: error: {text}".replace("\n", " "), err=True)


def main(argv=None):
    """Entry point: run the group, turn every error into one line and an exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    _guard_std_fds()
    from rgbaz.core.stdio import separate_streams

    # sys.stdout and sys.stderr on descriptors of their own while rgbaz runs: capturing what the C
    # libraries print on 1 and 2 during a decode (rgbaz.io.quiet) then never takes another thread's line
    with separate_streams():
        try:
            _run(argv)
        finally:
            from rgbaz.core.messages import print_warnings

            # a process that goes on after a command (tests, a script calling main) says the library's
            # warnings as logging records again, as before the command
            print_warnings(None)


def _run(argv: list):
    sys.exit(execute(argv))


def execute(argv: list, *, interrupts: bool = False) -> int:
    """Run one command line in this process and return its exit status, its errors said as one line
    each (the same handler for ``rgbaz CMD`` and every line of ``rgbaz batch``).  ``interrupts``: a
    signal (SIGINT, SIGTERM, SIGHUP) is said and then raised again, so that a batch stops there."""
    _install_signal_handlers()
    import warnings

    global _state
    _state = state = State()
    warnings.showwarning = _show_warning
    from rgbaz.core.errors import RgbazWarning
    from rgbaz.core.messages import print_warnings

    # what the library says without a callback (a script's logging records) is this command's warning line
    print_warnings(lambda msg: _show_warning(msg, RgbazWarning, "", 0))
    from rgbaz.core.errors import Interrupted, RgbazError, describe

    try:
        rv = cli.main(args=argv, prog_name="rgbaz", standalone_mode=False, obj=state)
        # without standalone mode click returns ctx.exit(N) / raise Exit(N) as N instead of exiting
        if isinstance(rv, int) and not isinstance(rv, bool) and rv:
            return rv
    except click.exceptions.Exit as e:
        return e.exit_code
    except Interrupted as e:
        _error(describe(e)[0])
        if interrupts:
            raise
        return e.exit_code
    except (click.Abort, KeyboardInterrupt):
        _error("interrupted (SIGINT); no partial output was left")
        if interrupts:
            raise
        return 130
    except click.ClickException as e:
        if state.debug:
            import traceback
            traceback.print_exc()
        _error(e.format_message())
        return 2 if isinstance(e, click.UsageError) else e.exit_code
    except BrokenPipeError:
        return 1
    except Exception as e:  # noqa: BLE001 - the one place errors become messages
        if state.debug:
            import traceback
            traceback.print_exc()
        message, code = describe(e)
        if not isinstance(e, (RgbazError, MemoryError, OSError)):
            message += " (run with --debug for a traceback)"
        _error(message)
        return code
    return 0


if __name__ == "__main__":  # pragma: no cover
    main()
