"""Options shared by every command, defined once.

``common`` adds -o/--output, -v/-q, --threads, --no-clobber, --debug;
``layer_input`` adds the reading flags (--zero-is-inf, --unpremultiplied,
--z-filter); ``output_format`` adds --compression, --half/--float and
--display/--view; ``metadata_options`` adds --metadata-from;
``attachments`` adds --matte and --offset (over, zmin, comp).
Commands receive them as a :class:`Run` object named ``run``.
"""
from __future__ import annotations

import functools
import os
import shlex
import sys
from dataclasses import dataclass

import click

from rgbaz.formats import COMPRESSIONS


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

    def log(self, msg: str, level: int = 1):
        """Print ``msg`` on stderr when -v was given ``level`` times (never with -q)."""
        if not self.quiet and self.verbose >= level:
            click.echo(f"rgbaz: {msg}", err=True)

    def warn(self, msg: str):
        if not self.quiet:
            click.echo(f"rgbaz: warning: {msg}", err=True)

    def start(self):
        """Configure thread pools; called by commands before heavy work."""
        from rgbaz.threads import configure_threads
        configure_threads(self.threads or None)
        if self.threads:
            os.environ.setdefault("NUMBA_NUM_THREADS", str(self.threads))
        if self.verbose >= 2 and not self.quiet:  # why a command started slowly (numba instead)
            from rgbaz.kernels.aot import status
            self.log(f"kernels: {status()}", 2)

    def write_options(self, inputs=()) -> dict:
        """The flat writer's keywords; ``inputs`` are the command's input layers (for --metadata-from)."""
        return dict(compression=self.compression, colour_type=self.colour_type,
                    no_clobber=self.no_clobber, display=self.display, view=self.view, **self.metadata(inputs))

    @property
    def command_line(self) -> str:
        """This run's command line, as the rgbaz:commandLine attribute of the outputs records it."""
        return shlex.join(["rgbaz", *sys.argv[1:]])

    def metadata(self, inputs=()) -> dict:
        """Any writer's metadata keywords: the attributes of input --metadata-from (None: the layer's
        own, i.e. the first input's) and the command line."""
        source = None
        if self.metadata_from is not None:
            from rgbaz.errors import UsageError
            from rgbaz.io import read_attributes

            if self.metadata_from >= len(inputs):
                n = len(inputs)
                raise UsageError(f"--metadata-from {self.metadata_from}: no such input ({n} input"
                                 f"{'s' if n != 1 else ''}, counted from 0)")
            source = read_attributes(inputs[self.metadata_from])
        return dict(metadata_from=source, command_line=self.command_line)

    def read_options(self) -> dict:
        return dict(zero_is_inf=self.zero_is_inf, unpremultiplied=self.unpremultiplied)

    def progress(self):
        """True when a progress bar may be drawn (stderr is a terminal and not -q)."""
        return not self.quiet and sys.stderr.isatty()


def _collect(kwargs, names):
    return {n: kwargs.pop(n) for n in names if n in kwargs}


def common(output: bool = True, output_required: bool = True):
    """Decorator: -o/--output, -v/-q, --threads, --no-clobber, --debug; passes ``run``."""

    def deco(f):
        @functools.wraps(f)
        def wrapper(*args, **kwargs):
            vals = _collect(kwargs, ("output", "verbose", "quiet", "threads", "no_clobber",
                                     "zero_is_inf", "unpremultiplied", "z_filter",
                                     "compression", "colour_type", "debug", "metadata_from", "display", "view"))
            vals.pop("debug", None)
            run = Run(**{k: v for k, v in vals.items() if v is not None})
            if run.output is not None:  # an output nothing can write fails before the work
                from rgbaz.io.image import check_output
                check_output(run.output, run.display, run.view)
            run.start()
            return f(*args, run=run, **kwargs)

        opts = [
            click.option("-v", "--verbose", count=True, help="Say more on stderr (repeat for more)."),
            click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors."),
            click.option("--threads", type=click.IntRange(0), default=0, show_default=True,
                         help="Worker threads (0 = all cores)."),
            click.option("--debug", is_flag=True, help="Show a traceback on error."),
        ]
        if output:
            opts += [
                click.option("-o", "--output", required=output_required, metavar="FILE",
                             help="Output file: EXR for .exr, no extension or '-' (stdout); any other "
                                  "extension is written in that format by OpenImageIO (.tif, .png, .jpg, "
                                  "...): float/half/16-bit formats get linear values, only 8-bit formats "
                                  "an 8-bit sRGB (display-referred) image; see --display."),
                click.option("--no-clobber", is_flag=True, help="Refuse to overwrite an existing output."),
            ]
        for o in reversed(opts):
            wrapper = o(wrapper)
        return wrapper

    return deco


def layer_input(f):
    """Decorator: the flags that say how input layers are read."""
    f = click.option("--z-filter", type=click.Choice(["closest", "center"]), default="closest",
                     show_default=True,
                     help="How the renderer filtered Z: 'closest' (min over the pixel, the production "
                          "default) or 'center' (point-sampled at the pixel centre).")(f)
    f = click.option("--unpremultiplied", is_flag=True,
                     help="Inputs hold unpremultiplied colour: premultiply once on read.")(f)
    f = click.option("--zero-is-inf", is_flag=True, help="Treat Z = 0 as infinitely far (empty).")(f)
    return f


def output_format(f):
    """Decorator: --compression and --half/--float for the written EXR, --display/--view for other formats."""
    f = click.option("--view", metavar="NAME",
                     help="OCIO view of --display (default: the display's default view).")(f)
    f = click.option("--display", metavar="NAME",
                     help="Non-EXR output: apply this OCIO display transform (config $OCIO, else "
                          "OpenImageIO's built-in one) instead of the default (the sRGB curve for 8-bit "
                          "formats, linear values otherwise).")(f)
    f = click.option("--half", "colour_type", flag_value="half",
                     help="Write colour as half (default: the inputs' precision).")(f)
    f = click.option("--float", "colour_type", flag_value="float", help="Write colour as float.")(f)
    f = click.option("--compression", type=click.Choice(COMPRESSIONS, case_sensitive=False),
                     default="zip", show_default=True, help="EXR compression of the output.")(f)
    return f


def metadata_options(f):
    """Decorator: --metadata-from INDEX (every command that writes)."""
    return click.option("--metadata-from", type=click.IntRange(0), metavar="INDEX",
                        help="Give the output the header attributes (chromaticities, frame rate, camera, "
                             "custom attributes...) of input INDEX (0-based) instead of the first input's.")(f)


def attachments(f):
    """--matte and --offset, shared by over, zmin and comp."""
    f = click.option("--offset", "offsets", multiple=True, metavar="[INDEX=]X,Y",
                     help="Move input INDEX (0-based, default 0) by X,Y pixels (a sprite offset). "
                          "Repeatable.")(f)
    f = click.option("--matte", "mattes", multiple=True, metavar="[INDEX=]FILE[:CHANNEL]",
                     help="Multiply input INDEX (0-based, default 0) by a one-bit or grey matte from "
                          "another file (CHANNEL defaults to A, else Y, else R), in the input's own "
                          "pixel coordinates (before --offset). Repeatable.")(f)
    return f
