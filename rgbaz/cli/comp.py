"""``rgbaz comp IN... -o OUT [--method ...]``: Duff's comp with corner-depth coverage."""
from __future__ import annotations

import click

from .options import (
    Command, PATH, attachments, common, layer_input, metadata_options, output_format, shot_options,
    channel_options,
)


@click.command(name="comp", cls=Command)
@click.argument("inputs", nargs=-1, required=True, metavar="IN...", type=PATH)
@click.option("--method", default="auto", show_default=True, metavar="auto|analytic|subsample:K",
              help="auto: coverage only where layers overlap in depth inside a pixel, over in depth order "
                   "elsewhere; analytic: the 16-case corner kernel on every pixel; subsample:K: K x K "
                   "depth samples per pixel (any number of layers; the accuracy reference). auto and "
                   "analytic sample pixels where three or more layers overlap (auto:K / analytic:K, "
                   "default K = 4).")
@click.option("--debug-coverage", metavar="FILE", type=PATH,
              help="Also write where coverage was computed: R = beta (share of the pixel where IN[0] is in "
                   "front), G = confused, B = examined, A = 1.")
@attachments
@layer_input(z_filter=True)
@channel_options
@output_format
@metadata_options
@shot_options
@common()
def command(inputs, method, debug_coverage, mattes, offsets, run):
    """Depth-composite layers that may cross inside pixels (Duff 1985, c = beta (f over b) +
    (1 - beta) (b over f)). Deep inputs are deep-merged and flattened.

    \b
    Examples:
      rgbaz comp a.exr b.exr -o out.exr
      rgbaz comp a.exr b.exr c.exr --method subsample:8 -o ref.exr
      rgbaz comp a.exr b.exr --z-filter center --debug-coverage cov.exr -o out.exr
      rgbaz comp a.####.exr b.####.exr --frames 1001-1010 --skip-existing -o out.####.exr
    """
    run.shot("comp", inputs, method=method, z_filter=run.z_filter, debug_coverage=debug_coverage, mattes=mattes,
             offsets=offsets)
