"""``rgbaz recolor DEEP FLAT -o DEEP``: deep opacity, flat colour (Nuke's DeepRecolor)."""
from __future__ import annotations

import click

from .deepout import deep_output, settle_compression
from .options import Command, PATH, common, layer_input, metadata_options, shot_options


@click.command(name="recolor", cls=Command)
@click.argument("deep", metavar="DEEP", type=PATH)
@click.argument("flat", metavar="FLAT", type=PATH)
@click.option("--target-alpha", is_flag=True,
              help="Also rescale the samples' alphas so that the flattened alpha is FLAT's alpha.")
@deep_output
@layer_input
@metadata_options
@shot_options
@common()
def command(deep, flat, target_alpha, run):
    """Give DEEP's samples FLAT's colour, each in proportion to its share of the flattened pixel.

    Flattening the result gives FLAT's colour back (and FLAT's alpha with
    --target-alpha) wherever DEEP has samples; a graded or relit flat
    beauty can then take part in deep holdouts and merges.

    \b
    Examples:
      rgbaz recolor render_deep.exr graded_beauty.exr -o graded_deep.exr
      rgbaz recolor render_deep.exr relit.exr --target-alpha -o relit_deep.exr
    """
    settle_compression(run)
    run.shot("recolor", [deep, flat], target_alpha=target_alpha)
