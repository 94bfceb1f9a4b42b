"""A slow, obviously correct card renderer: supersampled point sampling of the textured quad.

Each pixel is sampled on an ``n x n`` grid; each sample's line of sight
(:meth:`rgbaz.core.camera.Camera.sight_lines`) is intersected with the card's plane
in camera space, the hit is kept when it lies in front of the camera and
inside the quad, and the texture's finest level is read bilinearly there.
Colour and alpha are the mean over all ``n x n`` samples (box filter), Z the
smallest depth of the samples that hit (closest filter).  No homography, no
mip-map, no polygon clipping: nothing shared with :mod:`rgbaz.kernels.card`
except the card's placement (:class:`rgbaz.ops.cards.CardFrame`).
"""
from __future__ import annotations

import numpy as np


def bilinear(tex: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``tex`` (h, w, 4) at texture positions (s, t) in [0, 1]^2, texel centres at (i + 0.5) / w, clamped."""
    h, w, _ = tex.shape
    u = s * w - 0.5
    v = t * h - 0.5
    i0 = np.floor(u)
    j0 = np.floor(v)
    fu = (u - i0)[..., None]
    fv = (v - j0)[..., None]
    i0 = i0.astype(np.int64)
    j0 = j0.astype(np.int64)
    i1 = np.clip(i0 + 1, 0, w - 1)
    j1 = np.clip(j0 + 1, 0, h - 1)
    i0 = np.clip(i0, 0, w - 1)
    j0 = np.clip(j0, 0, h - 1)
    tex = tex.astype(np.float64)
    return ((1 - fu) * (1 - fv) * tex[j0, i0] + fu * (1 - fv) * tex[j0, i1]
            + (1 - fu) * fv * tex[j1, i0] + fu * fv * tex[j1, i1])


def render_naive(camera, frame, texture: np.ndarray, window, n: int = 16, color=(1.0, 1.0, 1.0),
                 opacity: float = 1.0):
    """(rgba (H, W, 4) float64, z (H, W)) of one card over ``window`` (a :class:`rgbaz.core.model.Window`).

    ``frame`` is a :class:`rgbaz.ops.cards.CardFrame`, ``texture`` the level-0
    premultiplied RGBA texels.
    """
    w2c = np.asarray(camera.world_to_camera, np.float64)
    centre = frame.centre @ w2c[:3, :3] + w2c[3, :3]
    right = frame.right @ w2c[:3, :3]
    up = frame.up @ w2c[:3, :3]
    normal = np.cross(right, up)
    h, w = window.shape
    rgba = np.zeros((h, w, 4))
    z = np.full((h, w), np.inf)
    g = (np.arange(n) + 0.5) / n
    ox, oy = np.meshgrid(g, g)
    ox, oy = ox.ravel(), oy.ravel()
    mult = np.array(list(np.asarray(color, np.float64) * opacity) + [opacity])
    for row in range(h):
        py = window.y0 + row + oy[None, :]
        px = window.x0 + np.arange(w)[:, None] + ox[None, :]
        py = np.broadcast_to(py, px.shape)
        a, b = camera.sight_lines(px, py)           # points a + zc * b, b has camera z 1
        den = b @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            zc = ((centre - a) @ normal) / den
        p = a + zc[..., None] * b
        rel = p - centre
        s = 0.5 + (rel @ right) / (frame.width * (right @ right))
        t = 0.5 - (rel @ up) / (frame.height * (up @ up))
        hit = np.isfinite(zc) & (zc > 0) & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
        val = bilinear(texture, np.where(hit, s, 0.0), np.where(hit, t, 0.0)) * hit[..., None] * mult
        rgba[row] = val.mean(axis=1)
        z[row] = np.where(hit & (val[..., 3] > 0), zc, np.inf).min(axis=1)
    z[np.all(rgba == 0, axis=-1)] = np.inf
    return rgba, z
