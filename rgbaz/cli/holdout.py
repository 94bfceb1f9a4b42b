"""``rgbaz holdout A B... -o OUT``: deep A held out by B (deep, or flat with Z)."""
from __future__ import annotations

import click

from .deepout import deep_output, settle_compression
from .options import Command, PATH, common, layer_input, metadata_options, shot_options


@click.command(name="holdout", cls=Command)
@click.argument("inputs", nargs=-1, required=True, metavar="A B...", type=PATH)
@click.option("--frontier", is_flag=True,
              help="oiiotool's --deepholdout rule: keep only A's samples in front of the depth where a "
                   "holdout has its first opaque sample (a straddling volume is split there).")
@click.option("--flatten", "flat", is_flag=True, help="Write the flattened result (a flat image, front Z).")
@deep_output
@layer_input
@metadata_options
@shot_options
@common()
def command(inputs, frontier, flat, run):
    """Hold the samples of A out by B (and further holdouts): Nuke's DeepHoldout.

    Each sample of A is multiplied by the holdouts' transmittance in front
    of it; partly overlapping volumes are split and coincident samples
    shared by merge's volumetric rule, so that flatten(holdout(A, B)) +
    flatten(holdout(B, A)) = flatten(merge(A, B)). The output is deep (A's
    samples split at B's boundaries), or flat with --flatten.

    \b
    Examples:
      rgbaz holdout Balls.exr Leaves.exr Trunks.exr -o balls_held.exr
      rgbaz holdout fx.exr plate_with_z.exr --flatten -o fx_held.exr
      rgbaz holdout Balls.exr Leaves.exr --frontier -o as_oiiotool.exr
      rgbaz holdout fx.####.exr set.exr --frames 1-100 -o fx_held.####.exr
    """
    settle_compression(run)
    run.shot("holdout", inputs, frontier=frontier, flatten=flat)
