"""``rgbaz bench [--layers DIR] [--repeat N] [--out DIR]``: speed against error of every method."""
from __future__ import annotations

import shlex
import sys

import click

from .options import Command, PATH, common


@click.command(name="bench", cls=Command)
@click.option("--layers", metavar="DIR", type=PATH,
              help="Scene folders with scene.json, layers and truth.exr (or one such folder) "
                   "[default: ./sample_layers, else the sample_layers/ of the source checkout rgbaz "
                   "runs from; an installed rgbaz needs --layers].")
@click.option("--repeat", type=click.IntRange(1), default=5, show_default=True,
              help="Timed runs of each method (after one warm-up run); the median is reported.")
@click.option("--out", metavar="DIR", type=PATH,
              help="Write bench.json, bench.csv, bench.md and bench.png (with matplotlib) here.")
@click.option("--baseline", metavar="METHOD",
              help="Take ratios against this method where a scene has it (e.g. 'comp auto') "
                   "[default: zmin / over (input order) / accumulate 64 / shadow mirror].")
@common(output=False)
def command(layers, repeat, out, baseline, run):
    """Time every method on scenes with ground truth and measure its error against the truth.

    Prints a table: method, median time (min-max), RMSE against truth.exr
    overall and on the confused / moving pixels, max error, and the ratios
    of time and RMSE to the family's baseline.  Progress goes to stderr.
    Whole-process timings next to oiiotool and the deep sample images are
    in the source tree's benchmarks (benchmarks/speed_error.py).

    \b
    Examples:
      rgbaz bench
      rgbaz bench --repeat 3 --out bench-out
      rgbaz bench --layers sample_layers/crossing_planes --repeat 1
    """
    from rgbaz.apps.bench import run_bench, summary_table

    def progress(msg):
        if not run.quiet:
            click.echo(f"rgbaz bench: {msg}", err=True)

    result = run_bench(layers, repeat=repeat, baseline=baseline, out=out, progress=progress,
                       command="rgbaz " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    click.echo(summary_table(result))
    for note in result["notes"]:
        click.echo(f"note: {note}")
    for path in result.get("files", []):
        progress(f"wrote {path}")
