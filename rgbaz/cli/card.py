"""``rgbaz card IMAGE -o CARD.exr --like LAYER.exr``: a billboard card as a layer (docs/cards.md)."""
from __future__ import annotations

import click

from rgbaz.core.formats import ANCHOR_ALIASES, ANCHORS, COLORSPACES, FACINGS, QUALITIES

from .options import Command, PATH, common, farm_options, output_format


def card_options(f):
    """The options ``card`` and ``cards`` share: reference camera, times, output kind, and how the
    frames run (the shot's --json-log, --skip-existing, --parallel, --scheduler; a --frames of their own)."""
    f._rgbaz_shot = True  # common() hands --frames and the farm flags to the Run (run.shot)
    f = click.option("--scheduler", metavar="ADDRESS",
                     help="Send each frame as a task to this Dask distributed scheduler (tcp://host:8786); "
                          "its workers must see the same files. Needs rgbaz[dask].")(f)
    f = click.option("--parallel", type=click.IntRange(0), default=0, metavar="N",
                     help="Run frames in N worker processes on this machine [default: this process, "
                          "reading ahead and writing behind].")(f)
    f = farm_options(f)
    f = click.option("--camera-matrix", metavar="M00,...,M33",
                     help="worldToCamera (16 numbers, row-vector Imath order) for a reference without it.")(f)
    f = click.option("--camera-fov", type=float, metavar="DEG",
                     help="Horizontal field of view for a reference without worldToNDC (a pinhole camera).")(f)
    f = click.option("--deep", is_flag=True,
                     help="Write a deep EXR: one point sample per card per covered pixel, for deep merges "
                          "(rgbaz comp render.exr cards.exr).")(f)
    f = click.option("--quality", type=click.Choice(QUALITIES), default="normal", show_default=True,
                     help="Texture samples per pixel: draft (fewest), normal, high (dense everywhere, slow).")(f)
    f = click.option("--texture-colorspace", type=click.Choice(COLORSPACES), default="auto", show_default=True,
                     help="Colour encoding of the textures: auto (8/16-bit integer files are sRGB unless their "
                          "header says linear; float files are linear unless it says sRGB), linear or srgb.")(f)
    f = click.option("--subframes", type=click.IntRange(1), metavar="N",
                     help="Write N sub-frames of one frame (--time T or --frames F) at the centres of N equal "
                          "slices of [T-0.5, T+0.5), numbered 1..N through the -o pattern, for "
                          "'rgbaz blur OUT.####.exr --frames 1-N'.")(f)
    f = click.option("--time", "time_", type=float, metavar="T",
                     help="Render at time T (in frames, fractional allowed: keyframes are interpolated).")(f)
    f = click.option("--frames", metavar="LIST",
                     help="Render a shot: one file per frame (1001-1100, 1-100x2, 1,5,9) through the -o "
                          "pattern (card.####.exr); --like may be a pattern too (a moving camera).")(f)
    f = click.option("--like", required=True, metavar="LAYER.exr", type=PATH,
                     help="Reference layer: the camera (worldToCamera, worldToNDC) and windows come from "
                          "its header.")(f)
    return f


@click.command(name="card", cls=Command)
@click.argument("image", required=False, metavar="IMAGE", type=PATH)
@click.option("--at", metavar="X,Y,Z", help="World position of the card's anchor (its centre, or its base).")
@click.option("--path", "path_file", metavar="FILE", type=PATH,
              help="Keyframed positions instead of --at: lines of frame,x,y,z (CSV) or JSON, "
                   "interpolated linearly, held before the first and after the last key.")
@click.option("--size", default="1", show_default=True, metavar="W[,H]",
              help="World size; H defaults to W times the image's aspect.")
@click.option("--anchor", type=click.Choice(ANCHORS + tuple(ANCHOR_ALIASES)), default="center", show_default=True,
              help="What --at places: the card's centre, or the middle of its bottom edge (trees).")
@click.option("--facing", type=click.Choice(FACINGS), default="camera", show_default=True,
              help="camera: towards the camera; cylindrical: turns about --up only (trees); view-plane: "
                   "parallel to the image; fixed: along --normal.")
@click.option("--normal", metavar="X,Y,Z", help="The front's direction for --facing fixed.")
@click.option("--up", default="0,1,0", show_default=True, metavar="X,Y,Z", help="World up axis.")
@click.option("--roll", type=float, default=0.0, show_default=True, metavar="DEG",
              help="Turn the card in its own plane, counter-clockwise as seen from the front, about --at.")
@click.option("--color", "--colour", "color", default="1,1,1", show_default=True, metavar="R,G,B",
              help="Multiply the texture's colour.")
@click.option("--opacity", type=float, default=1.0, show_default=True, help="Multiply alpha (and colour).")
@click.option("--loop", metavar="PATTERN", type=PATH,
              help="Sprite loop instead of IMAGE (fire.####.png): the frames that exist, in order, wrapping.")
@click.option("--loop-offset", type=int, default=0, show_default=True, metavar="K",
              help="Start the loop K sprites later.")
@card_options
@common()
@output_format
def command(image, at, path_file, size, anchor, facing, normal, up, roll, color, opacity, loop, loop_offset,
            like, time_, subframes, texture_colorspace, quality, deep, camera_fov, camera_matrix, run):
    """Make a layer of one textured card placed in the reference layer's world.

    The card is a quad of --size world units at --at, facing the camera (or
    turning about --up only, or parallel to the image, or fixed); its
    texture (EXR, PNG, TIFF; premultiplied and made linear on read) is
    filtered with mip levels and several samples per pixel, its edges
    anti-aliased by their exact coverage, its Z the closest depth of its
    plane in each pixel (as renderers write it), so 'rgbaz comp' joins it
    to rendered layers.  The data window is the card's footprint.

    \b
    Examples:
      rgbaz card tree.png --like render.exr --at 2,0,10 --size 3 --anchor bottom \\
          --facing cylindrical -o tree.exr
      rgbaz comp render.exr tree.exr -o comp.exr
      rgbaz card --loop 'fire.####.png' --like shot.####.exr --frames 1001-1100 \\
          --at 0,1,5 --size 2 -o fire.####.exr
      rgbaz card smoke.exr --like render.exr --path smoke.csv --time 12 --subframes 8 -o sub.####.exr
    """
    run.shot("card", image=image, at=at, path=path_file, size=size, anchor=anchor, facing=facing, normal=normal,
             up=up, roll=roll, color=color, opacity=opacity, loop=loop, loop_offset=loop_offset, like=like,
             time=time_, subframes=subframes, texture_colorspace=texture_colorspace, quality=quality, deep=deep,
             camera_fov=camera_fov, camera_matrix=camera_matrix)
