"""``rgbaz blur``: motion blur from sub-frames (accumulation) or from motion-vector channels."""
from __future__ import annotations

import click

from rgbaz.core.formats import OFFSETS, SHAPES, STATIC_OPS, VECTOR_DIRECTIONS

from .options import Command, PATH, common, layer_input, metadata_options, output_format, shot_options
from .options import channel_options
from .progress import progress_for


@click.command(name="blur", cls=Command)
@click.argument("inputs", nargs=-1, required=True, metavar="SUBFRAME...", type=PATH)
@click.option("--subframes", metavar="LIST|N",
              help="With -o a frame pattern (a shot of blurred frames): the sub-frames of each output frame. "
                   "Inputs with two tokens (sub.####.@@.exr: frame, sub-frame index): the indices, e.g. 1-8 "
                   "[default: those on disk]. Inputs with one token: N, sub-frames of frame F numbered "
                   "F*N ... F*N+N-1 (rendered at N times the frame rate).")
@click.option("--shutter", "shape", type=click.Choice(SHAPES), default="box", show_default=True,
              help="Shutter weight over the open interval (tent and gaussian peak at its centre; "
                   "gaussian sigma = 1/6 of the interval).")
@click.option("--shutter-angle", type=float, metavar="DEG",
              help="Open for DEG/360 of a frame [default: 360].")
@click.option("--shutter-offset", type=click.Choice(OFFSETS), default="centre", show_default=True,
              help="Where the open interval sits relative to the frame time (Nuke's shutter offset).")
@click.option("--open", "open_", type=float, metavar="T", help="Shutter open time in frames (with --close).")
@click.option("--close", "close_", type=float, metavar="T", help="Shutter close time in frames (with --open).")
@click.option("--times", metavar="LIST",
              help="Sub-frame times in frames: t1,t2,... or START:END (centres of N equal slices). "
                   "Default: centres of N equal slices of the shutter; sub-frames outside it are not read.")
@click.option("--static", metavar="FILE", type=PATH, help="A layer rendered once (e.g. the background), composited "
                                                "with the moving layers without being in every sub-frame.")
@click.option("--static-op", type=click.Choice(STATIC_OPS), default="auto", show_default=True,
              help="over: static behind the moving layers (exact: composited once after accumulation); "
                   "under: static in front; zmin: per sub-frame by depth, nearer over farther; "
                   "auto: zmin when every input has Z, else over.")
@click.option("--vectors", metavar="NAME",
              help="Vector blur: smear the one input along channels NAME.u / NAME.v (pixels per frame, "
                   "v down the rows unless --vector-y-up, forward unless --vector-direction backward).")
@click.option("--samples", type=click.IntRange(1), default=16, show_default=True,
              help="Vector blur: time samples across the shutter.")
@click.option("--vector-scale", type=float, default=1.0, show_default=True,
              help="Vector blur: multiply the vectors (e.g. 2 for vectors stored per half frame).")
@click.option("--vector-y-up", is_flag=True,
              help="Vector blur: v points up the image (negate it); Nuke's and most renderers' vectors do.")
@click.option("--vector-direction", type=click.Choice(VECTOR_DIRECTIONS), default="forward", show_default=True,
              help="Vector blur: forward vectors point to where the pixel is a frame later, backward ones "
                   "to where it was a frame earlier (Nuke's forward/backward layers).")
@click.option("--no-fill", is_flag=True,
              help="Vector blur: leave pixels uncovered by moving objects empty instead of filling them "
                   "with the background the object leaves behind (--static fills them when given).")
@click.option("--no-strobe-check", is_flag=True, help="Skip the strobing analysis of the sub-frames.")
@click.option("--json", "as_json", is_flag=True, help="Print the strobing analysis as JSON on stdout.")
@click.option("--report", metavar="FILE", type=PATH, help="Write the strobing analysis as JSON to FILE.")
@common()
@metadata_options
@layer_input
@channel_options
@output_format
@shot_options(black=False)
def command(inputs, subframes, shape, shutter_angle, shutter_offset, open_, close_, times, static, static_op,
            vectors, samples, vector_scale, vector_y_up, vector_direction, no_fill, no_strobe_check, as_json,
            report, run):
    """Motion-blur one frame from its sub-frame renders, or from motion vectors.

    Accumulation: the sub-frames (given in time order) are weighted by the
    shutter and summed in premultiplied colour (float64), one sub-frame in
    memory at a time; with the default 360-degree box shutter the result is
    the mean of the inputs.  The output covers the union of the data
    windows.  Output Z is the nearest Z over the sub-frames (and the static
    layer).  A NaN colour is left out at its pixel and reported.  Sub-frames
    that jump further than a moving object's own length give a 'strobing'
    warning with the number of sub-frames the motion needs; when fewer would
    do, a note says how many.

    Vector blur (--vectors NAME): each pixel of the one input is scattered
    along its vector at --samples times over the shutter (default: the whole
    frame interval centred on the frame, -0.5..+0.5 of the vector) and
    composited by Z, so near fast objects smear over the far background.

    Shots: with -o a plain file, --frames lists the sub-frames of the one
    output frame (default: the sub-frames on disk).  With -o a frame
    pattern, --frames lists the output frames, and each frame's
    sub-frames are named by a second token (sub.####.@@.exr, frame then
    sub-frame index) or by --subframes N (sub-frame numbers F*N ...
    F*N+N-1 for frame F).

    \b
    Examples:
      rgbaz blur sub.####.exr --frames 1-64 --static bg.exr -o blurred.exr
      rgbaz blur sub.*.exr --shutter-angle 180 --shutter tent -o blurred.exr
      rgbaz blur sub.%04d.exr --frames 1-8 --json -o out.exr > strobe.json
      rgbaz blur sub.####.@@.exr --subframes 1-8 --frames 1001-1100 -o blurred.####.exr
      rgbaz blur sub.####.exr --subframes 8 --frames 1001-1100 --static bg.exr -o blurred.####.exr
      rgbaz blur --vectors motion frame.exr --samples 32 -o blurred.exr
      rgbaz blur --vectors forward.left render.exr:left -o blurred.exr
    """
    progress = progress_for(run, "blur", "time samples" if vectors else "sub-frames")
    try:
        run.shot("blur", inputs, subframes=subframes, times=times, shape=shape, shutter_angle=shutter_angle,
                 shutter_offset=shutter_offset, open=open_, close=close_, static=static, static_op=static_op,
                 vectors=vectors, samples=samples, vector_scale=vector_scale, vector_y_up=vector_y_up,
                 vector_direction=vector_direction, fill=not no_fill, strobe_check=not no_strobe_check,
                 as_json=as_json, report=report, progress=progress)
    finally:
        if progress is not None:
            progress.close()
