"""``rgbaz over IN... -o OUT``: Porter-Duff over, IN[0] front-most."""
from __future__ import annotations

import click

from .options import (
    Command, PATH, attachments, common, layer_input, metadata_options, output_format, shot_options,
    channel_options,
)


@click.command(name="over", cls=Command)
@click.argument("inputs", nargs=-1, required=True, metavar="IN...", type=PATH)
@attachments
@layer_input
@channel_options
@output_format
@metadata_options
@shot_options
@common()
def command(inputs, mattes, offsets, run):
    """Composite IN[0] over IN[1] over ... (premultiplied; Z of the front-most non-empty pixel).

    \b
    Examples:
      rgbaz over fg.exr bg.exr -o out.exr
      rgbaz over title.exr plate.exr --matte 0=title_key.exr:R --offset 0=120,64 -o out.exr
      rgbaz over fg.####.exr plate.exr --frames 1001-1100 -o comp.####.exr
    """
    run.shot("over", inputs, mattes=mattes, offsets=offsets)
