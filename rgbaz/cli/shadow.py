"""``rgbaz shadow CASTER... -o SHADOW.exr``: a drop-shadow layer (docs/design.md, "Drop shadows")."""
from __future__ import annotations

import click

from .options import Command, PATH, common, layer_input, metadata_options, output_format, renamed, shot_options
from .options import channel_options
from .progress import progress_for


@click.command(name="shadow", cls=Command)
@click.argument("casters", nargs=-1, required=True, metavar="CASTER...", type=PATH)
@click.option("--method", type=click.Choice(["project", "flatten", "blob"]), default="project",
              show_default=True,
              help="project: along the light onto the plane; flatten: straight down the plane normal "
                   "(exact for a light overhead); blob: an ellipse under each caster, softer with height.")
@click.option("--thickness", default="mirror", show_default=True, metavar="none|mirror|DEPTH",
              help="What the camera cannot see: none (visible surface only), mirror (back surface = "
                   "front mirrored about the silhouette; right for round objects) or a constant depth.")
@click.option("--light-view", metavar="LAYER.exr", type=PATH,
              help="Depth layer rendered from the light (its own worldToCamera/worldToNDC): the "
                   "classic shadow map; replaces the thickness model and makes the outline exact.")
@click.option("--light-dir", metavar="X,Y,Z",
              help="Directional light: the world-space direction the light travels (sun overhead: 0,-1,0).")
@click.option("--light-pos", metavar="X,Y,Z", help="Point light at this world-space position.")
@click.option("--plane", default="0,1,0,0", show_default=True, metavar="NX,NY,NZ,D",
              help="Ground plane in world space: points p with n.p + D = 0; n points up.")
@click.option("--camera-fov", type=float, metavar="DEG",
              help="Horizontal field of view for files without worldToNDC (a pinhole camera).")
@click.option("--camera-matrix", metavar="M00,...,M33",
              help="worldToCamera (16 numbers, row-vector Imath order) for files without it.")
@click.option("--opacity", type=float, default=0.7, show_default=True, help="Darkness of the full shadow.")
@click.option("--softness", type=float, metavar="S",
              help="Penumbra width per unit of height above the plane (0 = hard) [default: 0; blob 0.5].")
@click.option("--color", "--colour", "color", default="0,0,0", show_default=True, metavar="R,G,B",
              help="Shadow colour (premultiplied by its alpha): a tinted shadow.")
@click.option("--receiver", metavar="FILE", type=PATH,
              help="Only shadow pixels where this layer is visible and lies on the plane.")
@click.option("--receiver-tolerance", type=float, default=1e-3, show_default=True,
              help="Relative depth tolerance of 'lies on the plane', beyond the plane's depth range "
                   "inside the pixel.")
@click.option("--onto", metavar="GROUND.exr", type=PATH,
              help="Write the composite (casters over shadow over GROUND) instead of the shadow layer.")
@click.option("--subsamples", "samples", type=click.IntRange(1, 32), metavar="K",
              help="K x K sub-samples per pixel [default: 4; 8 with softness] (blur's --samples are times).")
@renamed("--samples", "--subsamples", "samples", type=click.IntRange(1, 32), metavar="K")
@common()
@metadata_options
@layer_input(z_filter=True)
@channel_options
@output_format
@shot_options
def command(casters, method, thickness, light_view, light_dir, light_pos, plane, camera_fov, camera_matrix,
            opacity, softness, color, receiver, receiver_tolerance, onto, samples, run):
    """Make a drop-shadow layer: black, alpha = darkness, Z = the receiver's depth.

    The camera comes from the casters' worldToCamera / worldToNDC header
    attributes, caster positions from their Z.  Each ground pixel is
    sampled K x K times; from each sub-sample a ray is marched towards the
    light through the casters' depth intervals (gather: fractional coverage,
    no holes).  Composite it with the ordinary operators.

    \b
    Examples:
      rgbaz shadow caster.exr --light-dir -0.3,-1,-0.6 -o shadow.exr
      rgbaz over caster.exr shadow.exr ground.exr -o comp.exr
      rgbaz shadow caster.exr --light-view light.exr --receiver ground.exr -o shadow.exr
      rgbaz shadow a.exr b.exr --method blob --softness 0.8 --onto ground.exr -o comp.exr
      rgbaz shadow caster.exr --light-pos 0,5,0 --thickness 0.5 --softness 0.2 -o shadow.exr
      rgbaz shadow caster.####.exr --light-dir 0,-1,0 --onto ground.exr -o comp.####.exr
    """
    progress = progress_for(run, "shadow", "rows")
    try:
        run.shot("shadow", casters, method=method, thickness=thickness, plane=plane, light_dir=light_dir,
                 light_pos=light_pos, opacity=opacity, softness=softness, color=color, samples=samples,
                 receiver_tolerance=receiver_tolerance, z_filter=run.z_filter, camera_fov=camera_fov,
                 camera_matrix=camera_matrix, light_view=light_view, receiver=receiver, onto=onto,
                 progress=progress)
    finally:
        if progress is not None:
            progress.close()
