"""Slow, obviously correct references for the flat compositing kernels.

Plain Python loops over pixels, float64 everywhere, written from the
definitions (Porter & Duff 1984, Duff 1985; docs/design.md, "Operators") rather than from the
kernels.  Layers are given on one grid: lists of ``(rgba, z)`` with
``rgba`` (H, W, 4) and ``z`` (H, W) (use :func:`on_grid` for Layers with
other data windows).
"""
from __future__ import annotations

import math

import numpy as np

from rgbaz.ops.align import pad_layer
from rgbaz.core.model import union_window


def on_grid(layers):
    """Layers padded to their union data window: list of (rgba float64, z float64 or None)."""
    win = union_window(layer.data_window for layer in layers)
    out = []
    for layer in layers:
        p = pad_layer(layer, win)
        out.append((p.rgba.astype(np.float64), None if p.z is None else p.z.astype(np.float64)))
    return out, win


def empty(px) -> bool:
    return all(v == 0 for v in px)


def over_px(f, b):
    """Porter-Duff over of two premultiplied rgba tuples."""
    return tuple(f[c] + (1.0 - f[3]) * b[c] for c in range(4))


def naive_over(grid):
    """A over B over C ...; Z of the front-most non-empty pixel with a real Z (NaN if all are NaN)."""
    h, w = grid[0][0].shape[:2]
    rgba = np.zeros((h, w, 4))
    z = np.full((h, w), np.inf)
    for i in range(h):
        for j in range(w):
            acc = (0.0, 0.0, 0.0, 0.0)
            # back to front: acc = layer over acc
            visible = []
            for px, zz in grid:
                p = tuple(px[i, j])
                if empty(p):
                    continue
                visible.append((p, zz))
                if p[3] == 1.0:
                    break  # nothing behind an opaque pixel is seen
            for p, _ in reversed(visible):
                acc = over_px(p, acc)
            rgba[i, j] = acc
            zs = [zz[i, j] for _, zz in visible if zz is not None]
            real = [v for v in zs if not math.isnan(v)]
            z[i, j] = real[0] if real else (math.nan if zs else math.inf)
    return rgba, z


def zmin_key(px, z, k):
    """Sort key of one input at one pixel for zmin: real Z, then NaN, then empty; ties by index."""
    if empty(px):
        return (2, 0.0, k)
    if math.isnan(z):
        return (1, 0.0, k)
    return (0, z, k)


def naive_zmin(grid):
    h, w = grid[0][0].shape[:2]
    rgba = np.zeros((h, w, 4))
    z = np.full((h, w), np.inf)
    for i in range(h):
        for j in range(w):
            keys = [zmin_key(tuple(px[i, j]), zz[i, j], k) for k, (px, zz) in enumerate(grid)]
            best = min(keys)
            if best[0] == 2:
                continue
            k = best[2]
            rgba[i, j] = grid[k][0][i, j]
            z[i, j] = grid[k][1][i, j]
    return rgba, z


# --------------------------------------------------------------------------- coverage

def edge_t(gp, gq):
    return min(1.0, max(0.0, gp / (gp - gq)))


def naive_beta(g):
    """beta of f from corner differences g = (TL, TR, BR, BL), g >= 0 meaning f in front.

    Written case by case from Duff's corner cases: whole, corner, split, saddle.
    """
    f = [v >= 0 for v in g]
    nf = sum(f)
    def nxt(k):
        return (k + 1) % 4

    def prv(k):
        return (k + 3) % 4

    if nf == 4:
        return 1.0
    if nf == 0:
        return 0.0
    if nf in (1, 3):
        k = f.index(True) if nf == 1 else f.index(False)
        area = edge_t(g[k], g[nxt(k)]) * edge_t(g[k], g[prv(k)]) / 2.0
        return area if nf == 1 else 1.0 - area
    if f[0] == f[2]:  # saddle: TL and BR alike
        x = (edge_t(g[0], g[1]) + edge_t(g[3], g[2])) / 2.0
        y = (edge_t(g[0], g[3]) + edge_t(g[1], g[2])) / 2.0
        quad = [x * y, (1 - x) * y, (1 - x) * (1 - y), x * (1 - y)]  # TL, TR, BR, BL
        return sum(q for q, fk in zip(quad, f, strict=True) if fk)
    # split: the two f corners are adjacent; measure from each along its edge to its b neighbour
    ks = [k for k in range(4) if f[k]]
    total = 0.0
    for k in ks:
        other = nxt(k) if not f[nxt(k)] else prv(k)
        total += edge_t(g[k], g[other])
    return total / 2.0


def halfplane_area(g):
    """Exact area of {g > 0} in the unit square for *affine* g given at the corners (TL, TR, BR, BL).

    Sutherland-Hodgman clipping of the square by the half-plane: the
    ground truth the corner and split formulas must reproduce.
    """
    pts = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    a, b, d = g[0], g[1] - g[0], g[3] - g[0]  # g(x, y) = a + b x + d y

    def val(p):
        return a + b * p[0] + d * p[1]

    poly = []
    for k in range(4):
        p, q = pts[k], pts[(k + 1) % 4]
        vp, vq = val(p), val(q)
        if vp >= 0:
            poly.append(p)
        if (vp >= 0) != (vq >= 0):
            t = vp / (vp - vq)
            poly.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
    area = 0.0
    for k in range(len(poly)):
        x0, y0 = poly[k]
        x1, y1 = poly[(k + 1) % len(poly)]
        area += x0 * y1 - x1 * y0
    return abs(area) / 2.0


ALPHA_REL = 0.5
AGREE = 0.5


def naive_slope(w0, dm, dmm, dp, dpp):
    """One axis: differences or None where the neighbour is missing (see kernels.coverage.axis_slope)."""
    def agree(a, b):
        return abs(a - b) <= AGREE * max(abs(a), abs(b)) + 1e-9 * w0

    if dm is not None and dp is not None:
        if agree(dm, dp):
            return (dm + dp) / 2
        cm = dmm is not None and agree(dm, dmm)
        cp = dpp is not None and agree(dp, dpp)
        if cm != cp:
            return dm if cm else dp
        return dm if abs(dm) <= abs(dp) else dp
    if dm is not None:
        return dm
    if dp is not None:
        return dp
    return 0.0


def naive_model(rgba, z, i, j, closest=True):
    """(wc, gx, gy) of a layer at (i, j): reciprocal depth, neighbours filtered as documented."""
    h, w = z.shape
    w0 = 1.0 / z[i, j]
    amin = ALPHA_REL * rgba[i, j, 3]

    def nb(r, c):
        if not (0 <= r < h and 0 <= c < w):
            return None
        if not z[r, c] > 0 or empty(tuple(rgba[r, c])) or rgba[r, c, 3] < amin:
            return None
        return 1.0 / z[r, c]

    def axis(di, dj):
        m1, m2, p1, p2 = nb(i - di, j - dj), nb(i - 2 * di, j - 2 * dj), nb(i + di, j + dj), nb(i + 2 * di, j + 2 * dj)
        dm = w0 - m1 if m1 is not None else None
        dmm = m1 - m2 if m1 is not None and m2 is not None else None
        dp = p1 - w0 if p1 is not None else None
        dpp = p2 - p1 if p1 is not None and p2 is not None else None
        return naive_slope(w0, dm, dmm, dp, dpp)

    gx, gy = axis(0, 1), axis(1, 0)
    wc = w0 - (abs(gx) + abs(gy)) / 2 if closest else w0
    return wc, gx, gy


def depth_w(px, z):
    """Reciprocal depth for ordering: Z = 0 -> +inf, NaN/negative -> -inf; None for empty."""
    if empty(px):
        return None
    if z == 0:
        return math.inf
    if not z > 0:
        return -math.inf
    return 1.0 / z


def naive_comp2(grid, closest=True):
    """comp of exactly two layers with the 16-case beta everywhere (``--method analytic``)."""
    (fa, fz), (ba, bz) = grid
    h, w = fz.shape
    rgba = np.zeros((h, w, 4))
    z = np.full((h, w), np.inf)
    beta_out = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            f, b = tuple(fa[i, j]), tuple(ba[i, j])
            wf, wb = depth_w(f, fz[i, j]), depth_w(b, bz[i, j])
            if wf is None and wb is None:
                continue
            if wb is None or (wf is not None and wf >= wb):
                z[i, j] = fz[i, j]
            else:
                z[i, j] = bz[i, j]
            if wf is None or wb is None:
                rgba[i, j] = f if wb is None else b
                beta_out[i, j] = 1.0 if wb is None else 0.0
                continue
            if math.isfinite(wf) and math.isfinite(wb):
                mf = naive_model(fa, fz, i, j, closest)
                mb = naive_model(ba, bz, i, j, closest)
                g = [(mf[0] + sx * mf[1] / 2 + sy * mf[2] / 2) - (mb[0] + sx * mb[1] / 2 + sy * mb[2] / 2)
                     for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
                beta = naive_beta(g)
            else:
                beta = 1.0 if wf >= wb else 0.0
            fb, bf = over_px(f, b), over_px(b, f)
            if beta >= 1:
                rgba[i, j] = fb
            elif beta <= 0:
                rgba[i, j] = bf
            else:
                rgba[i, j] = [beta * fb[c] + (1 - beta) * bf[c] for c in range(4)]
            beta_out[i, j] = beta
    return rgba, z, beta_out


def naive_subsample(grid, k_sub, closest=True):
    """K x K point sampling of every layer's local model; over per point front to back; mean."""
    h, w = grid[0][1].shape
    rgba = np.zeros((h, w, 4))
    pts = [(a + 0.5) / k_sub - 0.5 for a in range(k_sub)]
    for i in range(h):
        for j in range(w):
            models = []
            for k, (px, zz) in enumerate(grid):
                p = tuple(px[i, j])
                wv = depth_w(p, zz[i, j])
                if wv is None:
                    continue
                m = naive_model(px, zz, i, j, closest) if math.isfinite(wv) else (wv, 0.0, 0.0)
                models.append((k, p, m))
            if not models:
                continue
            total = np.zeros(4)
            for y in pts:
                for x in pts:
                    ranked = sorted(models, key=lambda t: (-(t[2][0] + t[2][1] * x + t[2][2] * y), t[0]))
                    acc = (0.0, 0.0, 0.0, 0.0)
                    for _, p, _ in reversed(ranked):
                        acc = over_px(p, acc)
                    total += acc
            rgba[i, j] = total / (k_sub * k_sub)
    return rgba


# --------------------------------------------------------------------------- carried channels

def naive_carry_over(grid, chans, alphas, kind):
    """One carried channel through ``over``, per pixel, from the rules (docs/channels.md): ``chans[k]``
    is input k's channel (H, W) or None (missing), ``alphas[k]`` the alpha it composites with.
    Colour: sum of T_k c_k with T_k the product of (1 - alpha) in front; data: the value of the first
    input whose alpha is non-zero and that is not behind an opaque pixel (0 where none)."""
    h, w = grid[0][0].shape[:2]
    out = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            t, acc, got = 1.0, 0.0, None
            for c, a in zip(chans, alphas, strict=True):
                if c is not None:
                    if kind == "colour":
                        acc += t * c[i, j]
                    elif got is None and a[i, j] != 0 and t > 0:
                        got = c[i, j]
                t *= 1.0 - a[i, j]
            out[i, j] = acc if kind == "colour" else (0.0 if got is None else got)
    return out


def naive_carry_nearest(grid, chans):
    """One carried channel through ``zmin`` (and a data channel through ``comp``): the value of the
    input that wins the pixel by zmin's key (0 where all are empty or the winner lacks it)."""
    h, w = grid[0][0].shape[:2]
    out = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            keys = [zmin_key(tuple(px[i, j]), zz[i, j], k) for k, (px, zz) in enumerate(grid)]
            best = min(keys)
            if best[0] != 2 and chans[best[2]] is not None:
                out[i, j] = chans[best[2]][i, j]
    return out
