"""Options shared by every command, defined once.

``common`` adds -o/--output, -v/-q, --threads, --max-pixels, --no-clobber, --debug;
``layer_input`` adds the reading flags (--zero-is-inf, --unpremultiplied, and for comp and shadow
--z-filter); ``output_format`` adds --compression, --half/--float and
--display/--display-view; ``metadata_options`` adds --metadata-from;
``attachments`` adds --matte and --offset (over, zmin, comp);
``shot_options`` adds the frame-sequence flags (--frames, --missing,
--skip-existing, --json-log, --parallel, --scheduler).
Commands receive them as a :class:`Run` object named ``run``.

Defaults can be set in the environment: :data:`ENV` is the one table of
``RGBAZ_*`` variables (click's ``envvar``; an option given on the command
line wins, and a bad value is a usage error like a bad option).
"""
from __future__ import annotations

import functools
import os
import shlex
import sys
from dataclasses import dataclass

import click

from rgbaz.core.formats import COMPRESSIONS
from rgbaz.core.limits import DEFAULT_MAX_PIXELS, MAX_THREADS

#: option -> the environment variable that sets its default (docs/install.md lists them with the others)
ENV = {
    "threads": "RGBAZ_THREADS",
    "compression": "RGBAZ_COMPRESSION",
    "compression_level": "RGBAZ_COMPRESSION_LEVEL",
    "z_filter": "RGBAZ_Z_FILTER",
    "zero_is_inf": "RGBAZ_ZERO_IS_INF",
    "unpremultiplied": "RGBAZ_UNPREMULTIPLIED",
    "no_clobber": "RGBAZ_NO_CLOBBER",
    # read by rgbaz.core.limits itself (the library honours it without the cli), so not through click
    "max_pixels": "RGBAZ_MAX_PIXELS",
}


#: the type of every path argument and path option: click completes file names for it in the shell
#: (bash, zsh, fish; docs/operations.md).  It checks nothing (existence, readability, FILE:NAME
#: specs, '-'): the library says what is wrong with a file, in its own words and exit status
PATH = click.Path(readable=False)


#: the help's sections after the command's own options (where -o is, first), by option name: what
#: every command shares is grouped, so that what a command does is read before what they all take
HELP_SECTIONS = {
    "Channels": ("channels", "data_channels", "colour_channels", "input_colorspace"),
    "Frame sequences": ("frames", "missing", "skip_existing", "json_log", "parallel", "scheduler"),
    "Reading inputs": ("zero_is_inf", "unpremultiplied", "z_filter"),
    "Output format": ("no_clobber", "compression", "compression_level", "colour_half", "colour_float",
                      "display", "view"),
    "Metadata": ("metadata_from",),
    "Execution": ("verbose", "quiet", "threads", "max_pixels", "debug", "help_all", "help"),
}


class Command(click.Command):
    """A command whose help groups its options: its own (with -o first) under "Options", then the
    shared ones in :data:`HELP_SECTIONS` order.  ``--help`` names the shared options, one line per
    section, so that a command's help is about the command; ``--help-all`` gives each its help."""

    def format_options(self, ctx, formatter):
        section_of = {name: title for title, names in HELP_SECTIONS.items() for name in names}
        groups: dict[str, list] = {"Options": [], **{title: [] for title in HELP_SECTIONS}}
        names: dict[str, list] = {title: [] for title in HELP_SECTIONS}
        help_option = self.get_help_option(ctx)
        for param in self.get_params(ctx):
            record = param.get_help_record(ctx)
            if record is None or isinstance(param, click.Argument):  # arguments are in the usage line
                continue
            title = "Execution" if param is help_option else section_of.get(param.name, "Options")
            if param.name == "output":
                groups[title].insert(0, record)
            else:
                groups[title].append(record)
            if title in names:
                names[title].append(max(param.opts, key=len))
        full = ctx.meta.get(HELP_ALL, False)
        for title, rows in groups.items():
            if rows and (full or title == "Options"):
                with formatter.section(title):
                    formatter.write_dl(rows)
        if not full:
            shared = [(title, opts) for title, opts in names.items() if opts]
            if shared:
                with formatter.section(f"Shared options (their help: rgbaz {ctx.info_name} --help-all)"):
                    _write_names(formatter, shared)


def _write_names(formatter, rows) -> None:
    """``title  --a, --b, ...`` rows, the names packed into the width and never broken at a hyphen
    (click's wrapping would split ``--input-colorspace``)."""
    col = max(len(title) for title, _ in rows) + 2
    room = max(20, (formatter.width or 78) - formatter.current_indent - col)
    for title, opts in rows:
        lines, line = [], ""
        for k, name in enumerate(opts):
            piece = name + ("," if k < len(opts) - 1 else "")
            if line and len(line) + 1 + len(piece) > room:
                lines.append(line)
                line = piece
            else:
                line = f"{line} {piece}" if line else piece
        lines.append(line)
        for k, text in enumerate(lines):
            formatter.write(" " * formatter.current_indent + (title if k == 0 else "").ljust(col) + text + "\n")


#: ctx.meta key: the help asked for is --help-all's (every option's help)
HELP_ALL = "rgbaz.help_all"


def _help_all(ctx, param, value):
    if not value or ctx.resilient_parsing:
        return
    ctx.meta[HELP_ALL] = True
    click.echo(ctx.get_help(), color=ctx.color)
    ctx.exit()


def _env(name: str) -> dict:
    return dict(envvar=ENV[name], show_envvar=True)


@dataclass
class Run:
    output: str | None = None
    verbose: int = 0
    quiet: bool = False
    threads: int = 0
    no_clobber: bool = False
    zero_is_inf: bool = False
    unpremultiplied: bool = False
    z_filter: str = "closest"
    compression: str = "zip"
    colour_type: str | None = None
    metadata_from: int | None = None
    display: str | None = None
    view: str | None = None
    frames: str | None = None
    missing: str = "error"
    skip_existing: bool = False
    json_log: str | None = None
    parallel: int = 0
    scheduler: str | None = None
    dry_run: bool = False
    compression_level: int | None = None
    #: channel_options' values as given (the library parses them once, rgbaz.shot.requests.read_options;
    #: None: the command has no channel_options and reads the beauty only)
    channels: str | None = None
    data_channels: str | None = None
    colour_channels: str | None = None
    input_colorspace: str = "auto"

    def log(self, msg: str, level: int = 1):
        """Print ``msg`` on stderr when -v was given ``level`` times (never with -q)."""
        if not self.quiet and self.verbose >= level:
            click.echo(f"rgbaz: {msg}", err=True)

    def warn(self, msg: str):
        if not self.quiet:
            click.echo(f"rgbaz: warning: {msg}", err=True)

    def start(self):
        """Configure thread pools; called by commands before heavy work."""
        from rgbaz.core.threads import configure_threads
        configure_threads(self.threads or None)
        if self.threads:
            os.environ.setdefault("NUMBA_NUM_THREADS", str(self.threads))
        if self.quiet:  # -q: not even the one-line notice that numba is compiling
            from rgbaz.kernels import aot
            aot.notify = None
        if self.verbose >= 2 and not self.quiet:  # why a command started slowly (numba instead)
            from rgbaz.kernels.aot import status
            self.log(f"kernels: {status()}", 2)

    @property
    def command_line(self) -> str:
        """This run's command line, as the rgbaz:commandLine attribute of the outputs records it."""
        return shlex.join(["rgbaz", *sys.argv[1:]])

    @property
    def debug(self) -> bool:
        """--debug (the group's option, which sets RGBAZ_DEBUG=1): tracebacks for errors, a shot's too."""
        return os.environ.get("RGBAZ_DEBUG") == "1"

    def progress(self):
        """True when a progress bar may be drawn (stderr is a terminal and not -q)."""
        return not self.quiet and sys.stderr.isatty()

    def shot(self, command: str, inputs=(), **options):
        """Run ``command`` on ``inputs`` with its own ``options`` and this run's shared ones through
        :func:`rgbaz.api.run_shot`, the function a script calls, as one frame or a shot of frames, and
        exit with its status (see ``shot_options``); -n prints what it would do instead."""
        from rgbaz.api import dry_run_lines, run_shot

        if self.channels is not None:  # channel_options
            options.update(channels=self.channels, data_channels=self.data_channels,
                           colour_channels=self.colour_channels, input_colorspace=self.input_colorspace)
        options.update(zero_is_inf=self.zero_is_inf, unpremultiplied=self.unpremultiplied,
                       compression=self.compression, compression_level=self.compression_level,
                       colour_type=self.colour_type, no_clobber=self.no_clobber, display=self.display,
                       view=self.view, metadata_from=self.metadata_from, command_line=self.command_line)
        front_end = dict(quiet=self.quiet, verbose=self.verbose, debug=self.debug,
                         bar=frame_bar if self.progress() else None, warn=self.warn, log=self.log,
                         echo=click.echo, err=lambda line: click.echo(line, err=True), out=click.echo)
        result = run_shot(command, list(inputs), self.output, frames=self.frames, missing=self.missing,
                          skip_existing=self.skip_existing, parallel=self.parallel, scheduler=self.scheduler,
                          json_log=self.json_log, dry_run=self.dry_run, front_end=front_end, **options)
        if result.plan is not None:  # what the run would read and write, from its own plan; nothing written
            if options.get("as_json"):
                import json

                click.echo(json.dumps(result.plan, indent=2, allow_nan=False))
            else:
                for line in dry_run_lines(result.plan):
                    click.echo(line)
        if result.status:
            raise click.exceptions.Exit(result.status)


def frame_bar(total: int, label: str):
    """The shot's progress bar over frames, on stderr (the library asks for it through ``ShotSettings.bar``)."""
    return click.progressbar(length=total, label=label, file=click.get_text_stream("stderr"))


def _tell_the_group(vals: dict) -> None:
    """-v/-q and --debug of the command onto the group's context object (:class:`rgbaz.cli.main.State`),
    where the error handler and the warning printer read them (a command run on its own has none)."""
    ctx = click.get_current_context(silent=True)
    state = ctx.find_root().obj if ctx is not None else None
    if state is None or not hasattr(state, "verbosity"):
        return
    state.verbosity = (vals.get("verbose") or 0) - (1 if vals.get("quiet") else 0)
    state.debug = state.debug or os.environ.get("RGBAZ_DEBUG") == "1"


def _collect(kwargs, names):
    return {n: kwargs.pop(n) for n in names if n in kwargs}


def _has_shot_options(*functions) -> bool:
    """True when ``shot_options`` decorated the command (before or after ``common``)."""
    return any(getattr(fn, "_rgbaz_shot", False) for fn in functions)


#: option dest -> (old spelling, new spelling) of every renamed option (one name, one meaning across
#: commands: docs/operations.md lists them); the old spelling still works, hidden, with a warning
RENAMED: dict[str, tuple[str, str]] = {}


def renamed(old: str, new: str, dest: str, **option):
    """Decorator: ``old``, the former spelling of option ``new`` (whose value is ``dest``), hidden from
    the help; given, it warns and sets ``dest`` (:func:`common` applies it, so -q silences the warning)."""
    RENAMED[dest] = (old, new)
    return click.option(old, f"renamed__{dest}", hidden=True, default=None, **option)


def _apply_renames(kwargs: dict) -> list[str]:
    """Move each old spelling's value to its option (both given: a usage error); the warnings to say."""
    said = []
    for key in [k for k in kwargs if k.startswith("renamed__")]:
        value, dest = kwargs.pop(key), key[len("renamed__"):]
        if value is None:
            continue
        old, new = RENAMED[dest]
        if kwargs.get(dest) not in (None, value):
            raise click.UsageError(f"{old} is the old name of {new}: give {new} only")
        kwargs[dest] = value
        said.append(f"{old} is now {new} (one name, one meaning across commands); {old} will go away")
    return said


def common(output: bool = True, output_required: bool = True, dry_run: bool | None = None):
    """Decorator: -o/--output, -v/-q, --threads, --max-pixels, --no-clobber, --debug; passes ``run``.
    ``dry_run`` (default: ``output``, every command that writes) adds -n/--dry-run (:meth:`Run.shot`)."""
    dry_run = output if dry_run is None else dry_run

    def deco(f):
        @functools.wraps(f)
        def wrapper(*args, **kwargs):
            renames = _apply_renames(kwargs)
            # channel_options' --channels (diff has a --channels of its own: the channels it compares)
            carry = ("channels", "data_channels", "colour_channels", "input_colorspace") \
                if "data_channels" in kwargs else ()
            vals = _collect(kwargs, ("output", "verbose", "quiet", "threads", "no_clobber",
                                     "zero_is_inf", "unpremultiplied", "z_filter",
                                     "compression", "colour_half", "colour_float", "debug", "max_pixels",
                                     "metadata_from", "display", "view", "dry_run", "compression_level",
                                     *carry,
                                     # card/cards have a --frames of their own, not the shot's
                                     *(SHOT_FIELDS if _has_shot_options(f, wrapper) else ())))
            if vals.pop("debug", None):  # after the command as before it: the group's RGBAZ_DEBUG (Run.debug)
                os.environ["RGBAZ_DEBUG"] = "1"
            _tell_the_group(vals)
            if not vals.get("quiet"):
                for line in renames:
                    click.echo(f"rgbaz: warning: {line}", err=True)
            half, flt = vals.pop("colour_half", False), vals.pop("colour_float", False)
            if half and flt:  # not "the last one wins"
                raise click.UsageError("--half and --float contradict each other: give one of them")
            vals["colour_type"] = "half" if half else "float" if flt else None
            from rgbaz.core.limits import set_max_pixels
            set_max_pixels(vals.pop("max_pixels", None))
            run = Run(**{k: v for k, v in vals.items() if v is not None})
            # the output is checked (its folder, its format, --no-clobber) with every other value, before
            # any work, where the request is built (rgbaz.shot.requests.build_request)
            run.start()
            return f(*args, run=run, **kwargs)

        opts = [
            click.option("-v", "--verbose", count=True, help="Say more on stderr (repeat for more)."),
            click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors."),
            click.option("--threads", type=click.IntRange(0, MAX_THREADS), default=0, show_default=True,
                         help=f"Worker threads (0 = all cores; at most {MAX_THREADS}).", **_env("threads")),
            click.option("--max-pixels", type=click.IntRange(0), default=None, metavar="N",
                         help="Refuse inputs and results with more than N pixels (deep: samples), before "
                              f"reading them [default: $RGBAZ_MAX_PIXELS, else {DEFAULT_MAX_PIXELS}; 0 = no "
                              "limit]."),
            click.option("--debug", is_flag=True, help="Show a traceback on error."),
            click.option("--help-all", is_flag=True, is_eager=True, expose_value=False, callback=_help_all,
                         help="Show the help of every option, the shared ones too, and exit."),
        ]
        if dry_run:
            opts.append(click.option("-n", "--dry-run", is_flag=True,
                                     help="Print the frames, inputs and outputs it would use (after every "
                                          "check a real run makes first), and write nothing."))
        if output:
            opts += [
                click.option("-o", "--output", required=output_required, metavar="FILE", type=PATH,
                             help="Output file: EXR for .exr, no extension or '-' (stdout); any other "
                                  "extension is written in that format by OpenImageIO (.tif, .png, .jpg, "
                                  "...): float/half/16-bit formats get linear values, only 8-bit formats "
                                  "an 8-bit sRGB (display-referred) image; see --display."),
                click.option("--no-clobber", is_flag=True, help="Refuse to overwrite an existing output.",
                             **_env("no_clobber")),
            ]
        for o in reversed(opts):
            wrapper = o(wrapper)
        return wrapper

    return deco


def layer_input(f=None, *, z_filter: bool = False):
    """Decorator: the flags that say how input layers are read; ``z_filter=True`` adds --z-filter, for
    the commands that reconstruct depth inside a pixel (comp, shadow) and so honour it."""
    if f is None:
        return functools.partial(layer_input, z_filter=z_filter)
    if z_filter:
        f = _z_filter(f)
    f = click.option("--unpremultiplied", is_flag=True, **_env("unpremultiplied"),
                     help="Inputs hold unpremultiplied colour: premultiply once on read.")(f)
    f = click.option("--zero-is-inf", is_flag=True, help="Treat Z = 0 as infinitely far (empty).",
                     **_env("zero_is_inf"))(f)
    return f


def channel_options(f):
    """Decorator: --channels, --data-channels, --colour-channels (which channels beyond the beauty are
    carried, and how they composite: docs/channels.md) and --input-colorspace (plates)."""
    f = click.option("--input-colorspace", type=click.Choice(["auto", "linear", "srgb"]), default="auto",
                     show_default=True,
                     help="How plates (PNG, TIFF, JPEG, DPX... inputs) are made linear: by their colour-space "
                          "metadata (8/16-bit: sRGB unless it says linear), or as given.")(f)
    f = click.option("--colour-channels", metavar="PATTERNS", default=None,
                     help="Channels (comma-separated globs) to composite as colour-like, whatever their "
                          "names say.")(f)
    f = click.option("--data-channels", metavar="PATTERNS", default=None,
                     help="Channels (comma-separated globs) to treat as data (front-most value, never "
                          "blended), whatever their names say.")(f)
    f = click.option("--channels", metavar="LIST", default="all", show_default=True,
                     help="Channels beyond R,G,B,A,Z to carry: 'all', 'none' or comma-separated globs "
                          "(e.g. 'diffuse.*,N.*'); see docs/channels.md.")(f)
    return f


def _z_filter(f):
    return click.option("--z-filter", type=click.Choice(["closest", "center"]), default="closest",
                     show_default=True, **_env("z_filter"),
                     help="How the renderer filtered Z: 'closest' (min over the pixel, the production "
                          "default) or 'center' (point-sampled at the pixel centre).")(f)


def output_format(f):
    """Decorator: --compression and --half/--float for the written EXR, --display/--display-view for other
    formats (--view was the OCIO view's name; --views are stereo views, merge's)."""
    f = renamed("--view", "--display-view", "view", metavar="NAME")(f)
    f = click.option("--display-view", "view", metavar="NAME",
                     help="OCIO view of --display (default: the display's default view).")(f)
    f = click.option("--display", metavar="NAME",
                     help="Non-EXR output: apply this OCIO display transform (config $OCIO, else "
                          "OpenImageIO's built-in one) instead of the default (the sRGB curve for 8-bit "
                          "formats, linear values otherwise).")(f)
    f = click.option("--half", "colour_half", is_flag=True,
                     help="Write colour as half (default: the inputs' precision).")(f)
    f = click.option("--float", "colour_float", is_flag=True, help="Write colour as float.")(f)
    f = click.option("--compression", type=click.Choice(COMPRESSIONS, case_sensitive=False),
                     default="zip", show_default=True, help="EXR compression of the output.",
                     **_env("compression"))(f)
    f = click.option("--compression-level", type=click.IntRange(0, 12), default=None, metavar="N",
                     help="Deflate level of ZIP/ZIPS outputs, 0 (stored) .. 12: lower is faster, "
                          "higher smaller [default: 3].", **_env("compression_level"))(f)
    return f


def metadata_options(f):
    """Decorator: --metadata-from INDEX (every command that writes)."""
    return click.option("--metadata-from", type=click.IntRange(0), metavar="INDEX",
                        help="Give the output the header attributes (chromaticities, frame rate, camera, "
                             "custom attributes...) of input INDEX (0-based) instead of the first input's.")(f)


SHOT_FIELDS = ("frames", "missing", "skip_existing", "json_log", "parallel", "scheduler")


def _json_log(f):
    return click.option("--json-log", metavar="FILE", type=PATH,
                        help="Write one JSON line per frame: frame, inputs, output, seconds, warnings, "
                             "status.")(f)


def farm_options(f):
    """--json-log and --skip-existing: every command that writes a file per frame (the shot commands,
    card and cards)."""
    f = _json_log(f)
    f = click.option("--skip-existing", is_flag=True,
                     help="Skip frames whose output exists (a re-run after a kill does only what is "
                          "left).")(f)
    return f


def shot_options(f=None, *, listing: bool = False, writes: bool = True, black: bool = True):
    """Decorator: frame sequences (rgbaz.shot).  Any input or -o may be a frame pattern.

    Each command is offered only what it honours: ``listing=True`` (info) gives only --frames and
    --missing (the command lists files, it makes none); ``writes=False`` (diff) leaves out
    --skip-existing (no output to find); ``black=False`` leaves ``black`` out of --missing (a command
    that cannot take an empty layer for a missing frame: :data:`rgbaz.shot.commands.BLACK_OK`).
    """
    if f is None:
        return functools.partial(shot_options, listing=listing, writes=writes, black=black)
    f._rgbaz_shot = True  # common() hands these flags to the Run only for commands that have them
    black = black and not listing
    if not listing:
        f = click.option("--scheduler", metavar="ADDRESS",
                         help="Send each frame as a task to this Dask distributed scheduler (tcp://host:8786); "
                              "its workers must see the same files. Needs rgbaz[dask].")(f)
        f = click.option("--parallel", type=click.IntRange(0), default=0, metavar="N",
                         help="Run frames in N worker processes on this machine [default: this process, "
                              "reading ahead and writing behind].")(f)
        f = farm_options(f) if writes else _json_log(f)
    f = click.option("--missing", type=click.Choice(["error", "skip", "black"] if black else ["error", "skip"]),
                     default="error", show_default=True,
                     help="A missing input frame: error (report it, go on, exit 2), skip (report it, "
                          "exit 0)" + (" or black (an empty layer, as oiiotool's --missingfile black)"
                                       if black else "") + ".")(f)
    f = click.option("--frames", metavar="LIST",
                     help="Frames: 1001-1100, 1001-1100x2,1200 [default: first to last on disk; gaps are "
                          "reported]. Patterns: #### or @@@@ = one digit each (a single # is one digit, "
                          "where oiiotool reads four), %04d, $F4, inline fg.1001-1100#.exr"
                          + ("." if listing else "; an input without one is read once for every frame."))(f)
    return f


class AttachmentType(click.ParamType):
    """``[INDEX=]VALUE`` of --matte and --offset, parsed once, here, into a
    :class:`rgbaz.ops.composite.Attachment` (an offset's value into (dx, dy)); the index is checked
    against the inputs where the request is built (:func:`rgbaz.shot.requests.build_request`)."""

    def __init__(self, what: str, offset: bool = False):
        self.what, self.offset = what, offset
        self.name = what.lstrip("-")

    def shell_complete(self, ctx, param, incomplete):
        """--matte names a file: the shell completes it (an offset is numbers)."""
        from click.shell_completion import CompletionItem

        return [] if self.offset else [CompletionItem(incomplete, type="file")]

    def convert(self, value, param, ctx):
        from rgbaz.ops.composite import Attachment, parse_attachment, parse_offset

        if isinstance(value, Attachment):
            return value
        return parse_attachment(value, self.what, value=parse_offset if self.offset else None)


def attachments(f):
    """--matte and --offset, shared by over, zmin and comp (checked against the inputs before any work,
    where the request is built)."""
    f = click.option("--offset", "offsets", multiple=True, metavar="[INDEX=]X,Y",
                     type=AttachmentType("--offset", offset=True),
                     help="Move input INDEX (0-based, default 0) by X,Y pixels (a sprite offset). "
                          "Repeatable.")(f)
    f = click.option("--matte", "mattes", multiple=True, metavar="[INDEX=]FILE[:CHANNEL]",
                     type=AttachmentType("--matte"),
                     help="Multiply input INDEX (0-based, default 0) by a one-bit or grey matte from "
                          "another file (CHANNEL defaults to A, else Y, else R), in the input's own "
                          "pixel coordinates (before --offset). Repeatable.")(f)
    return f
