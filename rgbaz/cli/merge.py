"""``rgbaz merge IN... -o OUT``: deep merge (tidy) of deep and flat layers; deep output."""
from __future__ import annotations

import click

from rgbaz.core.formats import DEEP_WRITE_COMPRESSIONS

from .deepout import settle_compression
from .options import (
    Command, PATH, common, layer_input, metadata_options, shot_options, channel_options,
)


class TileSize(click.ParamType):
    """``W,H`` (or ``W``: square tiles) as ``(W, H)``."""

    name = "W,H"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        parts = str(value).replace("x", ",").split(",")
        try:
            w, h = (int(p) for p in (parts * 2 if len(parts) == 1 else parts))
        except ValueError:
            self.fail(f"'{value}' is not a tile size WIDTH,HEIGHT (e.g. 64,64)", param, ctx)
        if w < 1 or h < 1:
            self.fail(f"tile size {w}x{h} must be at least 1x1", param, ctx)
        return w, h


@click.command(name="merge", cls=Command)
@click.argument("inputs", nargs=-1, required=True, metavar="IN...", type=PATH)
@click.option("--cull", type=float, default=None, metavar="ALPHA",
              help="Occlusion culling: drop the samples behind the one at which accumulated alpha "
                   "reaches ALPHA (e.g. 0.999). Default: keep everything.")
@click.option("--compression", type=click.Choice(DEEP_WRITE_COMPRESSIONS, case_sensitive=False), default="zips",
              show_default=True,
              help="EXR compression of the output (OpenEXR allows only these for deep). Default: "
                   "$RGBAZ_COMPRESSION when it is one of these (zip: zips), else zips.")
@click.option("--half", "colour_half", is_flag=True, help="Write colour as half (default: as the inputs).")
@click.option("--float", "colour_float", is_flag=True, help="Write colour as float.")
@click.option("--tile", type=TileSize(), default=None,
              help="Write tiles of W x H pixels instead of scan lines (every part).")
@click.option("--views", default=None, metavar="V1,V2,...",
              help="Merge each view apart and write one deep part per view (named deep.V, with a view "
                   "attribute). An input with %V (or %v) in its name is that view's file; one without "
                   "is read as IN:V when it holds that view, else shared by every view.")
@click.option("--with-flat", is_flag=True,
              help="Also write the flattened image (front Z) as a flat part beside each deep part "
                   "(named flat, or flat.V with --views): a multi-part file.")
@layer_input
@channel_options
@metadata_options
@shot_options
@common()
def command(inputs, cull, tile, views, with_flat, run):
    """Deep-merge deep and flat layers into one tidy deep image.

    Samples are concatenated, partially overlapping volume samples split at
    each other's boundaries, coincident samples merged (OpenEXR's rule) and
    sorted by (Z, ZBack), ties in input order. A flat pixel that is not empty
    becomes one point sample at its Z. Inputs may have different channels
    (missing colour = 0, missing ZBack = Z). The output is deep, in scan
    lines or tiles; with --views or --with-flat it has one part per view
    and kind (deep.V, flat.V), which FILE:NAME and FILE:V select.

    \b
    Examples:
      rgbaz merge Leaves.exr Balls.exr Trunks.exr -o merged.exr
      rgbaz merge fog.exr plate.exr --cull 0.999 --tile 64,64 -o merged.exr
      rgbaz merge --views left,right %V/Balls.exr %V/Trunks.exr --with-flat -o stereo.exr
      rgbaz merge fx.####.exr static_set.exr --frames 1-100 -o merged.####.exr
    """
    # common() collects --compression and --half/--float into run; RGBAZ_COMPRESSION is read here, not by
    # click, because most of its values (piz, dwaa...) are flat-only and must not break merge
    settle_compression(run)
    run.shot("merge", inputs, cull=cull, tile=tile, views=views, with_flat=with_flat)
