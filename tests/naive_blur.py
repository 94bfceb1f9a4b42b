"""Slow, obviously correct references for the motion-blur kernels (pure Python / numpy)."""
from __future__ import annotations

import math

import numpy as np

from rgbaz.core.model import Layer, Window, union_window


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


def footprint(y, x):
    """The pixels a unit box with top-left corner (y, x) overlaps, with the overlap areas: [((Y, X), area)]."""
    out = []
    for Y in (math.floor(y), math.floor(y) + 1):
        for X in (math.floor(x), math.floor(x) + 1):
            ay = max(0.0, min(y + 1, Y + 1) - max(y, Y))
            ax = max(0.0, min(x + 1, X + 1) - max(x, X))
            if ay * ax > 0:
                out.append(((Y, X), ay * ax))
    return out


def clipped_area(x0, x1, y0, y1, nx, ny, c):
    """Area of the rectangle [x0, x1] x [y0, y1] where nx x + ny y <= c: the polygon clipped by the
    half-plane (Sutherland-Hodgman), then the shoelace formula."""
    if x1 <= x0 or y1 <= y0:
        return 0.0
    poly = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    inside = [nx * px + ny * py <= c for px, py in poly]
    out = []
    for k, (p, q) in enumerate(zip(poly, poly[1:] + poly[:1], strict=True)):
        pin, qin = inside[k], inside[(k + 1) % 4]
        if pin:
            out.append(p)
        if pin != qin:
            fp, fq = nx * p[0] + ny * p[1] - c, nx * q[0] + ny * q[1] - c
            r = fp / (fp - fq)
            out.append((p[0] + r * (q[0] - p[0]), p[1] + r * (q[1] - p[1])))
    if not out:
        return 0.0
    return 0.5 * abs(sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(out, out[1:] + out[:1], strict=True)))


def edge_plane(alpha, i, j):
    """(nx, ny, c) of the straight edge of an opaque surface through pixel (i, j), or None: coverage
    strictly between 0.001 and 0.999 beside a neighbour of at least 0.999; the normal against alpha's Sobel
    gradient (outside the image alpha is 0); c so that the covered part of the unit box has its coverage."""
    h, w = alpha.shape
    a = alpha[i, j]
    if not 1e-3 < a < 0.999:
        return None
    near = [[alpha[y, x] if 0 <= y < h and 0 <= x < w else 0.0 for x in (j - 1, j, j + 1)] for y in (i - 1, i, i + 1)]
    if max(max(r) for r in near) < 0.999:
        return None
    k = [[1, 2, 1], [2, 0, 2], [1, 2, 1]]
    gx = sum((dx - 1) * k[dy][dx] * near[dy][dx] for dy in range(3) for dx in range(3))
    gy = sum((dy - 1) * k[dy][dx] * near[dy][dx] for dy in range(3) for dx in range(3))
    g = math.hypot(gx, gy)
    if g <= 0.5:
        return None
    nx, ny = -gx / g, -gy / g
    lo, hi = -2.0, 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if clipped_area(0, 1, 0, 1, nx, ny, mid) < a else (lo, mid)
    return nx, ny, 0.5 * (lo + hi)


def edge_footprint(y, x, plane):
    """:func:`footprint` of an edge pixel: the area of the box's covered part in each pixel it overlaps."""
    nx, ny, c = plane
    out = []
    for (Y, X), _ in footprint(y, x):
        area = clipped_area(max(X, x) - x, min(X + 1, x + 1) - x, max(Y, y) - y, min(Y + 1, y + 1) - y, nx, ny, c)
        if area > 0:
            out.append(((Y, X), area))
    return out


def area_composite(fragments):
    """Front to back (given in order) over fragments (area w, premultiplied rgba): each takes the pixel area
    nothing nearer has covered first and shows through the nearer ones' mean transparency for the rest."""
    c, free = np.zeros(4), 1.0
    for w, px in fragments:
        in_free = min(w, free)
        under = w - in_free
        covered = 1.0 - free
        tau = min(1.0, max(0.0, 1.0 - c[3] / covered)) if covered > 0 else 1.0
        c = c + (in_free + under * tau) * px
        free -= in_free
    return c


def vector_blur(layer: Layer, u, v, times, weights, static: Layer | None = None, static_depth=False,
                spacing: float = 0.0, edge_step: float = 1.0):
    """Move each non-empty pixel's unit box to p + t (u, v), split it over the pixels it overlaps by area
    (an edge pixel of an opaque surface, :func:`edge_plane`, that moves at most ``edge_step`` px in the
    ``spacing`` between samples: only its covered part, at density rgba / a),
    sort each pixel's fragments by Z (stable in source order), composite them by area front to back,
    average over times.  No hole filling."""
    src = layer.data_window
    rgba = layer.rgba.astype(np.float64)
    z = layer.z.astype(np.float64)
    h, w = src.shape
    hits = []  # (t index, target (y, x) absolute, area, z, source index, rgba)
    for k, t in enumerate(times):
        for i in range(h):
            for j in range(w):
                if np.any(rgba[i, j] != 0):
                    step = math.hypot(u[i, j], v[i, j]) * spacing
                    plane = edge_plane(rgba[..., 3], i, j) if step <= edge_step else None
                    fy, fx = src.y0 + i + t * v[i, j], src.x0 + j + t * u[i, j]
                    cells = footprint(fy, fx) if plane is None else edge_footprint(fy, fx, plane)
                    px = rgba[i, j] if plane is None else rgba[i, j] / rgba[i, j, 3]
                    for tgt, area in cells:
                        hits.append((k, tgt, area, z[i, j], i * w + j, px))
    win = src
    if hits:
        ys, xs = [hh[1][0] for hh in hits], [hh[1][1] for hh in hits]
        win = win.union(Window(min(xs), min(ys), max(xs), max(ys)))
    if static is not None:
        win = win.union(static.data_window)
    srgba, sz = pad(static, win) if static is not None else (None, None)
    H, W = win.shape
    out = np.zeros((H, W, 4))
    for k, wt in enumerate(weights):
        buckets = {}
        for kk, (ty, tx), area, zz, s, px in hits:
            if kk == k:
                buckets.setdefault((ty - win.y0, tx - win.x0), []).append((zz, s, area, px))
        for y in range(H):
            for x in range(W):
                frags = sorted(buckets.get((y, x), []), key=lambda f: (f[0], f[1]))
                if static is not None:
                    zs = sz[y, x] if static_depth else np.inf
                    # static goes before the first fragment it is strictly nearer than
                    n = next((n for n, f in enumerate(frags) if zs < f[0]), len(frags))
                    frags.insert(n, (zs, -1, 1.0, srgba[y, x]))
                out[y, x] += wt * area_composite([(f[2], f[3]) for f in frags])
    return out, win


def disc_alpha(h, w, cx, cy, r, ss=4):
    """Coverage of a disc (centre in pixel coordinates, pixel (i, j) spans [j, j+1] x [i, i+1]) by ss x ss
    supersampling."""
    off = (np.arange(ss) + 0.5) / ss
    ys = (np.arange(h)[:, None] + off[None, :]).reshape(-1)
    xs = (np.arange(w)[:, None] + off[None, :]).reshape(-1)
    inside = ((xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2) <= r * r
    return inside.reshape(h, ss, w, ss).mean(axis=(1, 3))


def _pad_channel(layer: Layer, name: str, win: Window):
    """Layer's channel on ``win`` (float64; None when the layer lacks it; 0 outside its window)."""
    if layer is None or name not in layer.extra:
        return None
    out = np.zeros(win.shape)
    inter = layer.data_window.intersect(win)
    if not inter.is_empty:
        out[inter.slices_in(win)] = layer.extra[name][inter.slices_in(layer.data_window)].astype(np.float64)
    return out


def accumulate_channel(layers, weights, times, centre, name, kind, alpha=None, static=None, static_op="over"):
    """One channel beyond the beauty through sub-frame accumulation, from the rules (docs/channels.md):
    colour-like as :func:`accumulate` does RGB, each sub-frame composited with the static layer
    (``alpha``: the name of the channel's own alpha, else the beauty's A); data: the value of the
    sub-frame nearest ``centre`` (earlier on ties) with alpha there and a value, the static layer's
    where it is nearer (depth), where no sub-frame gives one (over) or where it has alpha (under).
    0 where nothing gives a data value."""
    win = union_window([layer.data_window for layer in layers] + ([static.data_window] if static else []))
    subs = [pad(layer, win) for layer in layers]
    chans = [_pad_channel(layer, name, win) for layer in layers]
    alphas = [_pad_channel(layer, alpha, win) if alpha else rgba[..., 3]
              for layer, (rgba, _) in zip(layers, subs, strict=True)]
    srgba, sz = pad(static, win) if static else (None, None)
    sc = _pad_channel(static, name, win) if static else None
    sa = (_pad_channel(static, alpha, win) if alpha else srgba[..., 3]) if static else None
    order = sorted(range(len(layers)), key=lambda i: (abs(times[i] - centre), i))
    H, W = win.shape
    out = np.zeros((H, W))
    for y in range(H):
        for x in range(W):
            if kind == "data":
                got = None
                for i in order:
                    rgba, z = subs[i]
                    if weights[i] > 0 and not np.isnan(rgba[y, x]).any() and alphas[i][y, x] != 0 \
                            and chans[i] is not None:
                        got, gz = chans[i][y, x], z[y, x]
                        break
                if sc is not None and sa[y, x] != 0:
                    if static_op == "zmin" and (got is None or sz[y, x] < gz) or \
                            static_op == "over" and got is None or static_op == "under":
                        got = sc[y, x]
                out[y, x] = 0.0 if got is None else got
                continue
            total, wsum = 0.0, 0.0
            for i, ((rgba, z), w) in enumerate(zip(subs, weights, strict=True)):
                if np.isnan(rgba[y, x]).any():
                    continue
                c = 0.0 if chans[i] is None else chans[i][y, x]
                a = alphas[i][y, x]
                if static is not None:
                    s = 0.0 if sc is None else sc[y, x]
                    if static_op == "over" or static_op == "zmin" and z[y, x] <= sz[y, x]:
                        c = c + (1 - a) * s
                    else:
                        c = s + (1 - sa[y, x]) * c
                total += w * c
                wsum += w
            out[y, x] = total / wsum if wsum > 0 else np.nan
    return out, win


def vector_front_value(layer: Layer, u, v, times, weights, name, win: Window, alpha=None, static=None,
                       static_op="over", spacing: float = 0.0, edge_step: float = 1.0):
    """A data channel through vector blur, from the rule (docs/channels.md): per pixel of ``win`` the
    value of the front-most footprint landing on it (each non-empty source pixel with alpha, its unit
    box moved to p + t (u, v), at every time with weight; smallest Z, then earlier time, then lower
    source index); the static layer's where it is strictly nearer (zmin) or where nothing lands
    (over), if it has alpha there.  0 where nothing gives a value.  An edge pixel's footprint is its
    covered part, as in :func:`vector_blur`."""
    src = layer.data_window
    rgba = layer.rgba.astype(np.float64)
    a = layer.extra[alpha] if alpha else rgba[..., 3]
    z = layer.z.astype(np.float64) if layer.z is not None else -np.hypot(u, v)
    best = {}
    h, w = src.shape
    for k, (t, wt) in enumerate(zip(times, weights, strict=True)):
        if wt == 0:
            continue
        for i in range(h):
            for j in range(w):
                if not np.any(rgba[i, j] != 0) or a[i, j] == 0:
                    continue
                fy, fx = src.y0 + i + t * v[i, j], src.x0 + j + t * u[i, j]
                step = math.hypot(u[i, j], v[i, j]) * spacing
                plane = edge_plane(rgba[..., 3], i, j) if step <= edge_step else None
                cells = footprint(fy, fx) if plane is None else edge_footprint(fy, fx, plane)
                for (ty, tx), area in cells:
                    if area > 0 and win.y0 <= ty <= win.y1 and win.x0 <= tx <= win.x1:
                        key = (z[i, j], k, i * w + j)
                        if (ty, tx) not in best or key < best[(ty, tx)][0]:
                            best[(ty, tx)] = (key, layer.extra[name][i, j])
    out = np.zeros(win.shape)
    for y in range(win.y0, win.y1 + 1):
        for x in range(win.x0, win.x1 + 1):
            got = best.get((y, x))
            if static is not None and name in static.extra:
                sw = static.data_window
                if sw.y0 <= y <= sw.y1 and sw.x0 <= x <= sw.x1:
                    si, sj = y - sw.y0, x - sw.x0
                    sa = static.extra[alpha][si, sj] if alpha else static.rgba[si, sj, 3]
                    if sa != 0 and (got is None or static_op == "zmin" and static.z[si, sj] < got[0][0]):
                        got = (None, static.extra[name][si, sj])
            out[y - win.y0, x - win.x0] = 0.0 if got is None else got[1]
    return out
