"""Drop-shadow passes (docs/design.md, "Drop shadows"): a shadow is itself a layer.

The pass is black (rgb 0, or ``color * alpha`` when tinted), its alpha is the
shadow's darkness and its Z the receiver's depth, so it composites with the
ordinary operators: ``rgbaz over caster.exr shadow.exr ground.exr``.  Only
the casters named cast shadows and only onto the ground plane (and, with a
receiver layer, only where that layer lies on the plane).

Geometry comes from the files: the camera from ``worldToCamera`` /
``worldToNDC`` (:mod:`rgbaz.core.camera`), the casters' positions from their Z, a
world-space plane ``n.p + D = 0`` and a light (the direction light travels,
or a point).

What the camera cannot see: a flat layer holds only the caster's
camera-facing surface, but a shadow's outline comes from its *light*-facing
outline.  Each caster pixel is therefore an interval ``[zf, zb]`` of camera
depth, given by a thickness model:

* ``none``: the visible surface only (``zb = zf +`` the surface's own depth
  extent inside the pixel); too small when the light is far from the view
  direction;
* ``mirror`` (default): the hidden back surface is the front mirrored about
  the depth of the caster's silhouette, ``zb = 2 z_sil - zf``.  ``z_sil`` is
  interpolated per pixel between the two ends of its row run and of its
  column run, each end extrapolated to the outline with the ``sqrt``
  profile of a round edge; right for round objects, too thin for boxes;
* a number ``DEPTH``: a constant extent, ``zb = zf + DEPTH``;
* ``light_view``: a depth layer rendered from the light (the classic shadow
  map, Williams 1978) replaces the casters as occluder: everything between
  its surface and the plane is in shadow, which makes the outline exact.

Methods: ``project`` gathers along the light (perspective for a point light,
parallel for a directional one), ``flatten`` gathers straight up the plane
normal (the caster squashed flat onto the plane, the exact silhouette for a
light overhead), ``blob`` puts an ellipse under each connected caster
region, sized from its footprint and softened with its height.

Z filter: with the default ``closest`` filter a caster pixel's Z is its
nearest depth, so its front is Z and its surface spans ``[Z, Z + span]``
(``span`` = the local depth change across one pixel); with ``center`` it
spans ``Z -+ span / 2``.  The shadow's own Z follows the same rule: the
nearest plane depth inside the pixel, or the centre's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from collections.abc import Callable

import numpy as np

from ..core.camera import (Camera, normalize_plane, unit_vector, plane_to_camera,
                      world_to_camera_dirs, world_to_camera_points)
from ..core.errors import InputError, UsageError
from ..kernels.aot import kernels
from ..core.limits import check_union
from ..core.model import Layer, Window, union_window
from .align import pad_layer, require_z

METHODS = ("project", "flatten", "blob")
THICKNESS_MODELS = ("none", "mirror")
#: default softness of blob shadows (penumbra width per unit of height); project/flatten default to 0
BLOB_SOFTNESS = 0.5


@dataclass
class Light:
    """A light in world space: ``directional`` (``vector`` = unit direction of travel) or ``point``."""

    kind: str
    vector: np.ndarray

    def height_side(self, plane: np.ndarray) -> float:
        """Positive when the light shines onto the plane's normal side (above it)."""
        if self.kind == "directional":
            return float(-(plane[:3] @ self.vector))
        return float(plane[:3] @ self.vector + plane[3])


@dataclass
class ShadowOptions:
    """Everything the shadow pass needs besides the layers; mirrors ``rgbaz shadow``'s flags."""

    method: str = "project"
    thickness: str | float = "mirror"
    plane: tuple = (0.0, 1.0, 0.0, 0.0)
    light_dir: tuple | None = None
    light_pos: tuple | None = None
    opacity: float = 0.7
    softness: float | None = None
    color: tuple = (0.0, 0.0, 0.0)
    samples: int | None = None
    receiver_tolerance: float = 1e-3
    z_filter: str = "closest"
    camera_fov: float | None = None
    camera_matrix: tuple | None = None
    step: float = 0.5

    def validate(self) -> None:
        if self.method not in METHODS:
            raise UsageError(f"unknown --method '{self.method}' (choose from {', '.join(METHODS)})")
        if isinstance(self.thickness, str) and self.thickness not in THICKNESS_MODELS:
            raise UsageError(f"--thickness must be none, mirror or a depth, got '{self.thickness}'")
        if not isinstance(self.thickness, str) and not (self.thickness >= 0 and math.isfinite(self.thickness)):
            raise UsageError(f"--thickness depth must be >= 0, got {self.thickness}")
        if self.light_dir is not None and self.light_pos is not None:
            raise UsageError("give --light-dir or --light-pos, not both")
        if not (0.0 <= self.opacity <= 1.0):
            raise UsageError(f"--opacity must be between 0 and 1, got {self.opacity}")
        if self.softness is not None and not (self.softness >= 0 and math.isfinite(self.softness)):
            raise UsageError(f"--softness must be >= 0, got {self.softness}")
        if self.samples is not None and not (1 <= self.samples <= 32):
            raise UsageError(f"--subsamples must be between 1 and 32, got {self.samples}")
        if not (self.receiver_tolerance >= 0):
            raise UsageError("--receiver-tolerance must be >= 0")
        if self.z_filter not in ("closest", "center"):
            raise UsageError(f"unknown z filter '{self.z_filter}'")
        if len(self.color) != 3 or not all(math.isfinite(c) for c in self.color):
            raise UsageError("--color wants R,G,B")

    def effective_softness(self) -> float:
        if self.softness is not None:
            return float(self.softness)
        return BLOB_SOFTNESS if self.method == "blob" else 0.0


# --------------------------------------------------------------------------- sampling

def subpixel_grid(k: int) -> np.ndarray:
    """``k x k`` sub-sample offsets inside a pixel, centred in their strata: (k*k, 2) in [0, 1)."""
    g = (np.arange(k) + 0.5) / k
    xs, ys = np.meshgrid(g, g)
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


def light_offsets(k: int, softness: float) -> np.ndarray:
    """Offsets on a disc of radius ``softness / 2`` (Shirley-Chiu concentric map of a k x k grid).

    They are paired with the pixel sub-samples through a fixed stride
    permutation, so neighbouring sub-samples see far-apart parts of the light.
    """
    n = k * k
    if softness <= 0:
        return np.zeros((n, 2))
    g = subpixel_grid(k) * 2.0 - 1.0
    a, b = g[:, 0], g[:, 1]
    r = np.where(np.abs(a) > np.abs(b), a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(np.abs(a) > np.abs(b), (np.pi / 4) * (b / a), (np.pi / 2) - (np.pi / 4) * (a / b))
    phi = np.where((a == 0) & (b == 0), 0.0, phi)
    disc = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1) * (softness / 2.0)
    stride = next(s for s in range(n // 2 + 1, 2 * n + 2) if math.gcd(s, n) == 1) if n > 1 else 1
    perm = (np.arange(n) * stride) % n
    return np.ascontiguousarray(disc[perm])


# --------------------------------------------------------------------------- caster depth intervals

def _covered(layer: Layer) -> tuple[np.ndarray, np.ndarray]:
    alpha = np.clip(np.nan_to_num(layer.rgba[..., 3].astype(np.float64), nan=0.0), 0.0, 1.0)
    z = layer.z.astype(np.float64)
    covered = (alpha > 0) & np.isfinite(z) & (z > 0)
    return np.where(covered, alpha, 0.0), np.where(covered, z, np.inf)


def local_depth_span(z: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """Depth change across one pixel, ``|dz/dx| + |dz/dy|``, from covered neighbours only.

    Each axis takes the smaller of its two one-sided differences (the side
    that does not cross a silhouette); a pixel without covered neighbours on
    an axis gets 0 for it.
    """
    span = np.zeros(z.shape)
    zz = np.where(covered, z, np.nan)
    for axis in (0, 1):
        pad = np.pad(zz, [(1, 1) if a == axis else (0, 0) for a in (0, 1)], constant_values=np.nan)
        sl = [slice(None), slice(None)]
        sl[axis] = slice(0, -2)
        prev = pad[tuple(sl)]
        sl[axis] = slice(2, None)
        nxt = pad[tuple(sl)]
        d = np.fmin(np.abs(zz - prev), np.abs(nxt - zz))
        span += np.where(np.isfinite(d), d, 0.0)
    return np.where(covered, span, 0.0)


def sight_directions(camera: Camera | None, window: Window):
    """Per-pixel sight-line directions per unit depth (bx, by) and whether all lines meet at the eye.

    Without a camera (or for an orthographic one) the mirror surface is
    interpolated linearly in depth, which is what parallel lines of sight need.
    """
    h, w = window.shape
    if camera is None:
        return np.zeros((h, w)), np.zeros((h, w)), False
    ys, xs = np.mgrid[window.y0:window.y1 + 1, window.x0:window.x1 + 1].astype(np.float64)
    a, b = camera.sight_lines(xs + 0.5, ys + 0.5)
    # the file's float32 matrices leave the eye a few 1e-8 off the origin
    eye_tol = 1e-6 * max(1.0, float(np.linalg.norm(camera.world_to_camera[3, :3])))
    perspective = bool(np.all(np.abs(a[..., :2]) <= eye_tol)) and not np.allclose(b[..., :2], b[0, 0, :2])
    return np.ascontiguousarray(b[..., 0]), np.ascontiguousarray(b[..., 1]), perspective


def silhouette_depth(z: np.ndarray, alpha: np.ndarray, closest: bool, bx=None, by=None,
                     perspective: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel depth of the mirror surface and whether an estimate exists there.

    The mean of the row-run and column-run estimates
    (:func:`rgbaz.kernels.shadow.silhouette_runs`) where each exists.
    """
    silhouette_rows = kernels("shadow").silhouette_rows
    z = np.ascontiguousarray(z, np.float64)
    alpha = np.ascontiguousarray(alpha, np.float64)
    bx = np.zeros_like(z) if bx is None else np.ascontiguousarray(bx, np.float64)
    by = np.zeros_like(z) if by is None else np.ascontiguousarray(by, np.float64)
    row_z = np.empty_like(z)
    row_w = np.empty_like(z)
    silhouette_rows(z, alpha, bx, by, perspective, closest, row_z, row_w)
    t = [np.ascontiguousarray(a.T) for a in (z, alpha, bx, by)]
    col_z = np.empty_like(t[0])
    col_w = np.empty_like(t[0])
    silhouette_rows(t[0], t[1], t[2], t[3], perspective, closest, col_z, col_w)
    col_z, col_w = col_z.T, col_w.T
    wsum = row_w + col_w
    with np.errstate(invalid="ignore", divide="ignore"):
        zs = (row_z * row_w + col_z * col_w) / wsum
    return np.where(wsum > 0, zs, z), wsum > 0


def caster_interval(layer: Layer, thickness, z_filter: str = "closest", camera: Camera | None = None):
    """``(alpha, zf, zb)`` float64 arrays of one caster layer under a thickness model.

    ``camera`` gives the lines of sight the mirror model mirrors along
    (without it, depth is mirrored about a linearly interpolated surface).

    >>> import numpy as np
    >>> from rgbaz.core.model import Layer, Window
    >>> rgba = np.zeros((1, 3, 4), np.float32); rgba[..., 3] = 1
    >>> lay = Layer(rgba, np.full((1, 3), 5.0, np.float32), Window(0, 0, 2, 0), Window(0, 0, 2, 0))
    >>> a, zf, zb = caster_interval(lay, 2.0)
    >>> zb.tolist()
    [[7.0, 7.0, 7.0]]
    """
    alpha, z = _covered(layer)
    covered = alpha > 0
    span = local_depth_span(z, covered)
    closest = z_filter == "closest"
    zf = z if closest else z - 0.5 * span
    surface_back = zf + span
    if isinstance(thickness, str):
        if thickness == "none":
            zb = surface_back
        elif thickness == "mirror":
            bx, by, perspective = sight_directions(camera, layer.data_window)
            zs, _ = silhouette_depth(z, alpha, closest, bx, by, perspective)
            with np.errstate(invalid="ignore"):
                zb = np.maximum(surface_back, 2.0 * zs - zf)
        else:
            raise UsageError(f"unknown thickness model '{thickness}'")
    else:
        zb = zf + np.maximum(span, float(thickness))
    zf = np.where(covered, zf, np.inf)
    zb = np.where(covered, zb, -np.inf)
    return alpha, zf, zb


def outline_edges(alpha: np.ndarray) -> np.ndarray:
    """(H, W, 3) outline half-planes of the partly covered pixels of opaque regions.

    An outline pixel (0 < alpha < 1 next to an opaque pixel) is covered on
    the side of its inward normal ``n`` = the normalised alpha gradient
    (central differences, 0 outside the layer); the boundary is placed so
    the covered area is alpha: ``n.(p - centre) >= (1/2 - alpha)(|nx| + |ny|)``
    (exact for a straight edge parallel to a pixel side).  Other pixels get 0.
    """
    a = np.asarray(alpha, np.float64)
    pad = np.pad(a, 1)
    gx = 0.5 * (pad[1:-1, 2:] - pad[1:-1, :-2])
    gy = 0.5 * (pad[2:, 1:-1] - pad[:-2, 1:-1])
    neigh = np.max(np.stack([pad[1 + dy:pad.shape[0] - 1 + dy, 1 + dx:pad.shape[1] - 1 + dx]
                             for dy in (-1, 0, 1) for dx in (-1, 0, 1)]), axis=0)
    g = np.hypot(gx, gy)
    is_edge = (a > 0) & (a < 1) & (neigh >= 0.999) & (g > 1e-6)
    out = np.zeros(a.shape + (3,))
    with np.errstate(invalid="ignore", divide="ignore"):
        nx = np.where(is_edge, gx / g, 0.0)
        ny = np.where(is_edge, gy / g, 0.0)
    out[..., 0] = nx
    out[..., 1] = ny
    out[..., 2] = np.where(is_edge, (0.5 - a) * (np.abs(nx) + np.abs(ny)), 0.0)
    return out


def cut_by_window(layer: Layer) -> bool:
    """True when the caster covers a pixel on the edge of its data window (it continues outside it)."""
    a = layer.rgba[..., 3]
    if a.size == 0:
        return False
    edge = np.concatenate([a[0], a[-1], a[:, 0], a[:, -1]]).astype(np.float32)
    return bool(np.any(edge > 0))


# --------------------------------------------------------------------------- occluders

@dataclass
class Occluders:
    """Occluder layers in one pixel grid, ready for :func:`rgbaz.kernels.shadow.gather_shadow`."""

    lc: np.ndarray          # viewing camera space -> occluder camera space (4x4)
    ln: np.ndarray          # occluder camera space -> homogeneous NDC (4x4)
    lwin: np.ndarray        # occluder display window [x0, y0, w, h]
    lorig: np.ndarray       # occluder data-window origin (int64, 2)
    alpha: np.ndarray       # (N, H, W)
    edge: np.ndarray        # (N, H, W, 3) outline half-planes, see outline_edges
    zf: np.ndarray
    zb: np.ndarray
    bbox: np.ndarray        # (N, 6) in occluder camera space
    round_edges: bool = False  # intervals symmetric about the silhouette (mirror model)

    @property
    def count(self) -> int:
        return self.alpha.shape[0]


#: how many bands of rows a shadow pass is run (and its progress reported) in
PROGRESS_STEPS = 20


def split_rows(h: int, steps: int) -> list[tuple[int, int]]:
    """``steps`` (or fewer) consecutive ``(row0, row1)`` bands covering ``h`` rows.

    >>> split_rows(10, 4)
    [(0, 3), (3, 6), (6, 9), (9, 10)]
    """
    size = max(1, -(-h // steps))
    return [(a, min(h, a + size)) for a in range(0, h, size)]


def _corner_points(cam: Camera, window: Window, mask: np.ndarray, depths) -> np.ndarray:
    """Camera points on the sight lines through the four corners of the masked pixels, at each depth."""
    rows, cols = np.nonzero(mask)
    pts = []
    for dy in (0, 1):
        for dx in (0, 1):
            a, b = cam.sight_lines(window.x0 + cols + dx, window.y0 + rows + dy)
            for d in depths:
                pts.append(a + d[rows, cols][:, None] * b)
    return np.concatenate(pts, axis=0)


def _bbox(points: np.ndarray) -> np.ndarray:
    lo = points.min(axis=0)
    hi = points.max(axis=0)
    pad = 1e-9 * max(1.0, float(np.abs(points).max()))
    return np.array([lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad, lo[2] - pad, hi[2] + pad])


def caster_occluders(casters: list[Layer], camera: Camera, thickness, z_filter: str) -> Occluders | None:
    """The casters seen by the camera as occluders (None when none of them covers a pixel)."""
    window = union_window(c.data_window for c in casters)
    alphas, zfs, zbs, boxes = [], [], [], []
    for c in casters:
        a, zf, zb = caster_interval(pad_layer(c, window), thickness, z_filter, camera)
        if not np.any(a > 0):
            continue
        alphas.append(a)
        zfs.append(zf)
        zbs.append(zb)
        boxes.append(_bbox(_corner_points(camera, window, a > 0, (zf, zb))))
    if not alphas:
        return None
    return Occluders(lc=np.eye(4), ln=camera.camera_to_ndc, lwin=camera.window_params,
                     lorig=np.array([window.x0, window.y0], np.int64),
                     alpha=np.ascontiguousarray(alphas), zf=np.ascontiguousarray(zfs),
                     edge=np.ascontiguousarray([outline_edges(a) for a in alphas]),
                     zb=np.ascontiguousarray(zbs), bbox=np.ascontiguousarray(boxes),
                     round_edges=thickness == "mirror")


def _corner_plane_depth(cam: Camera, window: Window, plane_world: np.ndarray):
    """Plane depth at the (H+1, W+1) pixel corners and (H, W) centres of ``window`` (+inf where unseen)."""
    ys, xs = np.mgrid[window.y0:window.y1 + 2, window.x0:window.x1 + 2].astype(np.float64)
    corners = cam.plane_depth(xs, ys, plane_world)
    yc, xc = np.mgrid[window.y0:window.y1 + 1, window.x0:window.x1 + 1].astype(np.float64)
    centres = cam.plane_depth(xc + 0.5, yc + 0.5, plane_world)
    quad = np.stack([corners[:-1, :-1], corners[:-1, 1:], corners[1:, :-1], corners[1:, 1:], centres])
    finite = np.isfinite(quad)
    zmin = np.where(finite, quad, np.inf).min(axis=0)
    zmax = np.where(finite, quad, -np.inf).max(axis=0)
    return zmin, zmax, centres


def light_view_occluders(light_view: Layer, light_cam: Camera, view_cam: Camera,
                         plane_world: np.ndarray) -> Occluders | None:
    """A depth layer rendered from the light as occluder: its surface down to the plane is in shadow.

    Pixels of the light view that lie on (or under) the plane are the ground
    itself and do not occlude: a light-view pixel occludes only where its
    depth is nearer than the plane's nearest depth inside that pixel.
    """
    alpha, z = _covered(light_view)
    window = light_view.data_window
    pmin, pmax, _ = _corner_plane_depth(light_cam, window, plane_world)
    occluding = (alpha > 0) & (z < pmin - 1e-6 * np.abs(np.where(np.isfinite(pmin), pmin, 0.0)))
    if not np.any(occluding):
        return None
    far = np.where(np.isfinite(pmax) & (pmax > z), pmax, np.nan)
    # a light pixel that never sees the plane still occludes down to the farthest plane depth seen
    fallback = np.nanmax(far) if np.any(np.isfinite(far)) else float(np.max(z[occluding])) * 2.0 + 1.0
    zb = np.where(np.isfinite(far), far, max(fallback, float(np.max(z[occluding]))))
    alpha = np.where(occluding, alpha, 0.0)
    zf = np.where(occluding, z, np.inf)
    zb = np.where(occluding, zb, -np.inf)
    box = _bbox(_corner_points(light_cam, window, occluding, (zf, zb)))
    lc = view_cam.camera_to_world @ light_cam.world_to_camera
    return Occluders(lc=lc, ln=light_cam.camera_to_ndc, lwin=light_cam.window_params,
                     lorig=np.array([window.x0, window.y0], np.int64), alpha=alpha[None].copy(),
                     edge=outline_edges(alpha)[None].copy(),
                     zf=zf[None].copy(), zb=zb[None].copy(), bbox=box[None].copy())


def light_from_view(light_cam: Camera) -> Light:
    """The light a light-view camera stands for: orthographic -> directional along its view, else a point."""
    c2n = light_cam.camera_to_ndc
    c2w = light_cam.camera_to_world
    if np.allclose(c2n[:3, 3], 0.0):
        d = np.array([0.0, 0.0, 1.0]) @ c2w[:3, :3]
        return Light("directional", d / np.linalg.norm(d))
    return Light("point", c2w[3, :3].copy())


# --------------------------------------------------------------------------- blobs

def _plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.6 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, h)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def blob_parameters(casters: list[Layer], camera: Camera, plane: np.ndarray, light: Light,
                    thickness, z_filter: str, softness: float) -> np.ndarray:
    """One ellipse per 8-connected covered region of each caster: (N, 12) rows for ``gather_blobs``.

    The region's pixels (front and back points of the thickness model) are
    projected along the light onto the plane; the ellipse is centred on their
    alpha-weighted mean with radii ``2 sigma`` along the principal axes (the
    radius of a uniform disc with that spread), at least half a pixel.  Its
    ramp width is ``softness * height``, height being the region's mean
    height above the plane, so higher casters give larger, softer blobs.
    """
    label_components = kernels("shadow").label_components
    n = plane[:3]
    e1, e2 = _plane_basis(n)
    w2c = camera.world_to_camera
    rows_out = []
    for c in casters:
        alpha, zf, zb = caster_interval(c, thickness, z_filter, camera)
        mask = alpha > 0
        if not mask.any():
            continue
        labels = np.zeros(mask.shape, np.int64)
        stack = np.empty((mask.size, 2), np.int64)
        count = label_components(mask, labels, stack)
        w = c.data_window
        for lab in range(1, count + 1):
            rr, cc = np.nonzero(labels == lab)
            px = w.x0 + cc + 0.5
            py = w.y0 + rr + 0.5
            wts = np.concatenate([alpha[rr, cc]] * 2)
            pts = np.concatenate([camera.world_point(px, py, zf[rr, cc]),
                                  camera.world_point(px, py, zb[rr, cc])])
            h = pts @ n + plane[3]
            keep = h > 0
            if light.kind == "point":
                hl = float(light.vector @ n + plane[3])
                keep &= h < hl
            if not keep.any():
                continue
            pts, h, wts = pts[keep], h[keep], wts[keep]
            if light.kind == "directional":
                feet = pts - (h / float(n @ light.vector))[:, None] * light.vector[None, :]
            else:
                s = (hl / (hl - h))[:, None]
                feet = light.vector[None, :] + (pts - light.vector[None, :]) * s
            wsum = wts.sum()
            centre = (feet * wts[:, None]).sum(axis=0) / wsum
            q = feet - centre
            uv = np.stack([q @ e1, q @ e2], axis=1)
            cov = (uv * wts[:, None]).T @ uv / wsum
            evals, evecs = np.linalg.eigh(cov)
            depth = float(np.median(zf[rr, cc]))
            ends = camera.world_point(np.array([px[0], px[0] + 1.0]), np.array([py[0], py[0]]),
                                       np.array([depth, depth]))
            pix = max(float(np.linalg.norm(ends[1] - ends[0])), 1e-12)
            radii = np.maximum(2.0 * np.sqrt(np.maximum(evals, 0.0)), 0.5 * pix)
            axes = [evecs[0, i] * e1 + evecs[1, i] * e2 for i in range(2)]
            height = float((h * wts).sum() / wsum)
            ramp = softness * height
            centre_c = world_to_camera_points(centre, w2c)
            axes_c = [world_to_camera_dirs(a, w2c) for a in axes]
            axes_c = [a / np.linalg.norm(a) for a in axes_c]
            scale = float(np.linalg.norm(world_to_camera_dirs(e1, w2c)))  # camera space may be scaled
            rows_out.append(np.concatenate([centre_c, axes_c[0], axes_c[1],
                                            radii * scale, [ramp * scale]]))
    return np.ascontiguousarray(rows_out, np.float64).reshape(-1, 12)


# --------------------------------------------------------------------------- the pass

def resolve_light(opts: ShadowOptions, plane: np.ndarray, light_cam: Camera | None) -> Light:
    if opts.method == "flatten":
        return Light("directional", -plane[:3].copy())
    if opts.light_dir is not None:
        return Light("directional", unit_vector(opts.light_dir, "--light-dir"))
    if opts.light_pos is not None:
        return Light("point", np.asarray(opts.light_pos, np.float64))
    if light_cam is not None:
        return light_from_view(light_cam)
    if opts.method == "blob":
        return Light("directional", -plane[:3].copy())
    raise UsageError("--method project needs a light: give --light-dir X,Y,Z, --light-pos X,Y,Z "
                     "or --light-view LAYER.exr")


def _empty_shadow(window: Window, display: Window, dtype, attributes) -> Layer:
    return Layer(rgba=np.zeros(window.shape + (4,), dtype), z=np.full(window.shape, np.inf, np.float32),
                 data_window=window, display_window=display, attributes=attributes, name="shadow",
                 channel_types={c: ("half" if dtype == np.float16 else "float") for c in "RGBA"})


def shadow_layer(casters: list[Layer], opts: ShadowOptions, *, light_view: Layer | None = None,
                 receiver: Layer | None = None, warn: Callable[[str], None] = lambda m: None,
                 progress: Callable[[int, int], None] | None = None) -> Layer:
    """The shadow pass of ``casters`` as a layer: rgb = color * alpha, alpha = darkness, Z = receiver depth.

    ``alpha = opacity * (fraction of the pixel's sub-samples that see the
    plane and whose ray towards the light is blocked)``; with a receiver the
    fraction is taken of the plane-visible sub-samples and multiplied by the
    receiver's alpha, and pixels where the receiver is not on the plane get
    0.  See the module docstring for the geometry.  ``progress(done, total)``
    is called after each band of output rows (:data:`PROGRESS_STEPS` of them).

    Example: a unit sphere at height 2 under a light overhead casts a disc
    of radius 1 on y = 0, alpha 0.7 inside it.
    """
    ks = kernels("shadow")
    opts.validate()
    if not casters:
        raise UsageError("give at least one caster layer")
    require_z(casters, "a shadow caster")
    matrix = None if opts.camera_matrix is None else np.asarray(opts.camera_matrix, np.float64).reshape(4, 4)
    camera = Camera.of_layer(casters[0], fov=opts.camera_fov, matrix=matrix)
    for c in casters[1:]:
        other = Camera.of_layer(c, fov=opts.camera_fov, matrix=matrix)
        if not camera.same_as(other):
            raise InputError(f"was rendered with a different camera than {casters[0].name}", c.name)
    plane = normalize_plane(opts.plane)
    light_cam = None
    if light_view is not None:
        if opts.method != "project":
            raise UsageError("--light-view works with --method project only")
        if light_view.z is None:
            raise InputError("has no Z channel, which a light view needs", light_view.name)
        light_cam = Camera.of_layer(light_view)
    light = resolve_light(opts, plane, light_cam)
    softness = opts.effective_softness()
    k = opts.samples or (4 if softness == 0 else 8)

    display = camera.display_window
    window = check_union([display] + [c.data_window for c in casters], [None] + [c.name for c in casters],
                         bytes_per_pixel=40)
    if receiver is not None:
        window = window.intersect(receiver.data_window)
        if window.is_empty:
            window = Window(display.x0, display.y0, display.x0, display.y0)
    dtype = np.float16 if all(c.rgba.dtype == np.float16 for c in casters) else np.float32
    attributes = dict(casters[0].attributes or {})
    attributes["worldToCamera"] = camera.world_to_camera
    attributes["worldToNDC"] = camera.world_to_ndc
    for c in casters:
        if cut_by_window(c):
            warn(f"{c.name}: the caster reaches the edge of its data window; parts outside it cast no shadow")

    if light.kind == "point" and light.height_side(plane) <= 0 or \
            light.kind == "directional" and light.height_side(plane) <= 1e-12:
        warn("the light is below the ground plane (or in it): nothing casts a shadow onto the plane; "
             "the shadow layer is empty")
        return _empty_shadow(window, display, dtype, attributes)

    plane_cam = plane_to_camera(plane, camera.world_to_camera)
    w2c = camera.world_to_camera
    if light.kind == "directional":
        to_light = world_to_camera_dirs(-light.vector, w2c)
        light_kind, light_vec = 0, to_light / np.linalg.norm(to_light)
    else:
        light_kind, light_vec = 1, world_to_camera_points(light.vector, w2c)

    sub = subpixel_grid(k)
    cov = np.zeros(window.shape, np.float32)
    vis = np.zeros(window.shape, np.float32)
    c2n = np.ascontiguousarray(camera.camera_to_ndc)
    win = camera.window_params
    gather = None
    if opts.method == "blob":
        blobs = blob_parameters(casters, camera, plane, light, opts.thickness, opts.z_filter, softness)
        if len(blobs):
            def gather(a, b):
                ks.gather_blobs(cov[a:b], vis[a:b], window.x0, window.y0 + a, c2n, win, plane_cam, sub, blobs)
    else:
        if light_view is not None:
            occ = light_view_occluders(light_view, light_cam, camera, plane)
        else:
            occ = caster_occluders(casters, camera, opts.thickness, opts.z_filter)
        if occ is not None:
            jit = light_offsets(k, softness)
            lvec = np.ascontiguousarray(light_vec, np.float64)
            lc, ln = np.ascontiguousarray(occ.lc), np.ascontiguousarray(occ.ln)

            def gather(a, b):
                ks.gather_shadow(cov[a:b], vis[a:b], window.x0, window.y0 + a, c2n, win, plane_cam, sub, jit,
                                 light_kind, lvec, lc, ln, occ.lwin, occ.lorig, occ.zf, occ.zb, occ.alpha,
                                 occ.edge, occ.bbox, float(opts.step), bool(occ.round_edges))
    if gather is not None:
        # in bands of rows so that a long pass (a soft shadow of a large frame) can report progress;
        # rows are independent, so the bands do not change a byte
        for a, b in split_rows(window.shape[0], PROGRESS_STEPS):
            gather(a, b)
            if progress is not None:
                progress(b, window.shape[0])

    pmin, _, centres = _corner_plane_depth(camera, window, plane)
    if receiver is not None:
        r = pad_layer(receiver, window)
        ra, rz = _covered(r) if r.z is not None else (None, None)
        if ra is None:
            raise InputError("has no Z channel, which a shadow receiver needs", receiver.name)
        _, pmax, _ = _corner_plane_depth(camera, window, plane)
        tol = opts.receiver_tolerance
        on_plane = (ra > 0) & (rz >= pmin * (1 - tol)) & (rz <= pmax * (1 + tol))
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(vis > 0, cov / vis, 0.0)
        alpha = opts.opacity * frac * np.where(on_plane, ra, 0.0)
        z = np.where(alpha > 0, rz, np.inf)
    else:
        alpha = opts.opacity * cov.astype(np.float64)
        zplane = pmin if opts.z_filter == "closest" else np.where(np.isfinite(centres), centres, pmin)
        z = np.where(alpha > 0, zplane, np.inf)
    rgba = np.zeros(window.shape + (4,), np.float64)
    rgba[..., :3] = np.asarray(opts.color, np.float64)[None, None, :] * alpha[..., None]
    rgba[..., 3] = alpha
    return Layer(rgba=rgba.astype(dtype), z=z.astype(np.float32), data_window=window, display_window=display,
                 attributes=attributes, name="shadow",
                 channel_types={c: ("half" if dtype == np.float16 else "float") for c in "RGBA"})


def drop_shadow(casters: list[Layer], opts: ShadowOptions, *, light_view: Layer | None = None,
                receiver: Layer | None = None, onto: Layer | None = None,
                warn: Callable[[str], None] = lambda m: None,
                progress: Callable[[int, int], None] | None = None) -> Layer:
    """What ``rgbaz shadow`` writes: the shadow layer, or with ``onto`` casters over shadow over ground.

    The composite is :func:`rgbaz.ops.composite.over` of the casters (in the
    order given, front-most first), the shadow and the ground.
    """
    shadow = shadow_layer(casters, opts, light_view=light_view, receiver=receiver, warn=warn, progress=progress)
    if onto is None:
        return shadow
    from .composite import over

    return over(list(casters) + [shadow, onto], warn=warn)


def read_light_view(spec: str, **read_options) -> Layer:
    """Read a depth layer rendered from the light; a Z-only file is opaque wherever Z is finite.

    ``read_layer`` treats pixels with rgba 0 as empty, which would empty a
    file that holds nothing but Z, so such a file is read again without
    colour and given alpha 1 where its depth is finite and positive.
    """
    from ..io.exr import read_layer

    layer = read_layer(spec, require_z=True, **read_options)
    if np.any(layer.rgba[..., 3] > 0):
        return layer
    depth_only = read_layer(spec, require_z=True, colour=False, **read_options)
    z = depth_only.z
    rgba = np.zeros(z.shape + (4,), np.float32)
    rgba[..., 3] = (np.isfinite(z) & (z > 0)).astype(np.float32)
    return replace(depth_only, rgba=rgba)
