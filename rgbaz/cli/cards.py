"""``rgbaz cards LIST.json -o OUT.exr --like LAYER.exr``: many cards in one layer (docs/cards.md)."""
from __future__ import annotations

import click

from .card import card_options
from .options import Command, PATH, common, output_format


@click.command(name="cards", cls=Command)
@click.argument("card_list", metavar="LIST.json", type=PATH)
@card_options
@common()
@output_format
def command(card_list, like, time_, subframes, texture_colorspace, quality, deep, camera_fov, camera_matrix, run):
    """Render a list of cards (a forest, a cloud bank, a parallax set) into one layer.

    LIST.json is a list of cards, or {"defaults": {...}, "cards": [...]};
    each card is an object with the options of 'rgbaz card': image or loop,
    at or path (a file, or inline [[frame, x, y, z], ...]), size, anchor,
    facing, normal, up, roll, color, opacity, loop_offset, colorspace, name.
    File names are relative to the list.  The flat output composites the
    cards per pixel in depth order (exact where they do not intersect);
    --deep keeps one sample per card per pixel, so intersecting cards and
    rendered deep layers merge correctly.

    \b
    Examples:
      rgbaz cards forest.json --like render.exr -o forest.exr
      rgbaz cards forest.json --like render.exr --deep -o forest_deep.exr
      rgbaz comp render_deep.exr forest_deep.exr -o comp.exr
      rgbaz cards clouds.json --like shot.####.exr --frames 1-240 -o clouds.####.exr
    """
    run.shot("cards", card_list=card_list, like=like, time=time_, subframes=subframes,
             texture_colorspace=texture_colorspace, quality=quality, deep=deep, camera_fov=camera_fov,
             camera_matrix=camera_matrix)
