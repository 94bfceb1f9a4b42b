"""Slow, obviously correct references for the motion-blur kernels (pure Python / numpy)."""
from __future__ import annotations

import math

import numpy as np

from rgbaz.model import Layer, Window, union_window


def shutter_weight(shape: str, t0: float, t1: float, t: float) -> float:
    """The shutter function, written out: box 1, tent peaking at the centre, gaussian sigma = length/6."""
    if t < t0 - 1e-12 or t > t1 + 1e-12:
        return 0.0
    c, L = 0.5 * (t0 + t1), t1 - t0
    if shape == "box":
        return 1.0
    if shape == "tent":
        return max(0.0, 1.0 - abs(t - c) / (L / 2))
    if shape == "gaussian":
        s = L / 6
        return math.exp(-((t - c) ** 2) / (2 * s * s))
    raise ValueError(shape)


def normalised(ws):
    total = sum(ws)
    return [w / total for w in ws]


def pad(layer: Layer, win: Window):
    """(rgba float64, z float64) of ``layer`` on ``win``: empty (0, inf) outside its data window."""
    rgba = np.zeros(win.shape + (4,))
    z = np.full(win.shape, np.inf)
    inter = layer.data_window.intersect(win)
    if not inter.is_empty:
        rgba[inter.slices_in(win)] = layer.rgba[inter.slices_in(layer.data_window)].astype(np.float64)
        if layer.z is not None:
            z[inter.slices_in(win)] = layer.z[inter.slices_in(layer.data_window)]
    return rgba, z


def over(f, b):
    return f + (1.0 - f[3]) * b


def accumulate(layers, weights, static: Layer | None = None, static_op: str = "over"):
    """Per pixel: ``sum_i w_i C_i / sum_valid w_i`` where C_i is sub-frame i (composited with the static
    layer per sub-frame: over, under, or nearer-over-farther by Z); NaN colours are left out."""
    win = union_window([layer.data_window for layer in layers] + ([static.data_window] if static else []))
    subs = [pad(layer, win) for layer in layers]
    srgba, sz = pad(static, win) if static else (None, None)
    H, W = win.shape
    out = np.zeros((H, W, 4))
    zout = np.full((H, W), np.inf)
    for y in range(H):
        for x in range(W):
            total, wsum = np.zeros(4), 0.0
            for (rgba, z), w in zip(subs, weights, strict=True):
                m = rgba[y, x]
                if np.isnan(m).any():
                    continue
                if static is None:
                    c = m
                elif static_op == "over":
                    c = over(m, srgba[y, x])
                elif static_op == "under":
                    c = over(srgba[y, x], m)
                else:  # depth: nearer over farther, ties to the sub-frame
                    c = over(m, srgba[y, x]) if z[y, x] <= sz[y, x] else over(srgba[y, x], m)
                total += w * c
                wsum += w
                zout[y, x] = min(zout[y, x], z[y, x])
            out[y, x] = total / wsum if wsum > 0 else np.nan
            if static is not None:
                zout[y, x] = min(zout[y, x], sz[y, x])
    return out, zout, win


def vector_blur(layer: Layer, u, v, times, weights, static: Layer | None = None, static_depth=False):
    """Scatter each non-empty pixel to round(p + t (u, v)), sort each target's samples by Z (stable),
    composite front to back, average over times. No hole filling. Output covers ``out_win``."""
    src = layer.data_window
    rgba = layer.rgba.astype(np.float64)
    z = layer.z.astype(np.float64)
    # every target any sample reaches, plus the source window (and the static layer's)
    pts = []
    h, w = src.shape
    for t in times:
        for i in range(h):
            for j in range(w):
                if np.any(rgba[i, j] != 0):
                    pts.append((math.floor(src.y0 + i + t * v[i, j] + 0.5), math.floor(src.x0 + j + t * u[i, j] + 0.5)))
    win = src
    if pts:
        ys, xs = [p[0] for p in pts], [p[1] for p in pts]
        win = win.union(Window(min(xs), min(ys), max(xs), max(ys)))
    if static is not None:
        win = win.union(static.data_window)
    srgba, sz = pad(static, win) if static is not None else (None, None)
    H, W = win.shape
    out = np.zeros((H, W, 4))
    for t, wt in zip(times, weights, strict=True):
        buckets = {}
        for i in range(h):
            for j in range(w):
                if not np.any(rgba[i, j] != 0):
                    continue
                ty = math.floor(src.y0 + i + t * v[i, j] + 0.5) - win.y0
                tx = math.floor(src.x0 + j + t * u[i, j] + 0.5) - win.x0
                buckets.setdefault((ty, tx), []).append((z[i, j], i * w + j, rgba[i, j]))
        for y in range(H):
            for x in range(W):
                samples = sorted(buckets.get((y, x), []), key=lambda s: (s[0], s[1]))
                if static is not None:
                    zs = sz[y, x] if static_depth else np.inf
                    # static goes before the first sample it is strictly nearer than
                    k = next((n for n, s in enumerate(samples) if zs < s[0]), len(samples))
                    samples.insert(k, (zs, -1, srgba[y, x]))
                c = np.zeros(4)
                for s in samples:
                    c = c + (1.0 - c[3]) * s[2]
                out[y, x] += wt * c
    return out, win


def disc_alpha(h, w, cx, cy, r, ss=4):
    """Coverage of a disc (centre in pixel coordinates, pixel (i, j) spans [j, j+1] x [i, i+1]) by ss x ss
    supersampling."""
    off = (np.arange(ss) + 0.5) / ss
    ys = (np.arange(h)[:, None] + off[None, :]).reshape(-1)
    xs = (np.arange(w)[:, None] + off[None, :]).reshape(-1)
    inside = ((xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2) <= r * r
    return inside.reshape(h, ss, w, ss).mean(axis=(1, 3))
