"""The output options of the commands that write deep images (holdout, deepen, recolor): merge's
--compression (OpenEXR's deep compressions, $RGBAZ_COMPRESSION when it is one of them) and --half/--float."""
from __future__ import annotations

import os

import click
from click.core import ParameterSource

from rgbaz.core.formats import DEEP_WRITE_COMPRESSIONS, deep_compression_default

from .options import ENV


def deep_output(f):
    """Decorator: --compression (deep choices, default zips) and --half/--float."""
    f = click.option("--half", "colour_half", is_flag=True, help="Write colour as half (default: as the inputs).")(f)
    f = click.option("--float", "colour_float", is_flag=True, help="Write colour as float.")(f)
    f = click.option("--compression", type=click.Choice(DEEP_WRITE_COMPRESSIONS, case_sensitive=False),
                     default="zips", show_default=True,
                     help="EXR compression of the output (OpenEXR allows only these for deep). Default: "
                          "$RGBAZ_COMPRESSION when it is one of these (zip: zips), else zips.")(f)
    return f


def settle_compression(run) -> None:
    """$RGBAZ_COMPRESSION when --compression was not given (read here, not by click: most of its values
    are flat-only and must not break a deep command), as merge does."""
    if click.get_current_context().get_parameter_source("compression") is ParameterSource.DEFAULT:
        run.compression, note = deep_compression_default(os.environ.get(ENV["compression"]))
        if note:
            run.log(note)
