"""``rgbaz cards LIST.json -o OUT.exr --like LAYER.exr``: many cards in one layer (seed section A.5)."""
from __future__ import annotations

import click

from .card import card_options
from .options import common, output_format


@click.command(name="cards")
@click.argument("card_list", metavar="LIST.json")
@card_options
@common()
@output_format
def command(card_list, like, frames, time_, subframes, texture_colorspace, quality, deep, camera_fov,
            camera_matrix, skip_existing, json_log, run):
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
    from rgbaz.ops.cards import Quality, card_jobs, read_card_list

    specs = read_card_list(card_list)
    if texture_colorspace != "auto":
        for s in specs:
            if s.colorspace == "auto":
                s.colorspace = texture_colorspace
    jobs, make = card_jobs(
        specs, like, run.output, frames=frames, time=time_, subframes=subframes, deep=deep,
        quality=Quality.named(quality), camera_fov=camera_fov,
        camera_matrix=_matrix(camera_matrix), write_options=dict(run.write_options(), command_line=run.command_line),
        warn=run.warn)
    run.log(f"cards: {len(specs)} card{'s' if len(specs) != 1 else ''}, {len(jobs)} "
            f"file{'s' if len(jobs) != 1 else ''} to write")
    run.made("cards", jobs, make, skip_existing=skip_existing, json_log=json_log)


def _matrix(text):
    if not text:
        return None
    from rgbaz.camera import parse_floats
    return tuple(parse_floats(text, 16, "--camera-matrix"))
