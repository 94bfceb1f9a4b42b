"""``rgbaz zmin IN... -o OUT``: per pixel the nearest input (Duff's zmin)."""
from __future__ import annotations

import click

from .options import attachments, common, layer_input, metadata_options, output_format


@click.command(name="zmin")
@click.argument("inputs", nargs=-1, required=True, metavar="IN...")
@attachments
@layer_input
@output_format
@metadata_options
@common()
def command(inputs, mattes, offsets, run):
    """Per pixel, the rgbaz of the input with the smallest Z (empty pixels and NaN Z never win; ties go to
    the earlier input).

    \b
    Examples:
      rgbaz zmin a.exr b.exr c.exr -o out.exr
      rgbaz zmin --zero-is-inf a.exr b.exr -o out.exr
    """
    from rgbaz.io import write_layer
    from rgbaz.ops.composite import zmin_files

    result = zmin_files(list(inputs), mattes=mattes, offsets=offsets, read_options=run.read_options(),
                        log=run.log, warn=run.warn)
    write_layer(result, run.output, **run.write_options(inputs))
