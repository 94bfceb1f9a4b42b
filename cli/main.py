"""``rgbaz``: the command group, lazy command loading and the one error handler.

Commands are imported only when invoked, so ``rgbaz --help`` and
``rgbaz info`` never import numba.
"""
from __future__ import annotations

import importlib
import os
import sys

import click

# name -> (module in rgbaz.cli, one-line help shown by ``rgbaz --help``)
COMMANDS = {
    "over": ("over", "Porter-Duff over of layers, front-most first."),
    "zmin": ("zmin", "Per-pixel nearest layer by Z (Duff's zmin)."),
    "comp": ("comp", "Duff's comp: depth composite with sub-pixel coverage of crossing layers."),
    "merge": ("merge", "Deep merge (tidy) of deep and flat layers; deep output."),
    "flatten": ("flatten", "Flatten a deep image front to back."),
    "blur": ("blur", "Motion blur: accumulate sub-frames or blur along motion vectors."),
    "shadow": ("shadow", "Drop-shadow layer from caster layers, a light and a ground plane."),
    "info": ("info", "Describe EXR files: parts, channels, windows, Z and deep statistics."),
    "diff": ("diff", "Per-channel error between two images (RMSE, max, PSNR)."),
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

    def format_commands(self, ctx, formatter):
        rows = [(name, help_) for name, (_, help_) in COMMANDS.items()]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


#: the distributions ``--version`` names (read from their metadata: importing numba would cost 0.4 s)
VERSION_OF = ("numpy", "numba", "llvmlite", "OpenEXR", "OpenImageIO", "click")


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

    click.echo(f"rgbaz, version {__version__} (Python {platform.python_version()})\n"
               + ", ".join(f"{name} {of(name)}" for name in VERSION_OF) + f"\nkernels: {status()}")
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


def _debug_wanted(argv) -> bool:
    return "--debug" in argv or os.environ.get("RGBAZ_DEBUG") == "1"


def main(argv=None):
    """Entry point: run the group, turn every error into one line and an exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = _debug_wanted(argv)
    try:
        rv = cli.main(args=argv, prog_name="rgbaz", standalone_mode=False)
        # without standalone mode click returns ctx.exit(N) / raise Exit(N) as N instead of exiting
        if isinstance(rv, int) and not isinstance(rv, bool) and rv:
            sys.exit(rv)
    except click.exceptions.Exit as e:
        sys.exit(e.exit_code)
    except click.Abort:
        click.echo("rgbaz: error: interrupted", err=True)
        sys.exit(130)
    except click.ClickException as e:
        if debug:
            import traceback
            traceback.print_exc()
        msg = e.format_message().replace("\n", " ")
        click.echo(f"rgbaz: error: {msg}", err=True)
        sys.exit(2 if isinstance(e, click.UsageError) else e.exit_code)
    except KeyboardInterrupt:
        click.echo("rgbaz: error: interrupted", err=True)
        sys.exit(130)
    except BrokenPipeError:
        sys.exit(1)
    except Exception as e:  # noqa: BLE001 - the one place errors become messages
        from rgbaz.errors import RgbazError

        if debug:
            import traceback
            traceback.print_exc()
        if isinstance(e, RgbazError):
            click.echo(f"rgbaz: error: {e}".replace("\n", " "), err=True)
            sys.exit(e.exit_code)
        if isinstance(e, MemoryError):
            click.echo("rgbaz: error: out of memory", err=True)
            sys.exit(1)
        if isinstance(e, OSError):
            where = f"{e.filename}: " if getattr(e, "filename", None) else ""
            click.echo(f"rgbaz: error: {where}{e.strerror or e}", err=True)
            sys.exit(1)
        click.echo(f"rgbaz: error: internal error: {type(e).__name__}: {e} (run with --debug for a traceback)"
                   .replace("\n", " "), err=True)
        sys.exit(1)
    sys.exit(0)


if __name__ == "__main__":  # pragma: no cover
    main()
