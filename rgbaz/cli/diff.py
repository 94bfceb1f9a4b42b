"""``rgbaz diff A B``: per-channel RMSE, max abs error, PSNR and differing pixels of two flat images."""
from __future__ import annotations

import click

from .options import common, layer_input, shot_options


@click.command(name="diff")
@click.argument("a", metavar="A")
@click.argument("b", metavar="B")
@click.option("--channels", metavar="LIST",
              help="Comma-separated channels to compare (default R,G,B,A and Z/ZBack when both have them); "
                   "other names are read as they are, e.g. R,G,B,A or Z or forward.u.")
@click.option("--mask", metavar="FILE", help="Compare only the pixels where this image's alpha > 0.5.")
@click.option("--mask-channel", default="A", show_default=True, metavar="NAME",
              help="The channel of --mask that selects pixels.")
@click.option("--fail", "fail", type=float, metavar="RMSE",
              help="Exit 1 when any channel's RMSE exceeds RMSE or a pixel is finite in one image only.")
@click.option("--tolerance", type=float, default=0.0, show_default=True,
              help="A pixel differs when |a - b| > this.")
@click.option("--peak", type=float, default=1.0, show_default=True, help="Peak value for PSNR.")
@click.option("--json", "as_json", is_flag=True,
              help="Print the result as one JSON document (a shot: one JSON object per line and frame).")
@layer_input
@shot_options
@common(output=False)
def command(a, b, channels, mask, mask_channel, fail, tolerance, peak, as_json, run):
    """Compare two images (flat, or deep) over the union of their data windows.

    Pixels outside a data window are empty (rgba 0, Z = +inf); Z of a pixel
    empty in both images is equal, empty in one only is a non-finite mismatch
    (an infinite error, reported apart from RMSE).  NaN = NaN and inf = inf
    count as equal.  Deep images are compared sample by sample, samples
    matched in depth order (docs/deep.md), plus their flattened images.

    \b
    Examples:
      rgbaz diff out.exr truth.exr
      rgbaz diff out.exr truth.exr --channels R,G,B,A --fail 0.01
      rgbaz diff out.exr truth.exr --mask edges.exr --json
      rgbaz diff out.####.exr truth.####.exr --fail 0.01 --json-log diff.jsonl
    """
    from rgbaz.ops.metrics import check_threshold
    from rgbaz.shot import ShotRequest

    if fail is not None:
        check_threshold(fail)  # before the images are read
    run.shot(ShotRequest("diff", [a, b], None, files=dict(mask=mask),
                         options=dict(channels=channels.split(",") if channels is not None else None,
                                      mask_channel=mask_channel, tolerance=tolerance, peak=peak, fail=fail,
                                      as_json=as_json, read_options=run.read_options())))
