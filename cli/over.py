"""``rgbaz over IN... -o OUT``: Porter-Duff over, IN[0] front-most."""
from __future__ import annotations

import click

from .options import attachments, common, layer_input, metadata_options, output_format


@click.command(name="over")
@click.argument("inputs", nargs=-1, required=True, metavar="IN...")
@attachments
@layer_input
@output_format
@metadata_options
@common()
def command(inputs, mattes, offsets, run):
    """Composite IN[0] over IN[1] over ... (premultiplied; Z of the front-most non-empty pixel).

    \b
    Examples:
      rgbaz over fg.exr bg.exr -o out.exr
      rgbaz over title.exr plate.exr --matte 0=title_key.exr:R --offset 0=120,64 -o out.exr
    """
    from rgbaz.io import write_layer
    from rgbaz.ops.composite import over_files

    result = over_files(list(inputs), mattes=mattes, offsets=offsets, read_options=run.read_options(),
                        log=run.log, warn=run.warn)
    write_layer(result, run.output, **run.write_options(inputs))
