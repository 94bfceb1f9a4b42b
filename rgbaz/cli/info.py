"""``rgbaz info FILE...``: describe EXR files (parts, channels, windows, Z, alpha and deep statistics)."""
from __future__ import annotations

import json
import traceback

import click

from .options import Command, PATH, common, shot_options


@click.command(name="info", cls=Command)
@click.argument("files", nargs=-1, required=True, metavar="FILE...", type=PATH)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON document for all files.")
@click.option("--header-only", is_flag=True, help="Read headers only: no value or deep sample statistics.")
@click.option("--all-channels", is_flag=True,
              help="Value statistics for every channel, not only depth (Z, ZBack) and alpha.")
@click.option("--full-stats", is_flag=True,
              help="Statistics from every row of large parts too (by default a part above 16.7 million "
                   "pixels is summarised from evenly spaced rows, and the output says so).")
@shot_options(listing=True)
@common(output=False)
def command(files, as_json, header_only, all_channels, full_stats, run):
    """Describe EXR files: parts, channels and their types, data and display
    windows, compression, camera attributes, the range of Z and alpha (finite
    min/max, NaN and inf counts) and, for deep parts, samples per pixel.

    FILE may be '-' (standard input) or a frame pattern (every frame on
    disk, or --frames; a frame missing from the range is an error line).
    A file that cannot be read gives one error line and exit status 2; the
    other files are still described.

    \b
    Examples:
      rgbaz info render.exr
      rgbaz info --json layers/*.exr > layers.json
      cat render.exr | rgbaz info -
      rgbaz info --header-only render.####.exr --frames 1001-1100
    """
    from rgbaz.core.errors import RgbazError
    from rgbaz.core.errors import describe as describe_error
    from rgbaz.apps.info import STATS_PIXELS, describe, format_text, listing

    results, worst = [], 0
    names = []
    for path, problem in listing(list(files), run.frames):
        if problem is None:
            names.append(path)
            continue
        if run.missing == "skip":
            run.log(f"{path}: {problem} (--missing skip)")
            continue
        click.echo(f"rgbaz: error: {path}: {problem}", err=True)
        worst = 2
        results.append({"file": path, "error": problem})
    for path in names:
        try:
            desc = describe(path, stats=not header_only, all_channels=all_channels,
                            stats_pixels=None if full_stats else STATS_PIXELS)
        except RgbazError as e:
            if run.debug:
                traceback.print_exc()
            message, code = describe_error(e)
            click.echo(f"rgbaz: error: {message}", err=True)
            worst = max(worst, code)
            results.append({"file": path, "error": e.message})
            continue
        results.append(desc)
        if not as_json:
            click.echo(format_text(desc))
    if as_json:
        click.echo(json.dumps({"files": results}, indent=2, allow_nan=False))
    if worst:
        raise click.exceptions.Exit(worst)
