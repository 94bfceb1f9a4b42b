"""``rgbaz diff A B``: per-channel RMSE, max abs error, PSNR and differing pixels of two flat images."""
from __future__ import annotations

import math

import click

from .options import Command, PATH, common, layer_input, shot_options


@click.command(name="diff", cls=Command)
@click.argument("a", metavar="A", type=PATH)
@click.argument("b", metavar="B", type=PATH)
@click.option("--channels", metavar="LIST",
              help="Comma-separated channels to compare (default R,G,B,A and Z/ZBack when both have them); "
                   "other names are read as they are, e.g. R,G,B,A or Z or forward.u.")
@click.option("--mask", metavar="FILE", type=PATH, help="Compare only the pixels where this image's alpha > 0.5.")
@click.option("--mask-channel", default="A", show_default=True, metavar="NAME",
              help="The channel of --mask that selects pixels.")
@click.option("--fail", type=float, default=1e-6, show_default=True, metavar="DIFF",
              help="A pixel fails when any channel differs by more than DIFF (idiff's -fail); FAILURE, exit 1, "
                   "when more than --fail-percent of the pixels fail.")
@click.option("--fail-percent", type=float, default=0.0, show_default=True, metavar="PERCENT",
              help="Percentage of the pixels allowed over --fail (idiff's -failpercent).")
@click.option("--hard-fail", type=float, default=math.inf, show_default=True, metavar="DIFF",
              help="FAILURE when any one difference exceeds DIFF, whatever --fail-percent allows.")
@click.option("--warn", type=float, default=1e-6, show_default=True, metavar="DIFF",
              help="As --fail, for a WARNING (exit 0, a warning line on stderr).")
@click.option("--warn-percent", type=float, default=0.0, show_default=True, metavar="PERCENT",
              help="Percentage of the pixels allowed over --warn.")
@click.option("--hard-warn", type=float, default=math.inf, show_default=True, metavar="DIFF",
              help="WARNING when any one difference exceeds DIFF.")
@click.option("--fail-rmse", type=float, metavar="RMSE",
              help="Also FAILURE when any channel's RMSE exceeds RMSE or a pixel is finite in one image only.")
@click.option("--tolerance", type=float, default=0.0, show_default=True,
              help="A pixel differs when |a - b| > this.")
@click.option("--peak", type=float, default=1.0, show_default=True, help="Peak value for PSNR.")
@click.option("--json", "as_json", is_flag=True,
              help="Print the result as one JSON document (a shot: one JSON object per line and frame).")
@layer_input
@shot_options(writes=False, black=False)
@common(output=False)
def command(a, b, channels, mask, mask_channel, fail, fail_percent, hard_fail, warn, warn_percent, hard_warn,
            fail_rmse, tolerance, peak, as_json, run):
    """Compare two images (flat, or deep) over the union of their data windows.

    Pixels outside a data window are empty (rgba 0, Z = +inf); Z of a pixel
    empty in both images is equal, empty in one only is a non-finite mismatch
    (an infinite error, reported apart from RMSE).  NaN = NaN and inf = inf
    count as equal.  Deep images are compared sample by sample, samples
    matched in depth order (docs/deep.md), plus their flattened images.

    The last line says PASS, WARNING or FAILURE, as idiff does (by default
    any difference over 1e-6 fails).  Exit status: 0 PASS or WARNING, 1
    FAILURE, 2 bad usage or an input that cannot be compared; a shot of
    frames exits with its worst frame's status.

    \b
    Examples:
      rgbaz diff out.exr truth.exr
      rgbaz diff out.exr truth.exr --channels R,G,B,A --fail 0.01 --fail-percent 0.1
      rgbaz diff out.exr truth.exr --fail inf --fail-rmse 0.01
      rgbaz diff out.exr truth.exr --mask edges.exr --json
      rgbaz diff out.####.exr truth.####.exr --fail 0.01 --json-log diff.jsonl
    """
    run.shot("diff", [a, b], channels=channels, mask=mask, mask_channel=mask_channel, tolerance=tolerance,
             peak=peak, fail=fail, warn=warn, fail_percent=fail_percent, warn_percent=warn_percent,
             hard_fail=hard_fail, hard_warn=hard_warn, fail_rmse=fail_rmse, as_json=as_json)
