"""``rgbaz merge IN... -o OUT``: deep merge (tidy) of deep and flat layers; deep output."""
from __future__ import annotations

import click

from rgbaz.formats import DEEP_WRITE_COMPRESSIONS

from .options import common, layer_input, metadata_options


@click.command(name="merge")
@click.argument("inputs", nargs=-1, required=True, metavar="IN...")
@click.option("--cull", type=float, default=None, metavar="ALPHA",
              help="Occlusion culling: drop the samples behind the one at which accumulated alpha "
                   "reaches ALPHA (e.g. 0.999). Default: keep everything.")
@click.option("--compression", type=click.Choice(DEEP_WRITE_COMPRESSIONS, case_sensitive=False), default="zips",
              show_default=True, help="EXR compression of the deep output (OpenEXR allows only these for deep).")
@click.option("--half", "colour_type", flag_value="half", help="Write colour as half (default: as the inputs).")
@click.option("--float", "colour_type", flag_value="float", help="Write colour as float.")
@layer_input
@metadata_options
@common()
def command(inputs, cull, run):
    """Deep-merge deep and flat layers into one tidy deep image.

    Samples are concatenated, partially overlapping volume samples split at
    each other's boundaries, coincident samples merged (OpenEXR's rule) and
    sorted by (Z, ZBack), ties in input order. A flat pixel that is not empty
    becomes one point sample at its Z. Inputs may have different channels
    (missing colour = 0, missing ZBack = Z). The output is deep (scan lines).

    \b
    Examples:
      rgbaz merge Leaves.exr Balls.exr Trunks.exr -o merged.exr
      rgbaz merge fog.exr plate.exr --cull 0.999 -o merged.exr
    """
    from rgbaz.io import write_deep
    from rgbaz.io.image import require_exr
    from rgbaz.ops.deep import merge_files

    require_exr(run.output, "a deep image")  # before the work, not after
    result = merge_files(list(inputs), cull=cull, read_options=run.read_options(), log=run.log)
    # common() collects --compression and --half/--float into run
    write_deep(result, run.output, run.compression, colour_type=run.colour_type, no_clobber=run.no_clobber,
               **run.metadata(inputs))
