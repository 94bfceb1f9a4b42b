"""``rgbaz blur``: motion blur from sub-frames (accumulation) or from motion-vector channels."""
from __future__ import annotations

import json

import click

from rgbaz.ops.blur import OFFSETS, SHAPES, STATIC_OPS

from .options import common, layer_input, metadata_options, output_format


@click.command(name="blur")
@click.argument("inputs", nargs=-1, required=True, metavar="SUBFRAME...")
@click.option("--frames", metavar="LIST",
              help="Frame numbers for patterned inputs (sub.####.exr, sub.%04d.exr): 1-64, 1-64x2, 1,3,5.")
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
@click.option("--static", metavar="FILE", help="A layer rendered once (e.g. the background), composited "
                                                "with the moving layers without being in every sub-frame.")
@click.option("--static-op", type=click.Choice(STATIC_OPS), default="auto", show_default=True,
              help="over: static behind the moving layers (exact: composited once after accumulation); "
                   "under: static in front; zmin: per sub-frame by depth, nearer over farther; "
                   "auto: zmin when every input has Z, else over.")
@click.option("--vectors", metavar="NAME",
              help="Vector blur: smear the one input along channels NAME.u / NAME.v (pixels per frame, "
                   "v down the rows).")
@click.option("--samples", type=click.IntRange(1), default=16, show_default=True,
              help="Vector blur: time samples across the shutter.")
@click.option("--vector-scale", type=float, default=1.0, show_default=True,
              help="Vector blur: multiply the vectors (e.g. 2 for vectors stored per half frame).")
@click.option("--vector-y-up", is_flag=True, help="Vector blur: v points up the image (negate it).")
@click.option("--no-fill", is_flag=True,
              help="Vector blur: leave pixels uncovered by moving objects empty instead of filling them "
                   "from the farther neighbours along the motion.")
@click.option("--no-strobe-check", is_flag=True, help="Skip the strobing analysis of the sub-frames.")
@click.option("--json", "as_json", is_flag=True, help="Print the strobing analysis as JSON on stdout.")
@click.option("--report", metavar="FILE", help="Write the strobing analysis as JSON to FILE.")
@common()
@metadata_options
@layer_input
@output_format
def command(inputs, frames, shape, shutter_angle, shutter_offset, open_, close_, times, static, static_op,
            vectors, samples, vector_scale, vector_y_up, no_fill, no_strobe_check, as_json, report, run):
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

    \b
    Examples:
      rgbaz blur sub.####.exr --frames 1-64 --static bg.exr -o blurred.exr
      rgbaz blur sub.*.exr --shutter-angle 180 --shutter tent -o blurred.exr
      rgbaz blur sub.%04d.exr --frames 1-8 --json -o out.exr > strobe.json
      rgbaz blur --vectors motion frame.exr --samples 32 -o blurred.exr
      rgbaz blur --vectors forward.left render.exr:left -o blurred.exr
    """
    from rgbaz.errors import UsageError
    from rgbaz.io.exr import write_layer
    from rgbaz.ops.blur import blur_subframes, blur_vectors, make_shutter, parse_times
    from rgbaz.sequence import expand_inputs

    if as_json and run.output == "-":
        raise UsageError("--json prints to stdout, which -o - already uses: give --report FILE instead")
    specs = expand_inputs(inputs, frames)
    shutter = make_shutter(shape, angle=shutter_angle, offset=shutter_offset, open=open_, close=close_)
    if vectors:
        if len(specs) != 1:
            raise UsageError(f"--vectors blurs one frame; got {len(specs)} inputs")
        if times:
            raise UsageError("--times is for sub-frame accumulation, not --vectors")
        result = blur_vectors(specs[0], vectors, shutter=shutter, samples=samples, vector_scale=vector_scale,
                              y_up=vector_y_up, static=static, static_op=static_op,
                              read_options=run.read_options(), fill_holes=not no_fill)
    else:
        t = parse_times(times, len(specs)) if times else None
        bar = None
        progress = None
        if run.progress() and len(specs) > 1:
            bar = click.progressbar(length=len(specs), label="rgbaz blur", file=click.get_text_stream("stderr"))
            bar.__enter__()

            def progress(done, total):
                bar.length = total
                bar.update(1)
        try:
            result = blur_subframes(specs, shutter=shutter, times=t, static=static, static_op=static_op,
                                    read_options=run.read_options(), analyse=not no_strobe_check,
                                    progress=progress)
        finally:
            if bar is not None:
                bar.__exit__(None, None, None)
    for w in result.warnings:
        run.warn(w)
    for n in result.notes:
        if not run.quiet:
            click.echo(f"rgbaz: {n}", err=True)
    for n in result.details:
        run.log(n)
    info = result.info
    run.log(f"{info['mode']}: window {info['window']}, shutter [{info['shutter']['open']:g}, "
            f"{info['shutter']['close']:g}] {info['shutter']['shape']}"
            + (f", static-op {info['static_op']}" if info.get("static_op") else ""), 2)
    write_layer(result.layer, run.output, **run.write_options(specs))
    if as_json or report:
        doc = json.dumps(dict(analysis=result.analysis, info=info), indent=2, allow_nan=False)
        if report:
            from rgbaz.io.exr import AtomicTarget
            target = AtomicTarget(report)
            with open(target.tmp, "w") as fh:
                fh.write(doc + "\n")
            target.commit()
        if as_json:
            click.echo(doc)
