"""Slow, obviously correct references for the shadow kernels, and analytic test scenes.

* :func:`naive_march` walks one ray through one occluder layer exactly as
  ``rgbaz.kernels.shadow.march_layer`` is specified, with plain Python
  floats and numpy matrix products.
* :func:`naive_silhouette_runs` is the mirror model's scanline pass.
* :func:`sphere_scene` ray traces a sphere above a ground plane with S x S
  sub-samples per pixel (box filter for colour and alpha, *closest* filter
  for Z, as production renderers and sample_layers/generate.py do) and the
  true hard shadow: the fraction of a pixel's sub-samples that hit the
  ground and whose ray towards the light hits the sphere.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rgbaz.core.camera import Camera, perspective_camera_to_ndc
from rgbaz.core.model import Layer, Window


# --------------------------------------------------------------------------- kernel references

def naive_march(g, d, t_hi, lc, ln, lwin, orig, zf, zb, alpha, edge, bbox, step):
    g = np.asarray(g, float)
    d = np.asarray(d, float)
    p = np.append(g, 1.0) @ lc
    q = np.append(d, 0.0) @ lc
    t0, t1 = 0.0, t_hi
    for axis in range(3):
        lo, hi = bbox[2 * axis], bbox[2 * axis + 1]
        if q[axis] == 0:
            if p[axis] < lo or p[axis] > hi:
                return 0.0
            continue
        ta, tb = sorted(((lo - p[axis]) / q[axis], (hi - p[axis]) / q[axis]))
        t0, t1 = max(t0, ta), min(t1, tb)
    if not (t0 <= t1) or not math.isfinite(t1):
        return 0.0
    h0 = np.append(p[:3] + t0 * q[:3], 1.0) @ ln
    h1 = np.append(p[:3] + t1 * q[:3], 1.0) @ ln
    if not (h0[3] > 0 and h1[3] > 0):
        return 0.0
    s0 = np.array([lwin[0] + h0[0] / h0[3] * lwin[2], lwin[1] + h0[1] / h0[3] * lwin[3]])
    s1 = np.array([lwin[0] + h1[0] / h1[3] * lwin[2], lwin[1] + h1[1] / h1[3] * lwin[3]])
    n = max(1, int(math.ceil(float(np.hypot(*(s1 - s0))) / step)))

    def t_of(lam):  # perspective-correct: screen parameter -> ray parameter
        return t0 + (t1 - t0) * lam * h0[3] / ((1 - lam) * h1[3] + lam * h0[3])

    occ = 0.0
    for i in range(n):
        m = s0 + (i + 0.5) / n * (s1 - s0)
        col, row = int(math.floor(m[0])) - orig[0], int(math.floor(m[1])) - orig[1]
        if not (0 <= row < zf.shape[0] and 0 <= col < zf.shape[1]):
            continue
        a = alpha[row, col]
        if a <= 0:
            continue
        nx, ny, c = edge[row, col]
        if nx or ny:
            fx, fy = m[0] - math.floor(m[0]) - 0.5, m[1] - math.floor(m[1]) - 0.5
            a = 1.0 if nx * fx + ny * fy >= c else 0.0
        za = p[2] + t_of(i / n) * q[2]
        zz = p[2] + t_of((i + 1) / n) * q[2]
        if max(za, zz) >= zf[row, col] and min(za, zz) <= zb[row, col]:
            occ = max(occ, a)
    return occ


def naive_end_depth(z1, a1, z2, has_inner, closest):
    if not has_inner:
        return z1
    a = min(max(a1, 0.0), 1.0)
    d1, d2 = (a, a + 1.0) if closest else (a / 2, a + 0.5)
    k = (z1 - z2) / (math.sqrt(d2) - math.sqrt(d1))
    return z1 + k * math.sqrt(d1) if k > 0 else z1


def naive_silhouette_runs(z, alpha, closest):
    """Orthographic (linear) mirror surface per scanline; returns (depth, weight) lists."""
    n = len(z)
    out, wt = [0.0] * n, [0.0] * n
    covered = [alpha[i] > 0 and math.isfinite(z[i]) for i in range(n)]
    i = 0
    while i < n:
        if not covered[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and covered[j + 1]:
            j += 1
        zl = naive_end_depth(z[i], alpha[i], z[min(i + 1, j)], j > i, closest)
        zr = naive_end_depth(z[j], alpha[j], z[max(j - 1, i)], j > i, closest)
        w = 1.0
        if i == 0 and j == n - 1:
            w = 0.0
        elif i == 0:
            zl = zr
        elif j == n - 1:
            zr = zl
        for x in range(i, j + 1):
            out[x] = zl if j == i else zl + (x - i) / (j - i) * (zr - zl)
            wt[x] = w
        i = j + 1
    return out, wt


# --------------------------------------------------------------------------- analytic scenes

def look_at(position, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """worldToCamera of a RenderMan camera (x right, y up, z forward) at ``position`` looking at ``target``."""
    pos = np.asarray(position, float)
    f = np.asarray(target, float) - pos
    f /= np.linalg.norm(f)
    r = np.cross(np.asarray(up, float), f)
    r /= np.linalg.norm(r)
    u = np.cross(f, r)
    m = np.eye(4)
    m[:3, :3] = np.stack([r, u, f], axis=1)
    m[3, :3] = -pos @ m[:3, :3]
    return m


def ortho_camera(position, target, half_width, display: Window, up=(0.0, 0.0, 1.0)) -> Camera:
    w2c = look_at(position, target, up)
    hh = half_width * display.height / display.width
    c2n = np.array([[0.5 / half_width, 0, 0, 0], [0, -0.5 / hh, 0, 0], [0, 0, 1, 0], [0.5, 0.5, 0, 1.0]])
    return Camera(w2c, w2c @ c2n, display)


def perspective_camera(position, target, fov, display: Window, up=(0.0, 1.0, 0.0)) -> Camera:
    w2c = look_at(position, target, up)
    return Camera(w2c, w2c @ perspective_camera_to_ndc(fov, display), display)


def camera_rays(cam: Camera, px, py):
    """World-space rays through continuous pixel positions; t along D equals camera z."""
    a, b = cam.sight_lines(px, py)
    c2w = np.linalg.inv(cam.world_to_camera)
    origin = a @ c2w[:3, :3] + c2w[3, :3]
    direction = b @ c2w[:3, :3]
    return origin, direction


def hit_sphere(o, d, centre, radius):
    """Nearest t > 0 of rays o + t d on the sphere (inf on a miss)."""
    oc = o - centre
    a = np.einsum("ij,ij->i", d, d)
    b = np.einsum("ij,ij->i", oc, d)
    c = np.einsum("ij,ij->i", oc, oc) - radius * radius
    disc = b * b - a * c
    with np.errstate(invalid="ignore"):
        sq = np.sqrt(np.maximum(disc, 0))
        t1 = (-b - sq) / a
        t2 = (-b + sq) / a
    t = np.where(t1 > 1e-9, t1, np.where(t2 > 1e-9, t2, np.inf))
    return np.where(disc >= 0, t, np.inf)


def hit_plane(o, d, plane):
    n, dd = np.asarray(plane[:3], float), float(plane[3])
    den = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -(o @ n + dd) / den
    return np.where((den != 0) & (t > 1e-9), t, np.inf)


def subsamples(display: Window, s: int):
    """Stratified (centred) s x s sub-sample positions of every display pixel: (H, W, s*s) arrays."""
    g = (np.arange(s) + 0.5) / s
    ys, xs = np.mgrid[display.y0:display.y1 + 1, display.x0:display.x1 + 1].astype(float)
    ox, oy = np.meshgrid(g, g)
    return (xs[..., None] + ox.ravel()), (ys[..., None] + oy.ravel())


@dataclass
class SphereScene:
    camera: Camera
    caster: Layer
    ground: Layer
    truth: np.ndarray          # (H, W) hard-shadow coverage of the pixel on the ground
    light_view: Layer | None


def _layer(alpha, z, display, cam, rgb=(0.8, 0.4, 0.2)) -> Layer:
    rgba = np.zeros(alpha.shape + (4,), np.float32)
    rgba[..., :3] = np.asarray(rgb, np.float32) * alpha[..., None]
    rgba[..., 3] = alpha
    return Layer(rgba=rgba, z=z.astype(np.float32), data_window=display, display_window=display,
                 attributes={"worldToCamera": cam.world_to_camera, "worldToNDC": cam.world_to_ndc},
                 name="analytic", channel_types={c: "float" for c in "RGBAZ"})


def render_sphere(cam: Camera, centre, radius, s: int = 6) -> Layer:
    d = cam.display_window
    px, py = subsamples(d, s)
    o, dirs = camera_rays(cam, px.ravel(), py.ravel())
    t = hit_sphere(o, dirs, np.asarray(centre, float), radius).reshape(px.shape)
    hit = np.isfinite(t)
    alpha = hit.mean(axis=-1)
    z = np.where(hit, t, np.inf).min(axis=-1)
    return _layer(alpha, z, d, cam)


def sphere_scene(*, centre=(0.0, 1.3, 0.3), radius=0.75, light=("directional", (-0.35, -1.0, -0.8)),
                 cam_pos=(0.8, 2.4, -7.5), cam_target=(0.0, 0.5, 0.0), fov=40.0, size=96, s=6,
                 plane=(0.0, 1.0, 0.0, 0.0), light_view=True, camera: Camera | None = None) -> SphereScene:
    display = Window(0, 0, size - 1, size - 1)
    cam = camera or perspective_camera(cam_pos, cam_target, fov, display)
    c = np.asarray(centre, float)
    px, py = subsamples(display, s)
    o, dirs = camera_rays(cam, px.ravel(), py.ravel())
    ts = hit_sphere(o, dirs, c, radius)
    tg = hit_plane(o, dirs, np.asarray(plane, float))
    shp = px.shape
    hit_s = np.isfinite(ts)
    caster = _layer(hit_s.reshape(shp).mean(-1), np.where(hit_s, ts, np.inf).reshape(shp).min(-1), display, cam)
    hit_g = np.isfinite(tg)
    ground = _layer(hit_g.reshape(shp).mean(-1), np.where(hit_g, tg, np.inf).reshape(shp).min(-1), display, cam,
                    rgb=(0.4, 0.6, 0.3))
    shadowed = np.zeros(tg.shape)
    gi = np.nonzero(hit_g)[0]
    p = o[gi] + tg[gi, None] * dirs[gi]
    kind, vec = light
    vec = np.asarray(vec, float)
    if kind == "directional":
        to_light = np.broadcast_to(-vec / np.linalg.norm(vec), p.shape)
        shadowed[gi] = np.isfinite(hit_sphere(p, np.ascontiguousarray(to_light), c, radius))
    else:
        seg = vec[None, :] - p
        t = hit_sphere(p, seg, c, radius)
        shadowed[gi] = (t <= 1.0)
    truth = shadowed.reshape(shp).mean(-1)
    lv = None
    if light_view and kind == "directional":
        ldir = vec / np.linalg.norm(vec)
        up = (0.0, 0.0, 1.0) if abs(ldir[2]) < 0.9 else (0.0, 1.0, 0.0)
        lcam = ortho_camera(c - 6.0 * ldir, c, 1.5 * radius, display, up=up)
        lv = render_sphere(lcam, c, radius, s)
    return SphereScene(cam, caster, ground, truth, lv)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Soft intersection over union of two coverage images: sum(min) / sum(max)."""
    den = float(np.maximum(a, b).sum())
    return float(np.minimum(a, b).sum()) / den if den > 0 else 1.0
