"""``rgbaz comp IN... -o OUT [--method ...]``: Duff's comp with corner-depth coverage."""
from __future__ import annotations

import click

from .options import (
    Command, PATH, attachments, common, layer_input, metadata_options, output_format, shot_options,
    channel_options,
)


@click.command(name="comp", cls=Command)
@click.argument("inputs", nargs=-1, required=True, metavar="IN...", type=PATH)
@click.option("--method", default="auto", show_default=True, metavar="auto|analytic|subsample:K",
              help="auto: coverage only where layers overlap in depth inside a pixel, over in depth order "
                   "elsewhere; analytic: the 16-case corner kernel on every pixel; subsample:K: K x K "
                   "depth samples per pixel (any number of layers; the accuracy reference). auto and "
                   "analytic sample pixels where three or more layers overlap (auto:K / analytic:K, "
                   "default K = 4).")
@click.option("--debug-coverage", metavar="FILE", type=PATH,
              help="Also write where coverage was computed: R = beta (share of the pixel where IN[0] is in "
                   "front), G = confused, B = examined, A = 1.")
@attachments
@layer_input(z_filter=True)
@channel_options
@output_format
@metadata_options
@shot_options
@common()
def command(inputs, method, debug_coverage, mattes, offsets, run):
    """Depth-composite layers that may cross inside pixels (Duff 1985, c = beta (f over b) +
    (1 - beta) (b over f)). Deep inputs are deep-merged and flattened.

    \b
    Examples:
      rgbaz comp a.exr b.exr -o out.exr
      rgbaz comp a.exr b.exr c.exr --method subsample:8 -o ref.exr
      rgbaz comp a.exr b.exr --z-filter center --debug-coverage cov.exr -o out.exr
      rgbaz comp a.####.exr b.####.exr --frames 1001-1010 --skip-existing -o out.####.exr
    """
    from rgbaz.core.errors import UsageError
    from rgbaz.io.atomic import resolve_output, same_output
    from rgbaz.io.clash import check_folder
    from rgbaz.shot import ShotRequest

    if debug_coverage:
        if same_output(debug_coverage, run.output):
            raise UsageError(f"--debug-coverage {debug_coverage} and -o {run.output} name the same file: "
                             "one would overwrite the other")
        check_folder(debug_coverage, "--debug-coverage")  # exit 2 before any work, as -o's
        resolve_output(debug_coverage, run.no_clobber)
    run.shot(ShotRequest("comp", list(inputs), run.output,
                         files=dict(mattes=list(mattes)), side_outputs=dict(debug_coverage=debug_coverage),
                         options=dict(offsets=list(offsets), method=method, z_filter=run.z_filter,
                                      read_options=run.read_options(), write_options=run.write_options(),
                                      metadata=run.metadata_options(len(inputs)))))
