"""``rgbaz zmin IN... -o OUT``: per pixel the nearest input (Duff's zmin)."""
from __future__ import annotations

import click

from .options import (
    Command, PATH, attachments, common, layer_input, metadata_options, output_format, shot_options,
    channel_options,
)


@click.command(name="zmin", cls=Command)
@click.argument("inputs", nargs=-1, required=True, metavar="IN...", type=PATH)
@attachments
@layer_input
@channel_options
@output_format
@metadata_options
@shot_options
@common()
def command(inputs, mattes, offsets, run):
    """Per pixel, the rgbaz of the input with the smallest Z (empty pixels and NaN Z never win; ties go to
    the earlier input).

    \b
    Examples:
      rgbaz zmin a.exr b.exr c.exr -o out.exr
      rgbaz zmin --zero-is-inf a.exr b.exr -o out.exr
      rgbaz zmin a.####.exr b.####.exr -o out.####.exr --parallel 2
    """
    run.shot("zmin", inputs, mattes=mattes, offsets=offsets)
