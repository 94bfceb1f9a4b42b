"""``rgbaz flatten IN -o OUT``: flatten a deep image front to back."""
from __future__ import annotations

import click

from .options import (
    Command, PATH, common, layer_input, metadata_options, output_format, shot_options,
    channel_options,
)


@click.command(name="flatten", cls=Command)
@click.argument("input", metavar="IN", type=PATH)
@click.option("--z-rule", type=click.Choice(["front", "alpha-weighted", "opaque"]), default="front",
              show_default=True,
              help="Flattened Z: 'front' = Z of the front-most non-empty sample (a closest-filtered Z, as "
                   "rgbaz assumes of flat Z); 'alpha-weighted' = depth averaged with the weights the "
                   "samples get in the composite; 'opaque' = depth where accumulated alpha reaches 1 "
                   "(inf if never). Empty pixels get Z = inf.")
@click.option("--cull", type=float, default=None, metavar="ALPHA",
              help="Stop compositing once accumulated alpha reaches ALPHA.")
@layer_input
@channel_options
@output_format
@metadata_options
@shot_options(black=False)
@common()
def command(input, z_rule, cull, run):
    """Tidy a deep image (split, merge, sort) and composite its samples front to back with over.

    \b
    Examples:
      rgbaz flatten merged.exr -o flat.exr
      rgbaz flatten render_deep.exr --z-rule opaque --float -o flat.exr
      rgbaz flatten deep.%04d.exr -o flat.%04d.exr --json-log flatten.jsonl
    """
    run.shot("flatten", [input], z_rule=z_rule, cull=cull)
