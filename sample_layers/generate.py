#!/usr/bin/env python3
"""Generate the rgbaz sample layer stacks and their supersampled ground truth.

Deterministic, numpy only (plus the OpenEXR bindings to write files; no rgbaz
imports).  Every scene is ray traced analytically: each layer on its own with
S x S stratified-jittered sub-samples per pixel, and the merged scene
("truth") from the very same sub-samples, all layers' hits sorted by depth and
composited with `over` per sub-sample, then box-filtered.

    python sample_layers/generate.py [--out DIR] [--only SCENE ...]

See sample_layers/README.md for the conventions and the files of each scene.
"""

import argparse
import json
import math
import os
import re
import struct
import sys
import time
import zlib

import numpy as np
import OpenEXR

WIDTH = HEIGHT = 128          # display window of every file
S = 16                        # sub-samples per pixel = S x S
SEED = 0x5EED1234             # seed of the sub-sample jitter hash
BAND = 16                     # rows per rendering band (memory bound)
TMIN = 1e-9                   # smallest ray parameter accepted as a hit
INF = np.inf


# --------------------------------------------------------------------------
# Deterministic hashing (no numpy RNG: its streams may change between versions)
# --------------------------------------------------------------------------

def _hash32(x):
    """lowbias32 integer hash (C. Wellons) on uint32 arrays."""
    x = np.asarray(x, dtype=np.uint32).copy()
    x ^= x >> np.uint32(16)
    x *= np.uint32(0x7FEB352D)
    x ^= x >> np.uint32(15)
    x *= np.uint32(0x846CA68B)
    x ^= x >> np.uint32(16)
    return x


def hash_unit(*keys):
    """Float in [0, 1) from a tuple of integer keys (arrays broadcast)."""
    h = _hash32(np.uint32(SEED & 0xFFFFFFFF))
    for k in keys:
        k = np.asarray(k).astype(np.uint32)
        h = _hash32(h ^ k)
    return (h >> np.uint32(8)).astype(np.float64) * (1.0 / (1 << 24))


_PATTERN_CACHE = {}


def subsample_positions(x0, y0, x1, y1, s=S, salt=0):
    """Cached wrapper of _subsample_positions (the full frame is hashed once)."""
    key = (s, salt)
    if 0 <= x0 <= x1 <= WIDTH and 0 <= y0 <= y1 <= HEIGHT:
        if key not in _PATTERN_CACHE:
            _PATTERN_CACHE[key] = _subsample_positions(0, 0, WIDTH, HEIGHT, s, salt)
        px, py = _PATTERN_CACHE[key]
        return px[y0:y1, x0:x1], py[y0:y1, x0:x1]
    return _subsample_positions(x0, y0, x1, y1, s, salt)


def _subsample_positions(x0, y0, x1, y1, s=S, salt=0):
    """Sub-sample positions in pixel units for the pixel rectangle [x0,x1)x[y0,y1).

    Returns px, py of shape (rows, cols, s*s).  Sub-sample k = j*s + i of pixel
    (x, y) lies in stratum (i, j): x + (i + jx)/s, y + (j + jy)/s with the
    jitter (jx, jy) in [0,1) hashed from (x, y, k, salt).  A position depends
    only on the pixel and k, so every layer of a scene, and the truth, use the
    same sub-samples.
    """
    ys = np.arange(y0, y1)[:, None, None]
    xs = np.arange(x0, x1)[None, :, None]
    k = np.arange(s * s)[None, None, :]
    i = k % s
    j = k // s
    pix = (ys + 4096) * 65536 + (xs + 4096)
    jx = hash_unit(pix, k, 2 * salt)
    jy = hash_unit(pix, k, 2 * salt + 1)
    px = xs + (i + jx) / s
    py = ys + (j + jy) / s
    return px, py


# --------------------------------------------------------------------------
# Small vector helpers
# --------------------------------------------------------------------------

def vec(*a):
    return np.array(a, dtype=np.float64)


def normalize(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def lerp3(c0, c1, s):
    """(3, N) colour between c0 and c1 at s (N,)."""
    c0 = np.asarray(c0, dtype=np.float64)[:, None]
    c1 = np.asarray(c1, dtype=np.float64)[:, None]
    return c0 + (c1 - c0) * s[None, :]


def dot3(a, b):
    """Dot product over axis 0 of (3,) or (3, N) arrays."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def col(v):
    """(3,) -> (3, 1) for broadcasting against (3, N)."""
    v = np.asarray(v, dtype=np.float64)
    return v[:, None] if v.ndim == 1 else v


def rotate(v, axis, angle):
    """Rodrigues rotation of v about unit axis by angle (radians)."""
    axis = normalize(axis)
    return (v * math.cos(angle) + np.cross(axis, v) * math.sin(angle)
            + axis * np.dot(axis, v) * (1.0 - math.cos(angle)))


def plist(a, nd=12):
    """JSON-friendly rounded list."""
    return [round(float(x), nd) for x in np.ravel(a)]


def mlist(m):
    return [[float(np.float32(x)) for x in row] for row in np.asarray(m)]


# --------------------------------------------------------------------------
# Cameras
# --------------------------------------------------------------------------

class Camera:
    """Pinhole (perspective) or orthographic camera.

    Camera space is RenderMan's: +x right, +y up, +z forward (visible z > 0).
    World space has the same handedness; worldToCamera is a rigid motion.
    Matrices are Imath row-vector style: p_row @ M.
    Perspective NDC: (x_ndc, y_ndc) = (xh/w, yh/w), (0,0) top-left,
    (1,1) bottom-right of the display window, z_ndc = zh/w = 1/z_cam, w = z_cam.
    Orthographic NDC: same x,y mapping of the window, z_ndc = z_cam, w = 1.
    """

    def __init__(self, position, look_at, up=(0.0, 1.0, 0.0), fov_x_deg=40.0,
                 ortho_half_width=None, width=WIDTH, height=HEIGHT, name="camera"):
        self.name = name
        self.width, self.height = width, height
        self.position = vec(*position)
        self.look_at = vec(*look_at)
        self.up_hint = vec(*up)
        f = normalize(self.look_at - self.position)
        r = normalize(np.cross(self.up_hint, f))
        u = np.cross(f, r)
        self.right, self.up, self.forward = r, u, f
        self.R = np.stack([r, u, f], axis=1)       # world dir @ R = camera dir
        M = np.eye(4)
        M[:3, :3] = self.R
        M[3, :3] = -self.position @ self.R
        self.world_to_camera = M
        self.fov_x_deg = fov_x_deg
        self.ortho_half_width = ortho_half_width
        if ortho_half_width is None:
            self.tx = math.tan(math.radians(fov_x_deg) / 2.0)
            self.ty = self.tx * height / width
            P = np.array([[0.5 / self.tx, 0.0, 0.0, 0.0],
                          [0.0, -0.5 / self.ty, 0.0, 0.0],
                          [0.5, 0.5, 0.0, 1.0],
                          [0.0, 0.0, 1.0, 0.0]])
        else:
            self.tx = float(ortho_half_width)
            self.ty = self.tx * height / width
            P = np.array([[0.5 / self.tx, 0.0, 0.0, 0.0],
                          [0.0, -0.5 / self.ty, 0.0, 0.0],
                          [0.0, 0.0, 1.0, 0.0],
                          [0.5, 0.5, 0.0, 1.0]])
        self.camera_to_ndc = P
        self.world_to_ndc = M @ P

    @property
    def ortho(self):
        return self.ortho_half_width is not None

    def rays(self, px, py):
        """World-space rays through pixel positions (pixel units).

        Returns orig, D of shape (N, 3); the ray parameter t of a hit equals the
        camera-space z of the hit point (D has camera z component 1).
        """
        sx = (2.0 * np.ravel(px) / self.width - 1.0) * self.tx
        sy = (1.0 - 2.0 * np.ravel(py) / self.height) * self.ty
        r, u, f = self.right, self.up, self.forward
        if self.ortho:
            orig = np.stack([self.position[i] + sx * r[i] + sy * u[i] for i in range(3)])
            D = f.copy()
        else:
            orig = self.position.copy()
            D = np.stack([f[i] + sx * r[i] + sy * u[i] for i in range(3)])
        return orig, D

    def project(self, p_world):
        """World point(s) -> (pixel x, pixel y, camera z), using worldToNDC."""
        p = np.atleast_2d(np.asarray(p_world, dtype=np.float64))
        ph = np.concatenate([p, np.ones((p.shape[0], 1))], axis=1)
        q = ph @ self.world_to_ndc
        c = ph @ self.world_to_camera
        x = q[:, 0] / q[:, 3] * self.width
        y = q[:, 1] / q[:, 3] * self.height
        return x, y, c[:, 2]

    def pixel_size_at(self, z):
        """World size of one pixel at camera depth z (perspective)."""
        return 2.0 * self.tx * z / self.width

    def to_json(self):
        d = {"type": "orthographic" if self.ortho else "perspective",
             "position": plist(self.position), "look_at": plist(self.look_at),
             "up": plist(self.up_hint),
             "right_axis_world": plist(self.right), "up_axis_world": plist(self.up),
             "forward_axis_world": plist(self.forward),
             "resolution": [self.width, self.height]}
        if self.ortho:
            d["ortho_half_width"] = float(self.ortho_half_width)
            d["ortho_half_height"] = float(self.ty)
        else:
            d["fov_x_deg"] = float(self.fov_x_deg)
            d["tan_half_fov_x"] = float(self.tx)
            d["tan_half_fov_y"] = float(self.ty)
        d["worldToCamera"] = mlist(self.world_to_camera)
        d["worldToNDC"] = mlist(self.world_to_ndc)
        return d


# --------------------------------------------------------------------------
# Textures (values in 0..1)
# --------------------------------------------------------------------------

class WavesTexture:
    """Diagonal colour gradient modulated by a smooth sine 'checker'."""

    def __init__(self, c0, c1, period=0.5, depth=0.35):
        self.c0, self.c1 = vec(*c0), vec(*c1)
        self.period, self.depth = period, depth

    def __call__(self, u, v, a, b):
        s = np.clip(0.5 + 0.25 * (u / a + v / b), 0.0, 1.0)
        w = 2.0 * math.pi / self.period
        m = 1.0 - self.depth * (0.5 + 0.5 * np.sin(w * u) * np.sin(w * v))
        return lerp3(self.c0, self.c1, s) * m

    def to_json(self):
        return {"type": "waves", "colour0": plist(self.c0), "colour1": plist(self.c1),
                "period": self.period, "depth": self.depth}


class LogTexture:
    """Gradient and stripes in log10 of the distance along u (wide depth)."""

    def __init__(self, c0, c1, decades=(-2.0, 6.0), stripes_per_decade=3.0):
        self.c0, self.c1 = vec(*c0), vec(*c1)
        self.decades = decades
        self.spd = stripes_per_decade

    def __call__(self, u, v, a, b):
        lu = np.log10(np.maximum(u, 1e-4))
        lo, hi = self.decades
        s = np.clip((lu - lo) / (hi - lo), 0.0, 1.0)
        m = 0.75 + 0.25 * np.sin(2.0 * math.pi * self.spd * lu)
        return lerp3(self.c0, self.c1, s) * m

    def to_json(self):
        return {"type": "log_stripes", "colour0": plist(self.c0), "colour1": plist(self.c1),
                "decades": list(self.decades), "stripes_per_decade": self.spd}


class SphereTexture:
    """Gradient along the world up axis, longitude bands."""

    def __init__(self, c0, c1, bands=8, depth=0.3):
        self.c0, self.c1 = vec(*c0), vec(*c1)
        self.bands, self.depth = bands, depth

    def __call__(self, n):
        s = 0.5 + 0.5 * n[1]
        lon = np.arctan2(n[2], n[0])
        m = 1.0 - self.depth * (0.5 + 0.5 * np.cos(self.bands * lon))
        return lerp3(self.c0, self.c1, s) * m

    def to_json(self):
        return {"type": "sphere_bands", "colour0": plist(self.c0), "colour1": plist(self.c1),
                "bands": self.bands, "depth": self.depth}


# --------------------------------------------------------------------------
# Primitives.  intersect(orig, D, tm) -> t (inf on miss); shade(P, idx, tm) -> rgb
# --------------------------------------------------------------------------

class Plane:
    """Bounded plane: a rectangle |u|<=a, |v|<=b around point + offset, or a
    disc of radius `radius`, or unbounded (a = b = None).  u, v are measured
    along e1 = normalize(up x n) (horizontal) and e2 = n x e1.  A disc may move:
    its centre at time t is point + velocity * t."""

    def __init__(self, name, point, normal, texture, opacity=1.0, half_size=None,
                 radius=None, velocity=None, e1_hint=(0.0, 1.0, 0.0), clip_cam=None,
                 clip_rect_px=None, tex_size=(1.0, 1.0)):
        self.name = name
        self.point = vec(*point)
        self.normal = normalize(normal)
        e1 = np.cross(vec(*e1_hint), self.normal)
        if np.linalg.norm(e1) < 1e-6:
            e1 = np.cross(vec(1.0, 0.0, 0.0), self.normal)
        self.e1 = normalize(e1)
        self.e2 = np.cross(self.normal, self.e1)
        self.texture = texture
        self.opacity = float(opacity)
        self.half_size = half_size
        self.radius = radius
        self.velocity = None if velocity is None else vec(*velocity)
        # optional screen-space bound: only rays of clip_cam (a perspective camera)
        # whose pixel position lies in [x0, x1) x [y0, y1) hit the plane
        self.clip_cam = clip_cam
        self.clip_rect_px = clip_rect_px
        self.tex_size = tex_size

    def centre(self, tm):
        """(3,) centre, or (3, N) for an array of times."""
        if self.velocity is None or tm is None:
            return self.point
        tm = np.asarray(tm, dtype=np.float64)
        if tm.ndim == 0:
            return self.point + self.velocity * float(tm)
        return col(self.point) + col(self.velocity) * np.ravel(tm)[None, :]

    def intersect(self, orig, D, tm=None):
        c = self.centre(tm)
        w = (c - orig) if (np.ndim(c) == 1 and np.ndim(orig) == 1) else (col(c) - col(orig))
        denom = dot3(self.normal, D)
        num = dot3(self.normal, w)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / denom
        ok = np.isfinite(t) & (t > TMIN)
        t = np.where(ok, t, 0.0)
        u = t * dot3(self.e1, D) - dot3(self.e1, w)
        v = t * dot3(self.e2, D) - dot3(self.e2, w)
        if self.radius is not None:
            ok &= u * u + v * v <= self.radius ** 2
        elif self.half_size is not None:
            a, b = self.half_size
            ok &= (np.abs(u) <= a) & (np.abs(v) <= b)
        if self.clip_rect_px is not None:
            cam = self.clip_cam
            dz = dot3(cam.forward, D)
            px = (dot3(cam.right, D) / dz / cam.tx + 1.0) * (0.5 * cam.width)
            py = (1.0 - dot3(cam.up, D) / dz / cam.ty) * (0.5 * cam.height)
            x0, y0, x1, y1 = self.clip_rect_px
            ok &= (px >= x0) & (px < x1) & (py >= y0) & (py < y1)
        return np.where(ok, t, INF)

    def shade(self, P, tm=None):
        rel = P - col(self.centre(tm))
        u = dot3(self.e1, rel)
        v = dot3(self.e2, rel)
        if self.radius is not None:
            a = b = self.radius
        elif self.half_size is not None:
            a, b = self.half_size
        else:
            a, b = self.tex_size
        return self.texture(u, v, a, b)

    def to_json(self):
        d = {"name": self.name, "type": "disc" if self.radius is not None else "plane",
             "point": plist(self.point), "normal": plist(self.normal),
             "axis_u": plist(self.e1), "axis_v": plist(self.e2),
             "opacity": self.opacity, "texture": self.texture.to_json()}
        if self.radius is not None:
            d["radius"] = self.radius
        elif self.half_size is not None:
            d["half_size_uv"] = list(self.half_size)
        if self.velocity is not None:
            d["velocity_per_frame"] = plist(self.velocity)
        if self.clip_rect_px is not None:
            d["clip_rect_px"] = list(self.clip_rect_px)
            d["tex_size_uv"] = plist(self.tex_size)
        return d


class Sphere:
    def __init__(self, name, centre, radius, texture, opacity=1.0):
        self.name = name
        self.centre = vec(*centre)
        self.radius = float(radius)
        self.texture = texture
        self.opacity = float(opacity)

    def intersect(self, orig, D, tm=None):
        oc = (orig - self.centre) if np.ndim(orig) == 1 else (orig - col(self.centre))
        a = dot3(D, D)
        b = dot3(oc, D)
        c = dot3(oc, oc) - self.radius ** 2
        disc = b * b - a * c
        hit = disc >= 0.0
        sq = np.sqrt(np.where(hit, disc, 0.0))
        t0 = (-b - sq) / a
        t1 = (-b + sq) / a
        t = np.where(t0 > TMIN, t0, t1)
        return np.where(hit & (t > TMIN), t, INF)

    def shade(self, P, tm=None):
        n = (P - col(self.centre)) / self.radius
        return self.texture(n)

    def to_json(self):
        return {"name": self.name, "type": "sphere", "centre": plist(self.centre),
                "radius": self.radius, "opacity": self.opacity,
                "texture": self.texture.to_json()}


# --------------------------------------------------------------------------
# Sampling and reduction
# --------------------------------------------------------------------------

def trace_layer(prims, orig, D, tm=None):
    """Nearest hit of a layer (list of primitives).

    Returns t (N,) (inf = miss), a (N,) = opacity where hit else 0,
    rgb (N, 3) surface colour (not premultiplied; 0 on miss).
    """
    n = D.shape[1] if np.ndim(D) == 2 else orig.shape[1]
    t_best = None
    which = np.zeros(n, dtype=np.int64)
    for k, p in enumerate(prims):
        t = p.intersect(orig, D, tm)
        if t_best is None:
            t_best = t
        else:
            closer = t < t_best
            t_best = np.where(closer, t, t_best)
            which[closer] = k
    rgb = np.zeros((3, n))
    a = np.zeros(n)
    hit = np.isfinite(t_best)
    for k, p in enumerate(prims):
        idx = np.nonzero(hit & (which == k))[0]
        if idx.size == 0:
            continue
        Oi = orig if np.ndim(orig) == 1 else orig[:, idx]
        Di = D if np.ndim(D) == 1 else D[:, idx]
        P = col(Oi) + t_best[idx][None, :] * col(Di)
        tk = np.ravel(tm)[idx] if (tm is not None and np.ndim(tm) > 0) else tm
        rgb[:, idx] = p.shade(P, tk)
        a[idx] = p.opacity
    return t_best, a, rgb


def merge_over(hits):
    """Per sub-sample: sort all layers' hits by z (stable: ties keep layer
    order) and composite front to back with `over`.

    hits: list of (t, a, rgb).  Returns t_min, alpha, premultiplied rgb."""
    # Layer k is seen through every layer j in front of it (t_j < t_k, or
    # t_j == t_k and j < k): weight_k = a_k * prod_j (1 - a_j).  Same result as
    # sorting and compositing front to back, without fancy indexing.
    K = len(hits)
    rgb = 0.0
    alpha = 0.0
    for k in range(K):
        tk, ak, ck = hits[k]
        w = ak.copy()
        for j in range(K):
            if j == k:
                continue
            tj, aj, _ = hits[j]
            front = (tj < tk) if j > k else (tj <= tk)
            w *= np.where(front, 1.0 - aj, 1.0)
        rgb = rgb + w[None, :] * ck
        alpha = alpha + w
    tmin = hits[0][0]
    for h in hits[1:]:
        tmin = np.minimum(tmin, h[0])
    return tmin, alpha, rgb


def reduce_pixels(t, a, rgb_premult, shape):
    """Box filter (mean) colour and alpha, closest filter (min) Z over the
    sub-samples with a > 0.  rgb_premult is already premultiplied."""
    rows, cols, ss = shape
    A = a.reshape(rows, cols, ss).mean(axis=2)
    RGB = rgb_premult.reshape(3, rows, cols, ss).mean(axis=3)
    Z = np.where(a > 0.0, t, INF).reshape(rows, cols, ss).min(axis=2)
    return A, RGB, Z


class Image:
    """A full-display-window RGBA+Z image accumulated band by band."""

    def __init__(self, w=WIDTH, h=HEIGHT):
        self.A = np.zeros((h, w))
        self.RGB = np.zeros((3, h, w))
        self.Z = np.full((h, w), INF)
        self.extra = {}

    def put(self, y0, y1, x0, x1, A, RGB, Z):
        self.A[y0:y1, x0:x1] = A
        self.RGB[:, y0:y1, x0:x1] = RGB
        self.Z[y0:y1, x0:x1] = Z


def render_scene(cam, layers, rect=None, tm=None, s=S, confused=False, band=BAND):
    """Render each layer (list of primitives) alone and the merged truth.

    Returns (list of layer Images, truth Image, confused mask or None)."""
    x0, y0, x1, y1 = rect if rect is not None else (0, 0, cam.width, cam.height)
    imgs = [Image(cam.width, cam.height) for _ in layers]
    truth = Image(cam.width, cam.height)
    mask = np.zeros((cam.height, cam.width)) if confused else None
    for by in range(y0, y1, band):
        by1 = min(by + band, y1)
        px, py = subsample_positions(x0, by, x1, by1, s)
        shape = px.shape
        orig, D = cam.rays(px, py)
        hits = [trace_layer(prims, orig, D, tm) for prims in layers]
        for img, (t, a, rgb) in zip(imgs, hits, strict=True):
            img.put(by, by1, x0, x1, *reduce_pixels(t, a, rgb * a[None, :], shape))
        tt, ta, trgb = merge_over(hits)
        truth.put(by, by1, x0, x1, *reduce_pixels(tt, ta, trgb, shape))
        if confused:
            mask[by:by1, x0:x1] = confused_mask(hits, shape)
    return imgs, truth, mask


def confused_mask(hits, shape):
    """1 where, for some pair of layers, the sub-samples covered by both do not
    all have the same front-most layer (the layers cross in depth inside the
    pixel); 0 elsewhere."""
    rows, cols, ss = shape
    out = np.zeros((rows, cols), dtype=bool)
    for i in range(len(hits)):
        for j in range(i + 1, len(hits)):
            ti, ai, _ = hits[i]
            tj, aj, _ = hits[j]
            both = (ai > 0) & (aj > 0)
            i_front = (both & (ti < tj)).reshape(rows, cols, ss).any(axis=2)
            j_front = (both & (tj < ti)).reshape(rows, cols, ss).any(axis=2)
            out |= i_front & j_front
    return out.astype(np.float64)


# --------------------------------------------------------------------------
# EXR writing
# --------------------------------------------------------------------------

def data_window(nonempty, margin=1):
    """Bounding box (x0, y0, x1, y1 inclusive) of the non-empty pixels plus a
    margin, clipped to the display window.  An all-empty image gets a 1x1
    window at the origin."""
    h, w = nonempty.shape
    ys, xs = np.nonzero(nonempty)
    if ys.size == 0:
        return (0, 0, 0, 0)
    return (max(int(xs.min()) - margin, 0), max(int(ys.min()) - margin, 0),
            min(int(xs.max()) + margin, w - 1), min(int(ys.max()) + margin, h - 1))


def write_exr(path, channels, window=None, cam=None, extra_attrs=None):
    """channels: {name: (full-display (H, W) array, 'half'|'float')}."""
    first = next(iter(channels.values()))[0]
    h, w = first.shape
    if window is None:
        window = (0, 0, w - 1, h - 1)
    x0, y0, x1, y1 = window
    chans = {}
    for name, (arr, kind) in channels.items():
        dt = np.float16 if kind == "half" else np.float32
        chans[name] = np.ascontiguousarray(arr[y0:y1 + 1, x0:x1 + 1].astype(dt))
    header = {"compression": OpenEXR.ZIP_COMPRESSION,
              "type": OpenEXR.scanlineimage,
              "dataWindow": (np.array([x0, y0], dtype=np.int32), np.array([x1, y1], dtype=np.int32)),
              "displayWindow": (np.array([0, 0], dtype=np.int32), np.array([w - 1, h - 1], dtype=np.int32))}
    if cam is not None:
        header["worldToCamera"] = cam.world_to_camera.astype(np.float32)
        header["worldToNDC"] = cam.world_to_ndc.astype(np.float32)
    if extra_attrs:
        header.update(extra_attrs)
    tmp = path + ".tmp.exr"
    with OpenEXR.File(header, chans) as f:
        f.write(tmp)
    os.replace(tmp, path)


def rgbaz_channels(img):
    return {"R": (img.RGB[0], "half"), "G": (img.RGB[1], "half"),
            "B": (img.RGB[2], "half"), "A": (img.A, "half"),
            "Z": (img.Z, "float")}


def nonempty_of(img):
    return (img.A > 0) | np.isfinite(img.Z) | np.any(img.RGB != 0, axis=0)


def write_layer(path, img, cam, full=False, extra=None):
    win = None if full else data_window(nonempty_of(img))
    ch = rgbaz_channels(img)
    if extra:
        ch.update(extra)
    write_exr(path, ch, win, cam)


def write_mask(path, mask, cam=None):
    m = mask.astype(np.float64)
    write_exr(path, {"R": (m, "half"), "G": (m, "half"), "B": (m, "half"), "A": (m, "half")},
              None, cam)


def _compact_lists(m):
    return "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]"


def dumps_json(obj):
    """Indented JSON with lists of numbers kept on one line."""
    text = json.dumps(obj, indent=2, allow_nan=False)
    return re.sub(r"\[\s*([-+0-9.eE,\s]+?)\s*\]", _compact_lists, text) + "\n"


def write_json(path, obj):
    with open(path + ".tmp", "w") as f:
        f.write(dumps_json(obj))
    os.replace(path + ".tmp", path)


# --------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------

def main_camera():
    return Camera(position=(0.6, 1.0, -6.0), look_at=(0.0, 0.3, 0.0), fov_x_deg=40.0)


def common_json(name, description, operator, kind, layers, cam, order, s=S):
    return {"name": name, "description": description, "operator": operator, "kind": kind,
            "layers": layers, "layer_order": order, "truth": "truth.exr",
            "resolution": [WIDTH, HEIGHT],
            "sampling": {"subsamples_per_axis": s, "pattern": "stratified-jitter",
                         "seed": SEED, "filter": "box", "z_filter": "closest"},
            "camera": cam.to_json()}


def layer_stats(imgs, names):
    out = {}
    for img, n in zip(imgs, names, strict=True):
        zf = img.Z[np.isfinite(img.Z)]
        out[n] = {"z_min": float(np.float32(zf.min())) if zf.size else None,
                  "z_max": float(np.float32(zf.max())) if zf.size else None,
                  "covered_pixels": int((img.A > 0).sum())}
    return out


def render_tiles(cam, n_layers, tiles, confused):
    """render_scene over disjoint pixel rectangles, each with its own primitives
    (tiles: list of (rect, per-layer primitive lists)); pixels outside every
    rectangle are empty."""
    imgs = [Image(cam.width, cam.height) for _ in range(n_layers)]
    truth = Image(cam.width, cam.height)
    mask = np.zeros((cam.height, cam.width)) if confused else None
    for rect, layers in tiles:
        x0, y0, x1, y1 = rect
        ti, tt, tm = render_scene(cam, layers, rect=rect, confused=confused)
        sl = (slice(y0, y1), slice(x0, x1))
        for dst, src in zip(imgs + [truth], ti + [tt], strict=True):
            dst.A[sl] = src.A[sl]
            dst.RGB[(slice(None),) + sl] = src.RGB[(slice(None),) + sl]
            dst.Z[sl] = src.Z[sl]
        if confused:
            mask[sl] = tm[sl]
    return imgs, truth, mask


def comp_scene(out, name, description, cam, layer_prims, kind="intersecting",
               operator="comp", order="none", extra_json=None, confused=True, tiles=None):
    d = os.path.join(out, name)
    os.makedirs(d, exist_ok=True)
    if tiles is None:
        imgs, truth, mask = render_scene(cam, [[p] if not isinstance(p, list) else p
                                               for p in layer_prims], confused=confused)
    else:
        imgs, truth, mask = render_tiles(cam, len(layer_prims), tiles, confused)
    names = [f"layer{i}.exr" for i in range(len(imgs))]
    for img, n in zip(imgs, names, strict=True):
        write_layer(os.path.join(d, n), img, cam)
    write_layer(os.path.join(d, "truth.exr"), truth, cam, full=True)
    js = common_json(name, description, operator, kind, names, cam, order)
    objs = []
    for n, p in zip(names, layer_prims, strict=True):
        for q in (p if isinstance(p, list) else [p]):
            o = q.to_json()
            o["layer"] = n
            objs.append(o)
    js["objects"] = objs
    js["layer_stats"] = layer_stats(imgs, names)
    if mask is not None:
        write_mask(os.path.join(d, "mask_confused.exr"), mask, cam)
        js["masks"] = {"confused": "mask_confused.exr"}
        js["confused_pixels"] = int(mask.sum())
    if extra_json:
        js.update(extra_json)
    write_json(os.path.join(d, "scene.json"), js)
    return imgs, truth, mask


def scene_crossing_planes(out):
    cam = main_camera()
    c = vec(0.0, 0.3, 0.0)
    a = Plane("plane_a", c + cam.right * -0.25 + cam.up * 0.2, vec(0.6, -0.6, -1.0),
              WavesTexture((0.9, 0.25, 0.1), (0.95, 0.85, 0.2), period=0.6), half_size=(1.55, 1.4))
    b = Plane("plane_b", c + cam.right * 0.25 - cam.up * 0.2, vec(-0.6, 0.6, -1.0),
              WavesTexture((0.1, 0.3, 0.9), (0.2, 0.9, 0.8), period=0.45), half_size=(1.45, 1.5))
    # move the quads' centres back onto their planes
    for p in (a, b):
        p.point = p.point - np.dot(p.point - c, p.normal) * p.normal
    comp_scene(out, "crossing_planes",
               "Two tilted opaque textured quads intersecting along a diagonal line through "
               "the frame centre; many confused pixels along the line.", cam, [a, b])


def scene_sphere_plane(out):
    cam = main_camera()
    sph = Sphere("sphere", (0.1, 0.35, 0.1), 1.05,
                 SphereTexture((0.15, 0.6, 0.2), (0.95, 0.95, 0.4), bands=10))
    n = normalize(vec(0.25, 1.0, -0.55))
    p0 = vec(0.0, 0.15, 0.0)
    pl = Plane("plane", p0, n, WavesTexture((0.55, 0.2, 0.6), (0.95, 0.6, 0.3), period=0.5),
               half_size=(1.9, 1.8))
    comp_scene(out, "sphere_plane",
               "An opaque banded sphere sunk part way through a tilted opaque textured quad; "
               "the intersection is a curve (a circle on the plane).", cam, [sph, pl])


def scene_translucent(out):
    cam = main_camera()
    sph = Sphere("sphere", (0.15, 0.3, 0.2), 1.0,
                 SphereTexture((0.85, 0.35, 0.1), (0.95, 0.9, 0.75), bands=6))
    pl = Plane("translucent_plane", (0.0, 0.3, 0.0), vec(-0.75, 0.3, -1.0),
               WavesTexture((0.1, 0.45, 0.95), (0.6, 0.95, 0.95), period=0.55),
               opacity=0.5, half_size=(1.5, 1.4))
    comp_scene(out, "translucent",
               "A translucent (opacity 0.5) textured quad cutting through an opaque banded "
               "sphere.", cam, [pl, sph])


def scene_silhouettes(out):
    cam = main_camera()
    s0 = Sphere("front_sphere", (0.55, 0.75, -2.2), 0.42,
                SphereTexture((0.9, 0.2, 0.2), (1.0, 0.85, 0.6), bands=6))
    d1 = Plane("middle_disc", (-0.25, 0.35, 0.0), vec(0.3, -0.2, -1.0),
               WavesTexture((0.2, 0.8, 0.3), (0.9, 0.95, 0.3), period=0.4), radius=0.95)
    s2 = Sphere("back_sphere", (0.6, -0.2, 2.5), 1.35,
                SphereTexture((0.15, 0.25, 0.8), (0.7, 0.8, 1.0), bands=12))
    imgs, truth, _ = comp_scene(out, "silhouettes",
                                "Two spheres and a disc, disjoint in depth (front to back: small "
                                "sphere, disc, large sphere), overlapping on screen over an empty "
                                "background; anti-aliased edges.", cam, [s0, d1, s2],
                                kind="disjoint", operator="over", order="front-to-back",
                                confused=False)
    for k in range(len(imgs) - 1):  # the stack really is disjoint in depth
        zmax = imgs[k].Z[np.isfinite(imgs[k].Z)].max() + 0.5
        zmin = imgs[k + 1].Z[np.isfinite(imgs[k + 1].Z)].min()
        assert zmax < zmin, "silhouettes: layers not disjoint in depth"


def scene_near_coplanar(out):
    cam = main_camera()
    c = vec(0.0, 0.3, 0.0)
    na = normalize(vec(0.35, 0.25, -1.0))
    diag = cam.right + cam.up
    axis = normalize(diag - np.dot(diag, na) * na)     # in plane A, screen diagonal
    angle = 2.5e-3
    nb = rotate(na, axis, angle)
    a = Plane("plane_a", c, na, WavesTexture((0.95, 0.45, 0.1), (0.9, 0.9, 0.3), period=0.5),
              half_size=(1.45, 1.4))
    b = Plane("plane_b", c, nb, WavesTexture((0.2, 0.25, 0.95), (0.3, 0.85, 0.95), period=0.7),
              half_size=(1.4, 1.45))
    a.point = c + (-0.15) * a.e1 + 0.1 * a.e2
    b.point = c + 0.15 * b.e1 - 0.1 * b.e2
    _, _, mask = comp_scene(out, "near_coplanar",
                            f"Two textured quads crossing at a very small angle ({angle:.1e} rad) along "
                            "the screen diagonal: their depth difference is at most ~1e-3 of the "
                            "depth across the frame, far less than one pixel's depth change.",
                            cam, [a, b], extra_json={"crossing_angle_rad": angle})


WIDE_SCALES = (1.0e-2, 0.3, 10.0, 300.0, 1.0e4, 1.0e6)


def scene_wide_depth(out):
    """Six tiles on screen, each a pair of crossing planes at its own depth
    scale, 1e-2 .. 1e6.  (A single plane cannot span that range at pixel
    resolution: 1/z is affine in screen space, so the pixel next to a plane's
    horizon is only ~W times farther than the frame edge.)"""
    cam = main_camera()
    tiles = []
    cols_px = (4, 44, 84, 124)            # tiles of a row touch; rows are apart
    rows_px = ((16, 58), (70, 112))
    k = 0
    for r in range(2):
        for c in range(3):
            tiles.append((cols_px[c], rows_px[r][0], cols_px[c + 1], rows_px[r][1], WIDE_SCALES[k]))
            k += 1
    layer_a, layer_b = [], []
    for k, (x0, y0, x1, y1, sc) in enumerate(tiles):
        cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
        sx = (2.0 * cx / WIDTH - 1.0) * cam.tx
        sy = (1.0 - 2.0 * cy / HEIGHT) * cam.ty
        centre = cam.position + sc * (vec(sx, sy, 1.0) @ cam.R.T)
        th = 0.7 * k
        tilt = vec(math.cos(th), math.sin(th), 0.0) * 0.55
        na = vec(tilt[0], tilt[1], -1.0) @ cam.R.T
        nb = vec(-tilt[1], tilt[0], -1.0) @ cam.R.T     # tilted at right angles to na
        size = sc * 0.15
        ta = WavesTexture((0.95, 0.5, 0.1), (0.95, 0.9, 0.35), period=size * 0.9)
        tb = WavesTexture((0.15, 0.3, 0.95), (0.35, 0.9, 0.85), period=size * 0.7)
        layer_a.append(Plane(f"tile{k}_a", centre, na, ta, clip_cam=cam,
                             clip_rect_px=(x0, y0, x1 - 3, y1), tex_size=(size, size)))
        layer_b.append(Plane(f"tile{k}_b", centre, nb, tb, clip_cam=cam,
                             clip_rect_px=(x0 + 3, y0, x1, y1 - 3), tex_size=(size, size)))
    comp_scene(out, "wide_depth",
               "Six screen tiles (3 x 2, left to right, top to bottom; the tiles of a row touch), "
               "each a pair of crossing "
               "opaque textured planes centred at camera depth {}: one layer holds all the 'a' "
               "planes, the other all the 'b' planes, so neighbouring tiles of a layer differ in "
               "depth by factors of 30 to 100 and the whole stack spans 1e-2 .. 1e6."
               .format(", ".join(f"{s:g}" for s in WIDE_SCALES)),
               cam, [layer_a, layer_b],
               tiles=[((t[0], t[1], t[2], t[3]), [[pa], [pb]])
                      for t, pa, pb in zip(tiles, layer_a, layer_b, strict=True)],
               extra_json={"tile_depths": list(WIDE_SCALES),
                           "tiles_px": [list(t[:4]) for t in tiles]})


# --- motion ---------------------------------------------------------------

N_SUB = 64
TIME_GROUPS = 32            # truth: each spatial sub-sample is seen at 32 times


def disc_rect(cam, disc, t0, t1, margin=2):
    """Pixel rectangle [x0,x1)x[y0,y1) containing the disc during [t0, t1]."""
    xs, ys = [], []
    for t in (t0, t1):
        c = disc.centre(np.float64(t))
        cx, cy, cz = cam.project(c)
        rpx = disc.radius / cam.pixel_size_at(cz[0])
        xs += [cx[0] - rpx, cx[0] + rpx]
        ys += [cy[0] - rpx, cy[0] + rpx]
    x0 = max(int(math.floor(min(xs))) - margin, 0)
    y0 = max(int(math.floor(min(ys))) - margin, 0)
    x1 = min(int(math.ceil(max(xs))) + margin + 1, cam.width)
    y1 = min(int(math.ceil(max(ys))) + margin + 1, cam.height)
    return x0, y0, x1, y1


def scene_moving_disc(out):
    name = "moving_disc"
    d = os.path.join(out, name)
    os.makedirs(d, exist_ok=True)
    cam = main_camera()
    bg = Plane("background", (0.0, 0.2, 1.0), vec(0.2, 0.15, -1.0),
               WavesTexture((0.25, 0.3, 0.55), (0.85, 0.75, 0.4), period=0.5, depth=0.4),
               half_size=(2.2, 1.7))
    # disc facing the camera at camera depth z_d, centre at shutter centre near (64, 62) px
    z_d = 4.0
    px_size = cam.pixel_size_at(z_d)
    radius_px = 5.0
    motion_px = vec(60.0, 20.0)                       # (u right, v down) per frame
    c_mid_px = vec(64.0, 62.0)
    sx = (2.0 * c_mid_px[0] / WIDTH - 1.0) * cam.tx * z_d
    sy = (1.0 - 2.0 * c_mid_px[1] / HEIGHT) * cam.ty * z_d
    c_mid = cam.position + vec(sx, sy, z_d) @ cam.R.T
    vel = (cam.right * motion_px[0] - cam.up * motion_px[1]) * px_size
    c0 = c_mid - 0.5 * vel
    disc = Plane("moving_disc", c0, -cam.forward,
                 _DiscTexture((1.0, 0.9, 0.2), (0.9, 0.15, 0.35)),
                 radius=radius_px * px_size, velocity=vel, e1_hint=cam.up)

    # static background, rendered once
    (static,), _, _ = render_scene(cam, [[bg]])
    write_layer(os.path.join(d, "static.exr"), static, cam)

    # sub-frames: the moving object alone at the centres of 64 equal slices of [0, 1)
    sub_json = []
    sub_imgs = []
    for k in range(N_SUB):
        t = (k + 0.5) / N_SUB
        rect = disc_rect(cam, disc, t, t)
        (img,), _, _ = render_scene(cam, [[disc]], rect=rect, tm=np.float64(t))
        fn = f"sub.{k + 1:04d}.exr"
        write_layer(os.path.join(d, fn), img, cam)
        sub_imgs.append(img)
        sub_json.append({"file": fn, "time": t, "weight": 1.0 / N_SUB})

    # centre frame with motion vectors
    (frame,), _, _ = render_scene(cam, [[disc]], rect=disc_rect(cam, disc, 0.5, 0.5),
                                  tm=np.float64(0.5))
    p_a = cam.project(disc.centre(np.float64(0.0)))
    p_b = cam.project(disc.centre(np.float64(1.0)))
    mu, mv = float(p_b[0][0] - p_a[0][0]), float(p_b[1][0] - p_a[1][0])
    cov = frame.A > 0
    mot = {"motion.u": (np.where(cov, mu, 0.0), "float"), "motion.v": (np.where(cov, mv, 0.0), "float")}
    write_layer(os.path.join(d, "frame.exr"), frame, cam, extra=mot)

    # truth: space-time supersampling inside the swept rectangle.  Each spatial
    # sub-sample (the same positions as static.exr) is evaluated at
    # TIME_GROUPS jittered times, one in each 1/TIME_GROUPS of the shutter;
    # per pixel a permutation spreads the times so that the pixel's
    # S*S*TIME_GROUPS times fall one in each stratum of the shutter.
    x0, y0, x1, y1 = disc_rect(cam, disc, 0.0, 1.0, margin=3)
    truth = Image()
    moving = Image()
    truth.A[:] = static.A
    truth.RGB[:] = static.RGB
    truth.Z[:] = static.Z
    px, py = subsample_positions(x0, y0, x1, y1, S)
    shape = px.shape
    rows, cols, ss = shape
    orig, D = cam.rays(px, py)
    tb, ab, rgbb = trace_layer([bg], orig, D)
    assert z_d < tb.min(), "moving disc must be in front of the background"
    D4 = D.reshape(3, rows, cols, ss)
    ys = np.arange(y0, y1)[:, None, None]
    xs = np.arange(x0, x1)[None, :, None]
    kk = np.arange(ss)[None, None, :]
    pix = (ys + 4096) * 65536 + (xs + 4096)
    offs = (hash_unit(pix, 7777) * ss).astype(np.int64)
    sigma = (kk * 73 + offs) % ss                           # bijection of 0..ss-1
    n_strata = ss * TIME_GROUPS
    sumA = np.zeros(shape)                  # sum over times of disc alpha
    sumC = np.zeros((3,) + shape)           # sum over times of disc alpha * colour
    zmin_m = np.full(shape, INF)
    for g in range(TIME_GROUPS):
        gx0, gy0, gx1, gy1 = disc_rect(cam, disc, g / TIME_GROUPS, (g + 1) / TIME_GROUPS, margin=1)
        gx0, gy0 = max(gx0, x0) - x0, max(gy0, y0) - y0
        gx1, gy1 = min(gx1, x1) - x0, min(gy1, y1) - y0
        if gx1 <= gx0 or gy1 <= gy0:
            continue
        blk = (slice(gy0, gy1), slice(gx0, gx1), slice(None))
        jit = hash_unit(pix[gy0:gy1, gx0:gx1], kk, 100 + g)
        tm = ((sigma[blk] + ss * g + jit) / n_strata).ravel()
        Dg = D4[(slice(None),) + blk].reshape(3, -1)
        td, ad, rgbd = trace_layer([disc], orig, Dg, tm)
        bshape = jit.shape
        sumA[blk] += ad.reshape(bshape)
        sumC[(slice(None),) + blk] += (ad[None, :] * rgbd).reshape((3,) + bshape)
        zmin_m[blk] = np.minimum(zmin_m[blk], np.where(ad > 0, td, INF).reshape(bshape))
    G = float(TIME_GROUPS)
    sumA = sumA.ravel()
    sumC = sumC.reshape(3, -1)
    mA, mRGB, mZ = reduce_pixels(zmin_m.ravel(), sumA / G, sumC / G, shape)
    moving.put(y0, y1, x0, x1, mA, mRGB, mZ)
    # the disc is always in front: over per (sub-sample, time), summed over times
    t_alpha = (sumA + (G - sumA) * ab) / G
    t_rgb = (sumC + (G - sumA)[None, :] * (ab[None, :] * rgbb)) / G
    tA, tRGB, _ = reduce_pixels(tb, t_alpha, t_rgb, shape)
    passes = np.zeros((HEIGHT, WIDTH), dtype=bool)
    passes[y0:y1, x0:x1] = mA > 0
    for img in sub_imgs:
        passes |= img.A > 0
    sl = (slice(y0, y1), slice(x0, x1))
    sel = passes[sl]
    truth.A[sl] = np.where(sel, tA, static.A[sl])
    truth.RGB[(slice(None),) + sl] = np.where(sel[None], tRGB, static.RGB[(slice(None),) + sl])
    truth.Z[sl] = np.minimum(static.Z[sl], moving.Z[sl])
    write_layer(os.path.join(d, "truth.exr"), truth, cam, full=True)
    write_layer(os.path.join(d, "truth_moving_only.exr"), moving, cam)
    write_mask(os.path.join(d, "mask_moving.exr"), passes, cam)

    js = common_json(name, f"A small disc (radius {radius_px:.0f} px) facing the camera moves "
                     f"{motion_px[0]:.0f} px right and {motion_px[1]:.0f} px down during a "
                     "360-degree box shutter [0, 1) over a static textured background; 64 "
                     "sub-frames of the disc alone, the background once, and the densely "
                     "time-integrated truth.",
                     "blur", "motion", ["frame.exr", "static.exr"], cam, "front-to-back")
    js.update({
        "static": "static.exr",
        "frame": "frame.exr",
        "frame_time": 0.5,
        "subframes": sub_json,
        "shutter": {"open": 0.0, "close": 1.0, "type": "box", "degrees": 360,
                    "subframe_times": f"centres of {N_SUB} equal slices of [open, close)"},
        "truth_moving_only": "truth_moving_only.exr",
        "masks": {"moving": "mask_moving.exr"},
        "motion_vectors": {"file": "frame.exr", "channels": ["motion.u", "motion.v"],
                           "units": "pixels per frame (displacement over the whole shutter)",
                           "u": mu, "v": mv,
                           "convention": "u to the right (+x pixels), v down the rows (+y pixels); "
                                         "position(t) = position(frame_time) + (t - frame_time) * (u, v)"},
        "disc": {"radius_px": radius_px, "depth_camera_z": z_d,
                 "centre_px_at_time_0": plist(p_a[0].tolist() + p_a[1].tolist()),
                 "centre_px_at_time_1": plist(p_b[0].tolist() + p_b[1].tolist())},
        "truth_sampling": {"spatial_subsamples_per_axis": S, "time_strata_per_pixel": n_strata,
                           "times_per_spatial_subsample": TIME_GROUPS,
                           "note": "each spatial sub-sample is evaluated at 32 jittered times, one "
                                   "in each 1/32 of the shutter; per pixel the 8192 times are one "
                                   "per stratum of 1/8192. Outside mask_moving truth == static."},
        "objects": [dict(bg.to_json(), layer="static.exr"), dict(disc.to_json(), layer="sub.*.exr")],
    })
    write_json(os.path.join(d, "scene.json"), js)


class _DiscTexture:
    """Radial gradient with angular spokes, in the disc's own (moving) frame."""

    def __init__(self, c0, c1):
        self.c0, self.c1 = vec(*c0), vec(*c1)

    def __call__(self, u, v, a, b):
        r = np.sqrt(u * u + v * v) / a
        s = np.clip(r, 0.0, 1.0)
        m = 0.8 + 0.2 * np.cos(5.0 * np.arctan2(v, u))
        return lerp3(self.c0, self.c1, s) * m

    def to_json(self):
        return {"type": "disc_radial_spokes", "colour0": plist(self.c0), "colour1": plist(self.c1)}


# --- shadows --------------------------------------------------------------

SHADOW_OPACITY = 0.7
GROUND_HALF = (2.8, 3.4)        # ground quad half sizes along world x and z
GROUND_CZ = 0.6                 # ground quad centre z


def shadow_scene(out, name, light_dir, description):
    d = os.path.join(out, name)
    os.makedirs(d, exist_ok=True)
    cam = Camera(position=(0.7, 2.1, -5.0), look_at=(0.0, 0.6, 0.2), fov_x_deg=40.0)
    sphere = Sphere("caster_sphere", (0.0, 1.3, 0.3), 0.75,
                    SphereTexture((0.8, 0.3, 0.15), (1.0, 0.9, 0.5), bands=8))
    gx, gz = GROUND_HALF
    ground = Plane("ground", (0.0, 0.0, GROUND_CZ), vec(0.0, 1.0, 0.0),
                   WavesTexture((0.35, 0.55, 0.3), (0.8, 0.8, 0.55), period=0.7, depth=0.3),
                   half_size=(gx, gz), e1_hint=(0.0, 0.0, 1.0))
    L = normalize(light_dir)                        # direction of travel of the light
    to_light = -L

    # light camera: orthographic, looking along L, centred on the sphere
    dist = 6.0
    up_hint = vec(0.0, 0.0, 1.0) if abs(L[2]) < 0.9 else vec(0.0, 1.0, 0.0)
    lcam = Camera(position=sphere.centre - L * dist, look_at=sphere.centre, up=up_hint,
                  ortho_half_width=1.5 * sphere.radius, name="light")

    imgs_shadow = [Image(), Image()]
    truth = Image()
    shadow = Image()
    for by in range(0, HEIGHT, BAND):
        by1 = min(by + BAND, HEIGHT)
        px, py = subsample_positions(0, by, WIDTH, by1, S)
        shape = px.shape
        orig, D = cam.rays(px, py)
        hs = trace_layer([sphere], orig, D)
        hg = trace_layer([ground], orig, D)
        for img, (t, a, rgb) in zip(imgs_shadow, (hs, hg), strict=True):
            img.put(by, by1, 0, WIDTH, *reduce_pixels(t, a, rgb * a[None, :], shape))
        tg, ag, rgbg = hg
        gi = np.nonzero(ag > 0)[0]
        shadowed = np.zeros(tg.shape[0])
        if gi.size:
            P = col(orig) + tg[gi][None, :] * D[:, gi]
            ts = sphere.intersect(P, to_light)
            shadowed[gi] = np.isfinite(ts).astype(np.float64)
        sh_a = shadowed * ag
        sA, sRGB, _ = reduce_pixels(tg, sh_a, np.zeros((3, tg.shape[0])), shape)
        gZ = np.where(ag > 0, tg, INF).reshape(shape).min(axis=2)    # the receiver's closest Z
        shadow.put(by, by1, 0, WIDTH, sA, sRGB, np.where(sA > 0, gZ, INF))
        dark = rgbg * (1.0 - SHADOW_OPACITY * shadowed)[None, :]
        tt, ta, trgb = merge_over([hs, (tg, ag, dark)])
        truth.put(by, by1, 0, WIDTH, *reduce_pixels(tt, ta, trgb, shape))
    caster, grd = imgs_shadow
    write_layer(os.path.join(d, "caster.exr"), caster, cam)
    write_layer(os.path.join(d, "ground.exr"), grd, cam)
    write_layer(os.path.join(d, "shadow_truth.exr"), shadow, cam)
    write_layer(os.path.join(d, "truth.exr"), truth, cam, full=True)
    (lv,), _, _ = render_scene(lcam, [[sphere]])
    write_layer(os.path.join(d, "light_view.exr"), lv, lcam)

    # where the shadow of the sphere centre falls on the ground (y = 0)
    sc = sphere.centre + L * (sphere.centre[1] / -L[1])
    scx, scy, scz = cam.project(sc)
    js = common_json(name, description, "shadow", "shadow", ["caster.exr", "ground.exr"], cam,
                     "front-to-back")
    js.update({
        "caster": "caster.exr",
        "receiver": "ground.exr",
        "light_view": "light_view.exr",
        "shadow_truth": "shadow_truth.exr",
        "shadow_opacity": SHADOW_OPACITY,
        "light": {"type": "directional", "direction": plist(L),
                  "direction_meaning": "world-space direction of travel of the light (from the "
                                       "light towards the scene)",
                  "towards_light": plist(to_light)},
        "light_camera": lcam.to_json(),
        "ground_plane": {"point": [0.0, 0.0, 0.0], "normal": [0.0, 1.0, 0.0],
                         "extent_x": plist(ground.point[0] + np.array([-1, 1]) * gx),
                         "extent_z": plist(ground.point[2] + np.array([-1, 1]) * gz)},
        "shadow_of_sphere_centre": {"world": plist(sc), "pixel": plist([scx[0], scy[0]]),
                                    "camera_z": float(scz[0])},
        "truth_rule": "per sub-sample: ground_rgb * (1 - shadow_opacity * shadowed), then the "
                      "caster over it (depth sorted), box filtered",
        "shadow_truth_rule": "A = fraction of the pixel's S*S sub-samples that hit the ground and "
                             "whose ray towards the light hits the sphere; RGB = 0; Z = the "
                             "ground's (closest-filtered) Z, as in ground.exr, where A > 0, +inf "
                             "elsewhere",
        "objects": [dict(sphere.to_json(), layer="caster.exr"), dict(ground.to_json(), layer="ground.exr")],
    })
    write_json(os.path.join(d, "scene.json"), js)


def scene_shadow_sphere(out):
    shadow_scene(out, "shadow_sphere", vec(-0.35, -1.0, -0.8),
                 "An opaque sphere floating above a textured ground plane (world y = 0); a "
                 "directional light from behind and above the sphere throws its shadow towards "
                 "the camera.")


def scene_shadow_sphere_frontlight(out):
    cam = Camera(position=(0.7, 2.1, -5.0), look_at=(0.0, 0.6, 0.2), fov_x_deg=40.0)
    L = normalize(cam.forward + 0.12 * cam.right - 0.10 * cam.up)
    shadow_scene(out, "shadow_sphere_frontlight", L,
                 "As shadow_sphere, but the light travels nearly along the camera's view "
                 "direction, so the shadow lies mostly hidden behind the sphere and its visible "
                 "outline is close to the sphere's outline.")


# --- cards (billboards, seed A.5) ------------------------------------------
#
# A card is a textured quad: centre c, unit axes right r, up u (normal n = the
# side it is seen from), size W x H.  Texture position (s, t) in [0, 1]^2 has
# t = 0 along the top edge: the point is c + (s - 0.5) W r + (0.5 - t) H u.
# The texture is a continuous function: bilinear interpolation of the linear,
# premultiplied texels (texel centres at (i + 0.5) / w, clamped at the edges),
# the reconstruction `rgbaz card` magnifies with; the truth box-filters it
# over each pixel with the same 16 x 16 sub-samples as every other scene.

CARD_W, CARD_H = 128, 96          # frame of the card scenes


def card_axes(normal, up=(0.0, 1.0, 0.0), roll_deg=0.0):
    """Axes (r, u, n) of a card facing `normal`: up as close to `up` as possible, r = n x u
    (right as seen from the front), then turned counter-clockwise (seen from the front) by roll."""
    n = normalize(normal)
    up = vec(*up)
    u = normalize(up - np.dot(up, n) * n)
    r = np.cross(n, u)
    th = math.radians(roll_deg)
    r, u = math.cos(th) * r + math.sin(th) * u, math.cos(th) * u - math.sin(th) * r
    return r, u, n


class TexCard:
    """A textured quad; `texels` (h, w, 4) linear premultiplied RGBA, float64."""

    def __init__(self, name, centre, axes, size, texels):
        self.name = name
        self.centre = vec(*centre)
        self.right, self.up, self.normal = axes
        self.width, self.height = size
        self.texels = np.asarray(texels, dtype=np.float64)
        self.planes = [np.ascontiguousarray(self.texels[..., c]).ravel() for c in range(4)]

    def corner(self):
        return self.centre - 0.5 * self.width * self.right + 0.5 * self.height * self.up

    def hit(self, orig, D):
        """Ray parameter (inf on a miss) and texture position of each ray."""
        o = col(orig) if np.ndim(orig) == 1 else orig
        w = col(self.centre) - o
        denom = dot3(self.normal, D)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = dot3(self.normal, w) / denom
        ok = np.isfinite(t) & (t > TMIN)
        t = np.where(ok, t, 0.0)
        P = o + t[None, :] * D
        rel = P - col(self.corner())
        s = dot3(self.right, rel) / self.width
        tt = -dot3(self.up, rel) / self.height
        ok &= (s >= 0.0) & (s <= 1.0) & (tt >= 0.0) & (tt <= 1.0)
        return np.where(ok, t, INF), s, tt

    def sample(self, s, t):
        """Bilinear premultiplied RGBA (N, 4) at texture positions (s, t)."""
        h, w, _ = self.texels.shape
        u = s * w - 0.5
        v = t * h - 0.5
        i0 = np.floor(u)
        j0 = np.floor(v)
        fu = u - i0
        fv = v - j0
        i0 = i0.astype(np.int64)
        j0 = j0.astype(np.int64)
        i1 = np.clip(i0 + 1, 0, w - 1)
        j1 = np.clip(j0 + 1, 0, h - 1)
        i0 = np.clip(i0, 0, w - 1)
        j0 = np.clip(j0, 0, h - 1)
        taps = ((j0 * w + i0, (1 - fu) * (1 - fv)), (j0 * w + i1, fu * (1 - fv)),
                (j1 * w + i0, (1 - fu) * fv), (j1 * w + i1, fu * fv))
        out = np.zeros((s.shape[0], 4))
        for c in range(4):
            plane = self.planes[c]
            out[:, c] = sum(wt * plane.take(idx) for idx, wt in taps)
        return out

    def trace(self, orig, D):
        """(t, a, straight rgb (3, N)) as trace_layer returns them; alpha comes from the texture."""
        t, s, tt = self.hit(orig, D)
        n = t.shape[0]
        a = np.zeros(n)
        rgb = np.zeros((3, n))
        idx = np.nonzero(np.isfinite(t))[0]
        if idx.size:
            px = self.sample(s[idx], tt[idx])
            a[idx] = px[:, 3]
            with np.errstate(divide="ignore", invalid="ignore"):
                rgb[:, idx] = np.where(px[:, 3] > 0, px[:, :3].T / px[:, 3], 0.0)
        return t, a, rgb

    def to_json(self):
        return {"name": self.name, "type": "card", "centre": plist(self.centre),
                "axis_right": plist(self.right), "axis_up": plist(self.up), "normal": plist(self.normal),
                "size": [self.width, self.height],
                "texture_size": [int(self.texels.shape[1]), int(self.texels.shape[0])]}


CARD_FINE = 32                    # sub-samples per axis where a card scene's pixel is not smooth
CARD_EDGE = 64                    # ... and where an edge crosses it
CARD_CHUNK = 32                   # refined pixels traced at once (memory bound)


def pixel_subsamples(xs, ys, s, salt=0):
    """_subsample_positions for a list of pixels: (M, s*s) positions of pixels (xs[m], ys[m])."""
    k = np.arange(s * s)[None, :]
    i, j = k % s, k // s
    pix = (ys[:, None] + 4096) * 65536 + (xs[:, None] + 4096)
    jx = hash_unit(pix, k, 2 * salt)
    jy = hash_unit(pix, k, 2 * salt + 1)
    return xs[:, None] + (i + jx) / s, ys[:, None] + (j + jy) / s


def _rough(hits, shape):
    """Sub-sample resolution each pixel needs: 2 where a layer's coverage is mixed (an edge: stratified
    sampling of a step is the noisiest case), 1 where a layer's premultiplied colour or alpha varies by
    more than 0.05 (fine texture, soft alpha), 0 where S x S samples are plenty."""
    rows, cols, ss = shape
    out = np.zeros((rows, cols), dtype=np.int8)
    for t, a, rgb in hits:
        hit = (np.isfinite(t) & (a > 0)).reshape(rows, cols, ss)
        edge = hit.any(axis=2) & ~hit.all(axis=2)
        pm = np.concatenate([(rgb * a[None, :]), a[None, :]]).reshape(4, rows, cols, ss)
        varied = (pm.max(axis=3) - pm.min(axis=3)).max(axis=0) > 0.05
        out = np.maximum(out, np.where(edge, 2, np.where(varied, 1, 0)).astype(np.int8))
    return out


def render_tracers(cam, tracers, s=S, band=BAND, confused=False):
    """render_scene for layers given as tracer functions (orig, D) -> (t, a, straight rgb).

    Every pixel gets s x s sub-samples; pixels where they disagree are
    rendered again, for every layer and the truth alike, with CARD_FINE^2
    sub-samples (fine texture, soft alpha) or CARD_EDGE^2 (an edge or a
    crossing), so that the truth's own sampling error stays near 1e-4 where a
    card is measured against it.  Returns the images, the truth, the confused
    mask and the refinement level of each pixel (0, 1, 2)."""
    imgs = [Image(cam.width, cam.height) for _ in tracers]
    truth = Image(cam.width, cam.height)
    mask = np.zeros((cam.height, cam.width)) if confused else None
    rough = np.zeros((cam.height, cam.width), dtype=np.int8)

    def shade(orig, D, shape, put):
        hits = [tr(orig, D) for tr in tracers]
        for img, (t, a, rgb) in zip(imgs, hits, strict=True):
            put(img, reduce_pixels(t, a, rgb * a[None, :], shape))
        tt, ta, trgb = merge_over(hits)
        put(truth, reduce_pixels(tt, ta, trgb, shape))
        return hits

    for by in range(0, cam.height, band):
        by1 = min(by + band, cam.height)
        px, py = subsample_positions(0, by, cam.width, by1, s)
        shape = px.shape
        orig, D = cam.rays(px, py)
        hits = shade(orig, D, shape, lambda img, r, by=by, by1=by1: img.put(by, by1, 0, cam.width, *r))
        rough[by:by1] = _rough(hits, shape)
        if confused:
            mask[by:by1] = confused_mask(hits, shape)
            rough[by:by1] = np.maximum(rough[by:by1], 2 * (mask[by:by1] > 0))
    for level, fine in ((1, CARD_FINE), (2, CARD_EDGE)):
        ys, xs = np.nonzero(rough == level)
        for c0 in range(0, ys.size, CARD_CHUNK):
            cy, cx = ys[c0:c0 + CARD_CHUNK], xs[c0:c0 + CARD_CHUNK]
            px, py = pixel_subsamples(cx, cy, fine)
            shape = (1, cx.size, fine * fine)
            orig, D = cam.rays(px, py)

            def put(img, r, cy=cy, cx=cx):
                A, RGB, Z = r
                img.A[cy, cx] = A[0]
                img.RGB[:, cy, cx] = RGB[:, 0]
                img.Z[cy, cx] = Z[0]

            hits = shade(orig, D, shape, put)
            if confused:
                mask[cy, cx] = confused_mask(hits, shape)[0]
    return imgs, truth, mask, rough


def srgb_decode(v):
    v = np.asarray(v, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def write_png(path, rgba8):
    """8-bit RGBA PNG (unassociated alpha, sRGB chunk), zlib only."""
    h, w, _ = rgba8.shape
    raw = b"".join(b"\x00" + np.ascontiguousarray(rgba8[y], dtype=np.uint8).tobytes() for y in range(h))

    def chunk(tag, data):
        return (struct.pack(">I", len(data)) + tag + data
                + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF))

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0))
           + chunk(b"sRGB", b"\x00") + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(png)
    os.replace(tmp, path)


def png_texels(rgba8):
    """What a reader makes of an 8-bit sRGB PNG: linear colour, premultiplied by alpha."""
    v = rgba8.astype(np.float64) / 255.0
    out = np.empty_like(v)
    out[..., 3] = v[..., 3]
    out[..., :3] = srgb_decode(v[..., :3]) * v[..., 3:4]
    return out


def write_texture_exr(path, texels):
    """A premultiplied half RGBA texture (display window = data window = the texture)."""
    ch = {c: (texels[..., k], "half") for k, c in enumerate("RGBA")}
    write_exr(path, ch)
    # what the reader gets back is the half-rounded texels
    return np.stack([texels[..., k].astype(np.float16).astype(np.float64) for k in range(4)], axis=-1)


def _soft_step(d, width):
    """0 outside, 1 inside, a linear ramp `width` wide across d = 0 (d > 0 inside)."""
    return np.clip(0.5 + d / width, 0.0, 1.0)


def leaf_texture_png(w, h):
    """A detailed sprite: a rounded blob with a hole, diagonal stripes (period ~5 texels), a checker
    (16 texels) and a colour gradient; soft alpha edges (~2 texels)."""
    y, x = np.mgrid[0:h, 0:w] + 0.5
    s, t = x / w, y / h
    px = 2.0 / w
    r = (np.abs(2 * s - 1) ** 3 + np.abs(2 * t - 1) ** 3) ** (1 / 3)
    hole = np.hypot(s - 0.36, t - 0.40)
    alpha = _soft_step(0.96 - r, 2 * px) * _soft_step(hole - 0.12, 2 * px)
    stripes = 0.5 + 0.5 * np.sin(2 * math.pi * (x + 0.6 * y) / 5.3)
    checker = ((x // 16 + y // 16) % 2).astype(np.float64)
    red = 0.25 + 0.55 * s + 0.2 * stripes
    green = 0.2 + 0.5 * t * (0.6 + 0.4 * checker)
    blue = 0.85 - 0.6 * s * t + 0.1 * stripes
    rgba = np.stack([red, green, blue, alpha], axis=-1)
    return np.clip(np.round(rgba * 255.0), 0, 255).astype(np.uint8)


def mosaic_texture(w, h, salt):
    """Texel-level contrast (a hashed mosaic) and fractional alpha: magnified 4:1 it shows every
    bilinear ramp.  Linear premultiplied float64."""
    y, x = np.mgrid[0:h, 0:w]
    k = y * 997 + x
    base = np.stack([hash_unit(k, salt + c) for c in range(3)], axis=-1)
    rgb = 0.15 + 0.8 * base
    alpha = np.ones((h, w))
    alpha[(x + y) % 5 == 0] = 0.5
    alpha[0, 0] = alpha[0, -1] = alpha[-1, 0] = alpha[-1, -1] = 0.0
    return np.concatenate([rgb * alpha[..., None], alpha[..., None]], axis=-1)


def tree_texture_png(w, h):
    """A tree sprite: an opaque trunk flaring into roots at the bottom edge and a crown of overlapping
    discs."""
    y, x = np.mgrid[0:h, 0:w] + 0.5
    s, t = x / w, y / h
    px = 1.0 / w
    trunk_half = 0.09 + 0.05 * t + 0.14 * np.clip((t - 0.8) / 0.2, 0.0, 1.0) ** 2
    trunk = _soft_step(trunk_half - np.abs(s - 0.5), 1.5 * px) * _soft_step(t - 0.45, 1.5 / h)
    discs = [(0.50, 0.30, 0.28), (0.30, 0.42, 0.20), (0.70, 0.40, 0.22), (0.42, 0.16, 0.17),
             (0.62, 0.20, 0.16), (0.50, 0.55, 0.18)]
    crown = np.zeros((h, w))
    for cx, cy, rad in discs:
        crown = np.maximum(crown, _soft_step(rad - np.hypot((s - cx) * w / h, t - cy) * 1.0, 1.5 / h))
    shade = 0.75 + 0.25 * np.sin(2 * math.pi * (3.1 * s + 2.3 * t)) * np.cos(2 * math.pi * 4.7 * t)
    crown_rgb = np.stack([0.12 + 0.1 * shade, 0.35 + 0.3 * shade, 0.1 + 0.08 * shade], axis=-1)
    bark = 0.8 + 0.2 * np.sin(2 * math.pi * 9 * s)
    trunk_rgb = np.stack([0.42 * bark, 0.27 * bark, 0.15 * bark], axis=-1)
    a = np.maximum(crown, trunk)
    wc = np.where(a > 0, crown / np.maximum(a, 1e-9), 0.0)
    rgb = wc[..., None] * crown_rgb + (1 - wc[..., None]) * trunk_rgb
    rgba = np.concatenate([rgb, a[..., None]], axis=-1)
    return np.clip(np.round(rgba * 255.0), 0, 255).astype(np.uint8)


def card_entry(card, image, facing, at, anchor="center", normal=None, roll=0.0, size=None):
    """The card as a `rgbaz cards` list entry (the options of `rgbaz card`)."""
    e = {"name": card.name, "image": image, "at": plist(at), "size": size or [card.width, card.height],
         "anchor": anchor, "facing": facing}
    if normal is not None:
        e["normal"] = plist(normal)
    if roll:
        e["roll"] = roll
    return e


def card_pixel_box(img, margin=0):
    x0, y0, x1, y1 = data_window(nonempty_of(img), margin)
    return [x0, y0, x1, y1]


def card_scene_json(name, description, cam, files, extra, rough):
    js = common_json(name, description, "card", "card", files, cam, "none")
    js["resolution"] = [cam.width, cam.height]
    js["sampling"]["refined"] = {
        "textured": {"subsamples_per_axis": CARD_FINE, "pixels": int((rough == 1).sum()),
                     "where": "a layer's premultiplied colour or alpha varies by more than 0.05 over the "
                              "pixel's 16 x 16 sub-samples"},
        "edges": {"subsamples_per_axis": CARD_EDGE, "pixels": int((rough == 2).sum()),
                  "where": "a layer covers some of the pixel's 16 x 16 sub-samples but not all, or two "
                           "layers cross"},
        "note": "these pixels are rendered again, for every layer and the truth alike"}
    js.update(extra)
    return js


def scene_card_oblique(out):
    name = "card_oblique"
    d = os.path.join(out, name)
    os.makedirs(d, exist_ok=True)
    cam = Camera(position=(0.0, 0.5, -6.0), look_at=(0.0, 0.5, 0.0), fov_x_deg=40.0,
                 width=CARD_W, height=CARD_H)
    px6 = cam.pixel_size_at(6.0)
    # magnified: a 12 x 16 mosaic, 64 px tall on screen (4 px per texel), turned 50 degrees
    mag_tex = write_texture_exr(os.path.join(d, "mosaic.exr"), mosaic_texture(12, 16, 31))
    h_a = 64 * px6
    n_a = vec(math.sin(math.radians(50)), 0.15, -math.cos(math.radians(50)))
    a_at = vec(-1.15, 0.5, 0.0)
    mag = TexCard("magnified", a_at, card_axes(n_a), (h_a * 12 / 16, h_a), mag_tex)
    # minified: a 128 x 128 detailed sprite, 32 px tall (4 texels per px), turned and rolled
    leaf8 = leaf_texture_png(128, 128)
    write_png(os.path.join(d, "leaf.png"), leaf8)
    h_b = 32 * px6
    n_b = vec(-math.sin(math.radians(40)), -0.2, -math.cos(math.radians(40)))
    b_at = vec(0.95, 0.45, 0.0)
    roll_b = 25.0
    mini = TexCard("minified", b_at, card_axes(n_b, roll_deg=roll_b), (h_b, h_b), png_texels(leaf8))
    (ia, ib), truth, _, rough = render_tracers(cam, [mag.trace, mini.trace])
    write_layer(os.path.join(d, "truth.exr"), truth, cam, full=True)
    box_a, box_b = card_pixel_box(ia, 2), card_pixel_box(ib, 2)
    assert box_a[2] + 2 < box_b[0], "card_oblique: the two cards must be apart on screen"
    entries = [card_entry(mag, "mosaic.exr", "fixed", a_at, normal=n_a),
               card_entry(mini, "leaf.png", "fixed", b_at, normal=n_b, roll=roll_b)]
    write_json(os.path.join(d, "cards.json"), {"cards": entries})
    js = card_scene_json(name, "Two textured cards at oblique angles, apart on screen: 'magnified' "
                         "(a 12 x 16 texel mosaic EXR, about 4 px per texel) and 'minified' (a 128 x 128 "
                         "8-bit sRGB PNG with fine stripes and soft alpha, about 4 texels per px, rolled "
                         "25 degrees).", cam, [], {
                             "cards": entries, "card_list": "cards.json",
                             "pixel_boxes": {"magnified": box_a, "minified": box_b},
                             "objects": [mag.to_json(), mini.to_json()],
                             "texture_rule": "bilinear interpolation of the linear premultiplied texels "
                                             "(8-bit PNG: sRGB-decoded, then premultiplied)"}, rough)
    write_json(os.path.join(d, "scene.json"), js)


def scene_card_tree(out):
    name = "card_tree"
    d = os.path.join(out, name)
    os.makedirs(d, exist_ok=True)
    cam = Camera(position=(0.4, 1.5, -5.0), look_at=(0.0, 0.75, 0.5), fov_x_deg=40.0,
                 width=CARD_W, height=CARD_H)
    ground = Plane("ground", (0.0, 0.0, 1.5), vec(0.0, 1.0, 0.0),
                   WavesTexture((0.35, 0.5, 0.25), (0.75, 0.7, 0.45), period=0.8, depth=0.3),
                   half_size=(4.0, 4.5), e1_hint=(0.0, 0.0, 1.0))
    tree8 = tree_texture_png(64, 96)
    write_png(os.path.join(d, "tree.png"), tree8)
    width = 1.3
    height = width * 96 / 64
    base = vec(0.15, -0.1, 0.6)                     # the trunk is sunk 0.1 into the ground
    toward = cam.position - base
    n = normalize(vec(toward[0], 0.0, toward[2]))   # cylindrical: horizontal, towards the camera
    axes = card_axes(n)
    tree = TexCard("tree", base + 0.5 * height * axes[1], axes, (width, height), png_texels(tree8))
    (ig, it), truth, mask, rough = render_tracers(cam, [lambda o, D: trace_layer([ground], o, D), tree.trace],
                                                  confused=True)
    write_layer(os.path.join(d, "ground.exr"), ig, cam)
    write_layer(os.path.join(d, "tree_truth.exr"), it, cam)
    write_layer(os.path.join(d, "truth.exr"), truth, cam, full=True)
    write_mask(os.path.join(d, "mask_confused.exr"), mask, cam)
    entry = card_entry(tree, "tree.png", "cylindrical", base, anchor="bottom", size=[width])
    write_json(os.path.join(d, "cards.json"), {"cards": [entry]})
    js = card_scene_json(name, "A cylindrical tree card (a 64 x 96 8-bit sRGB PNG sprite, anchored at "
                         "its base, which is sunk 0.1 below the ground) standing on a textured ground "
                         "plane rendered separately; the ground cuts the trunk.", cam,
                         ["ground.exr"], {
                             "cards": [entry], "card_list": "cards.json", "card_truth": "tree_truth.exr",
                             "masks": {"confused": "mask_confused.exr"},
                             "confused_pixels": int(mask.sum()),
                             "objects": [dict(ground.to_json(), layer="ground.exr"),
                                         dict(tree.to_json(), layer="tree_truth.exr")]}, rough)
    write_json(os.path.join(d, "scene.json"), js)


def scene_card_pair(out):
    name = "card_pair"
    d = os.path.join(out, name)
    os.makedirs(d, exist_ok=True)
    cam = Camera(position=(0.3, 1.1, -5.0), look_at=(0.0, 0.6, 0.0), fov_x_deg=40.0,
                 width=CARD_W, height=CARD_H)
    # card a: an opaque frame around a translucent (alpha 0.6) centre; card b: striped, alpha 0.85
    y, x = np.mgrid[0:24, 0:24] + 0.5
    ring = np.maximum(np.abs(x - 12), np.abs(y - 12)) > 7
    a_alpha = np.where(ring, 1.0, 0.6)
    a_rgb = np.stack([0.9 - 0.02 * y, 0.45 + 0.015 * x, 0.1 + 0.01 * (x + y)], axis=-1)
    tex_a = write_texture_exr(os.path.join(d, "frame.exr"),
                              np.concatenate([a_rgb * a_alpha[..., None], a_alpha[..., None]], axis=-1))
    y, x = np.mgrid[0:48, 0:48] + 0.5
    stripes = 0.5 + 0.5 * np.sin(2 * math.pi * (x - 0.5 * y) / 9.0)
    b8 = np.stack([40 + 60 * stripes, 90 + 100 * stripes, 200 + 40 * stripes, np.full_like(x, 217.0)], axis=-1)
    b8 = np.clip(np.round(b8), 0, 255).astype(np.uint8)
    write_png(os.path.join(d, "stripes.png"), b8)
    n_a = vec(0.55, 0.1, -1.0)
    n_b = vec(-0.6, -0.15, -1.0)
    a_at, b_at = vec(-0.15, 0.6, 0.0), vec(0.15, 0.55, 0.05)
    ca = TexCard("frame", a_at, card_axes(n_a), (1.7, 1.7), tex_a)
    cb = TexCard("stripes", b_at, card_axes(n_b, roll_deg=-10.0), (1.6, 1.6), png_texels(b8))
    (ia, ib), truth, mask, rough = render_tracers(cam, [ca.trace, cb.trace], confused=True)
    write_layer(os.path.join(d, "truth.exr"), truth, cam, full=True)
    write_mask(os.path.join(d, "mask_confused.exr"), mask, cam)
    entries = [card_entry(ca, "frame.exr", "fixed", a_at, normal=n_a),
               card_entry(cb, "stripes.png", "fixed", b_at, normal=n_b, roll=-10.0)]
    write_json(os.path.join(d, "cards.json"), {"cards": entries})
    js = card_scene_json(name, "Two translucent textured cards that intersect along a line: where one "
                         "is in front the deep merge of `rgbaz cards --deep` must order them exactly.",
                         cam, [], {
                             "cards": entries, "card_list": "cards.json",
                             "masks": {"confused": "mask_confused.exr"},
                             "confused_pixels": int(mask.sum()),
                             "covered_by_both": int(((ia.A > 0) & (ib.A > 0)).sum()),
                             "objects": [ca.to_json(), cb.to_json()]}, rough)
    write_json(os.path.join(d, "scene.json"), js)


# --------------------------------------------------------------------------
# Strobing scenes: small opaque full-frame sub-frames (the background baked in, alpha 1), drawn in screen
# space (no camera).  They test the strobing check of `rgbaz blur`, not an operator's accuracy, so they
# have no truth image; scene.json gives the true motion and feature sizes instead.
# --------------------------------------------------------------------------

STROBE_SS = 4                 # sub-samples per axis of the strobing scenes


def _strobe_samples(w, h, salt):
    """(px, py) of shape (h, w, STROBE_SS**2): stratified jitter hashed from (pixel, k, salt)."""
    s = STROBE_SS
    ys = np.arange(h)[:, None, None]
    xs = np.arange(w)[None, :, None]
    k = np.arange(s * s)[None, None, :]
    pix = (ys + 4096) * 65536 + (xs + 4096)
    px = xs + (k % s + hash_unit(pix, k, 2 * salt + 1000)) / s
    py = ys + (k // s + hash_unit(pix, k, 2 * salt + 1001)) / s
    return px, py


def _gauss(shape, *keys):
    """Deterministic standard normal noise (Box-Muller on two hashed uniforms)."""
    n = int(np.prod(shape))
    idx = np.arange(n)
    u1 = np.maximum(hash_unit(idx, *keys, 1), 1e-12)
    u2 = hash_unit(idx, *keys, 2)
    return (np.sqrt(-2.0 * np.log(u1)) * np.cos(2 * math.pi * u2)).reshape(shape)


def _strobe_frame(w, h, shade, salt=0):
    """Render one opaque frame: ``shade(px, py)`` gives (rgb (3, ...), z (...)) per sub-sample; colour is
    box-filtered, Z closest-filtered.  Returns (rgb (3, h, w), z (h, w))."""
    px, py = _strobe_samples(w, h, salt)
    rgb, z = shade(px, py)
    return rgb.mean(axis=-1), z.min(axis=-1)


def _write_opaque(path, rgb, z):
    ones = np.ones(z.shape)
    write_exr(path, {"R": (rgb[0], "half"), "G": (rgb[1], "half"), "B": (rgb[2], "half"),
                     "A": (ones, "half"), "Z": (z, "float")})


def _strobe_json(name, description, resolution, files, times, extra):
    js = {"name": name, "description": description, "operator": "blur", "kind": "strobing",
          "resolution": list(resolution), "opaque": True,
          "sampling": {"subsamples_per_axis": STROBE_SS, "pattern": "stratified-jitter", "seed": SEED,
                       "filter": "box", "z_filter": "closest"},
          "shutter": {"open": 0.0, "close": 1.0, "type": "box", "degrees": 360},
          "subframes": [{"file": f, "time": t, "weight": 1.0 / len(files)} for f, t in zip(files, times, strict=True)]}
    js.update(extra)
    return js


def scene_strobe_disc(out):
    """A small shaded disc crossing an opaque gradient plane: 64 sub-frames, every 8th of them strobes."""
    name = "strobe_disc"
    d = os.path.join(out, name)
    os.makedirs(d, exist_ok=True)
    w, h, n = 96, 24, 64
    radius, y_c, x_start, travel = 3.0, 12.0, 16.0, 64.0
    files, times = [], []
    for k in range(n):
        t = (k + 0.5) / n
        cx = x_start + travel * t

        def shade(px, py, cx=cx):
            r2 = ((px - cx) ** 2 + (py - y_c) ** 2) / radius ** 2
            inside = r2 <= 1.0
            band = np.floor(px / 16.0)    # flat vertical bands 16 px wide: small files
            bg = np.stack([0.2 + 0.05 * band, np.full_like(px, 0.35), 0.5 - 0.03 * band])
            disc = np.stack([0.9 - 0.3 * r2, 0.6 - 0.2 * r2, 0.2 + 0.0 * r2])
            return np.where(inside, disc, bg), np.where(inside, 5.0, 20.0)
        rgb, z = _strobe_frame(w, h, shade, salt=k)
        files.append(f"sub.{k + 1:04d}.exr")
        times.append(t)
        _write_opaque(os.path.join(d, files[-1]), rgb, z)
    js = _strobe_json(name, "A shaded disc of radius 3 px (Z 5) crossing an opaque plane of flat 16 px bands (Z 20) "
                      "from x = 16 to x = 80 px at y = 12 during the shutter: 64 sub-frames step 1 px; "
                      "every 8th of them (8 sub-frames) steps 8 px, more than the disc's 6 px diameter, "
                      "and strobes.", (w, h), files, times, {
                          "disc": {"radius_px": radius, "depth": 5.0, "centre_px_at_time_0": [x_start, y_c],
                                   "centre_px_at_time_1": [x_start + travel, y_c]},
                          "background_depth": 20.0,
                          "true_motion": {"travel_px_per_frame": travel, "diameter_px": 2 * radius,
                                    "step_px": {"64": travel / 64, "8": travel / 8},
                                    "needed_subframes": math.ceil(travel / (2 * radius))}})
    write_json(os.path.join(d, "scene.json"), js)


def scene_strobe_noise(out):
    """Nothing moves: a static opaque scene re-rendered with a new sub-sample jitter and new grain in every
    sub-frame (render noise), so every pixel changes a little."""
    name = "strobe_noise"
    d = os.path.join(out, name)
    os.makedirs(d, exist_ok=True)
    w, h, n = 32, 24, 8
    sigma = 0.02
    files, times = [], []

    def shade(px, py):
        box = (np.abs(px - 30.0) < 6.5) & (np.abs(py - 15.0) < 5.5)
        disc = (px - 13.0) ** 2 + (py - 17.0) ** 2 <= 36.0
        bg = np.stack([0.3 + 0.1 * np.sin(px / 5.0), 0.4 + 0.1 * np.cos(py / 4.0 + px / 9.0),
                       0.25 + 0.05 * np.sin(px / 3.0 + py / 7.0)])
        rgb = np.where(box, np.array([0.8, 0.3, 0.2])[:, None, None, None], bg)
        rgb = np.where(disc, np.array([0.2, 0.7, 0.9])[:, None, None, None], rgb)
        z = np.where(disc, 4.0, np.where(box, 6.0, 15.0 + 0.1 * py))
        return rgb, z
    for k in range(n):
        rgb, z = _strobe_frame(w, h, shade, salt=100 + k)
        rgb = rgb + sigma * _gauss(rgb.shape, 77, k)
        files.append(f"sub.{k + 1:04d}.exr")
        times.append((k + 0.5) / n)
        _write_opaque(os.path.join(d, files[-1]), rgb, z)
    js = _strobe_json(name, "A static opaque scene (a gradient ground, a box and a disc at their own depths) "
                      "rendered 8 times with a new sub-sample jitter each time (the edges' colour and Z "
                      "change) and Gaussian grain of sigma 0.02 on RGB: nothing moves.", (w, h), files, times,
                      {"grain_sigma": sigma, "true_motion": {"motion": "none"}})
    write_json(os.path.join(d, "scene.json"), js)


def scene_strobe_pan(out):
    """A camera pan: a textured ground and a box in front of it move 5 px left per sub-frame together."""
    name = "strobe_pan"
    d = os.path.join(out, name)
    os.makedirs(d, exist_ok=True)
    w, h, n = 48, 32, 8
    step = 5.0
    files, times = [], []
    for k in range(n):
        def shade(px, py, off=step * k):
            x = px + off
            # flat tiles of 4 x 4 px in random greens and browns (tile edges on pixel edges: small files)
            tile = hash_unit(np.floor(x / 4.0).astype(np.int64) + 1000, np.floor(py / 4.0).astype(np.int64), 515)
            bg = np.stack([0.2 + 0.4 * tile, 0.5 - 0.2 * tile, 0.15 + 0.1 * tile])
            box = (np.abs(x - 36.0) < 5.5) & (np.abs(py - 16.0) < 7.5)
            rgb = np.where(box, np.stack([0.8 + 0.01 * (x - 36.0), 0.3 + 0.0 * x, 0.2 + 0.01 * py]), bg)
            return rgb, np.where(box, 6.0, 15.0 + 0.1 * py)
        rgb, z = _strobe_frame(w, h, shade, salt=200 + k)
        files.append(f"sub.{k + 1:04d}.exr")
        times.append((k + 0.5) / n)
        _write_opaque(os.path.join(d, files[-1]), rgb, z)
    js = _strobe_json(name, "A camera pan: a ground of random 4 px tiles (Z 15 + 0.1 y) and a box in front of it (Z 6) "
                      "move together 5 px left per sub-frame (40 px over the shutter): a camera move, which the "
                      "strobing check must not report as moving objects.", (w, h), files, times,
                      {"true_motion": {"motion": "camera", "shift_px_per_subframe": [-step, 0.0]}})
    write_json(os.path.join(d, "scene.json"), js)


def scene_strobe_ball(out):
    """A stationary ball whose random-cell texture spins about the vertical axis: Z never changes, the
    colour does; at 8 sub-frames the texture jumps further than its cells are wide."""
    name = "strobe_ball"
    d = os.path.join(out, name)
    os.makedirs(d, exist_ok=True)
    w = h = 28
    n = 64
    cx = cy = 14.0
    radius = 10.0
    n_lon, n_lat = 16, 8
    omega = 4.5                                   # radians per frame
    levels = np.array([0.15, 0.38, 0.62, 0.85])
    files, times = [], []
    for k in range(n):
        t = (k + 0.5) / n

        def shade(px, py, t=t):
            dx, dy = (px - cx) / radius, (py - cy) / radius
            r2 = dx * dx + dy * dy
            inside = r2 < 1.0
            nz = np.sqrt(np.maximum(1.0 - r2, 0.0))
            lon = np.arctan2(dx, nz) + omega * t
            lat = np.arcsin(np.clip(-dy, -1.0, 1.0))
            i = np.floor(lon / (2 * math.pi) * n_lon).astype(np.int64) % n_lon
            j = np.clip(np.floor((lat / math.pi + 0.5) * n_lat).astype(np.int64), 0, n_lat - 1)
            grey = levels[(hash_unit(i, j, 4242) * len(levels)).astype(np.int64)]
            g = np.where(inside, grey, 0.3)
            # Z in steps of 1/16 (a terraced sphere): the files stay small, and Z does not change over time
            return np.stack([g, g, g]), np.where(inside, 5.0 - np.round(8.0 * nz) / 16.0, 10.0)
        rgb, z = _strobe_frame(w, h, shade, salt=0)   # one jitter: the geometry, so Z, is the same each time
        files.append(f"sub.{k + 1:04d}.exr")
        times.append(t)
        _write_opaque(os.path.join(d, files[-1]), rgb, z)
    cell = radius * 2 * math.pi / n_lon
    speed = omega * radius
    js = _strobe_json(name, f"A stationary ball (radius {radius:g} px, Z 4.5 to 5 in steps of 1/16) in front of "
                      f"a flat grey plane (Z 10), textured with random grey cells ({n_lon} in longitude, {n_lat} in "
                      f"latitude), spinning about the vertical axis at {omega:g} radians per frame: the texture at "
                      f"the ball's centre moves {speed:g} px per frame and its cells are {cell:.2f} px wide there "
                      f"(step over cell width is the same over the whole ball). 64 sub-frames step "
                      f"{speed / 64:.2f} px; every 8th (8 sub-frames) steps {speed / 8:.2f} px and strobes. "
                      "Grey (R = G = B) to keep the files small.", (w, h), files, times, {
                          "ball": {"centre_px": [cx, cy], "radius_px": radius, "texture_cells": [n_lon, n_lat],
                                   "omega_rad_per_frame": omega, "axis": "vertical (screen y)"},
                          "true_motion": {"texture_speed_px_per_frame_at_centre": omega * radius,
                                    "cell_px_at_centre": cell,
                                    "step_px": {"64": omega * radius / 64, "8": omega * radius / 8},
                                    "needed_subframes": math.ceil(omega / (2 * math.pi / n_lon))}})
    write_json(os.path.join(d, "scene.json"), js)


SCENES = {
    "crossing_planes": scene_crossing_planes,
    "sphere_plane": scene_sphere_plane,
    "translucent": scene_translucent,
    "silhouettes": scene_silhouettes,
    "near_coplanar": scene_near_coplanar,
    "wide_depth": scene_wide_depth,
    "moving_disc": scene_moving_disc,
    "shadow_sphere": scene_shadow_sphere,
    "shadow_sphere_frontlight": scene_shadow_sphere_frontlight,
    "card_oblique": scene_card_oblique,
    "card_tree": scene_card_tree,
    "card_pair": scene_card_pair,
    "strobe_disc": scene_strobe_disc,
    "strobe_noise": scene_strobe_noise,
    "strobe_pan": scene_strobe_pan,
    "strobe_ball": scene_strobe_ball,
}


def _run_scene(job):
    name, out = job
    t0 = time.perf_counter()
    SCENES[name](out)
    return name, time.perf_counter() - t0


# rough cost order, most expensive first, so that a pool finishes early
_COST_ORDER = ["shadow_sphere", "shadow_sphere_frontlight", "crossing_planes", "moving_disc",
               "wide_depth", "near_coplanar", "sphere_plane", "translucent", "silhouettes"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=os.path.dirname(os.path.abspath(__file__)),
                    help="output folder (default: the sample_layers folder)")
    ap.add_argument("--only", nargs="*", choices=sorted(SCENES), help="scenes to make")
    ap.add_argument("-j", "--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="scenes rendered in parallel (default: 2, or 1 on a single core); "
                         "the output does not depend on it")
    ap.add_argument("-q", "--quiet", action="store_true")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    names = args.only or list(SCENES)
    names = sorted(names, key=lambda n: _COST_ORDER.index(n) if n in _COST_ORDER else 0)
    jobs = [(n, args.out) for n in names]
    t_all = time.perf_counter()
    if args.jobs > 1 and len(jobs) > 1:
        import multiprocessing as mp
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
        with ctx.Pool(min(args.jobs, len(jobs))) as pool:
            results = pool.map(_run_scene, jobs, chunksize=1)
    else:
        results = [_run_scene(j) for j in jobs]
    if not args.quiet:
        for name, dt in results:
            print(f"{name:<26} {dt:6.2f} s", file=sys.stderr)
        print(f"{'total':<26} {time.perf_counter() - t_all:6.2f} s ({args.jobs} jobs)",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
