"""``rgbaz deepen FLAT -o DEEP``: a flat image as a deep one, one sample per pixel (oiiotool's --deepen)."""
from __future__ import annotations

import click

from .deepout import deep_output, settle_compression
from .options import Command, PATH, common, layer_input, metadata_options, shot_options


@click.command(name="deepen", cls=Command)
@click.argument("input", metavar="FLAT", type=PATH)
@click.option("--z", "z", type=float, default=1.0, show_default=True, metavar="DEPTH",
              help="Depth of the samples when the image has no Z channel.")
@click.option("--thickness", type=float, default=None, metavar="D",
              help="Make volume samples: ZBack = Z + D (default: point samples, no ZBack).")
@deep_output
@layer_input
@metadata_options
@shot_options
@common()
def command(input, z, thickness, run):
    """Turn a flat image into a deep one by oiiotool's --deepen rule.

    A pixel gets one sample when a colour channel is non-zero or, in an
    image with Z, its stored Z is neither 0 nor >= 1e30; the sample holds
    the pixel's values, at its Z (or --z where the image has none).

    \b
    Examples:
      rgbaz deepen plate.exr -o plate_deep.exr
      rgbaz deepen matte_painting.exr --z 1000 -o far.exr
      rgbaz deepen smoke.exr --thickness 0.5 -o smoke_deep.exr
    """
    settle_compression(run)
    run.shot("deepen", [input], z=z, thickness=thickness)
