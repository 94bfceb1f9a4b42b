"""numba kernels of motion blur: sub-frame accumulation, vector splatting, feature labelling.

Accumulation (docs/design.md, "Motion blur": several sub-frame buffers filtered into
the output image) adds ``w_i * rgba_i`` of one sub-frame into a float64
accumulator covering the union window, keeps the nearest Z, and leaves a
pixel's NaN colour out (its weight goes to ``missing`` so the result can be
renormalised) instead of spreading it.  With a static layer composited by
depth per sub-frame, the accumulator holds ``sum w_i (C_i - S)`` where
``C_i`` is the depth-ordered ``over`` of sub-frame ``i`` and the static
layer ``S``; ``C_i - S`` is 0 wherever the sub-frame is empty, so only the
sub-frame's own data window is visited.

Vector blur moves every pixel of one frame, as a unit box, to ``p + t (u, v)``
for each time slice ``t`` and splits it over the (up to four) output pixels
it overlaps by area (bilinear weights), so the result is a continuous
function of the motion and its error keeps falling as slices are added
(nearest-pixel splatting stops improving once the slices are closer than a
pixel).  An edge pixel of an opaque surface can move as the straight edge
its coverage says (:func:`edge_plane_pixel`: a half of the box holding the
colour, split by exact areas, :func:`rect_below_line`) instead of as a
box.  The footprints landing on a pixel are sorted by Z and composited
front to back by area (:func:`area_over`): footprints of one surface tile
the pixel and add up, a nearer one hides what lies under it, so a near fast
object smears over the far background and not the other way round.

Half images come in as ``uint16`` views decoded through
:data:`rgbaz.kernels.half.HALF_TO_FLOAT`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from .jit import inline, parallel, serial


# --------------------------------------------------------------------------- accumulation


@inline
def add_weighted(acc, y, x, w, r, g, b, a):
    """``acc[y, x] += w * (r, g, b, a)``."""
    acc[y, x, 0] += w * r
    acc[y, x, 1] += w * g
    acc[y, x, 2] += w * b
    acc[y, x, 3] += w * a


@serial
def accumulate_pixel(acc, zacc, missing, y, x, r, g, b, a, z, w, depth_static, srgba, sz):
    """Add ``w * C`` of one sub-frame pixel into the accumulator; 1 if its colour is NaN (left out).

    ``C`` is the premultiplied pixel, or with ``depth_static`` the nearer of
    it and the static pixel ``S`` composited ``over`` the farther, minus
    ``S`` (ties go to the sub-frame, the earlier input).  Z keeps the
    minimum; a NaN Z is ignored.
    """
    if r != r or g != g or b != b or a != a:
        missing[y, x] += w
        return 1
    if z < zacc[y, x]:
        zacc[y, x] = z
    if depth_static:
        sr = np.float64(srgba[y, x, 0])
        sg = np.float64(srgba[y, x, 1])
        sb = np.float64(srgba[y, x, 2])
        sa = np.float64(srgba[y, x, 3])
        if z <= sz[y, x] or sz[y, x] != sz[y, x]:
            # moving over static: C - S = M - a S
            add_weighted(acc, y, x, w, r - a * sr, g - a * sg, b - a * sb, a - a * sa)
        else:
            # static over moving: C - S = (1 - a_S) M
            add_weighted(acc, y, x, w * (1.0 - sa), r, g, b, a)
    else:
        add_weighted(acc, y, x, w, r, g, b, a)
    return 0


@parallel
def accumulate_float(acc, zacc, missing, rgba, z, has_z, w, oy, ox, depth_static, srgba, sz, nan_rows):
    """Accumulate a float32 sub-frame whose row 0, column 0 sits at ``(oy, ox)`` of the accumulator."""
    h = rgba.shape[0]
    wd = rgba.shape[1]
    for i in prange(h):
        n = 0
        for j in range(wd):
            zz = np.float64(z[i, j]) if has_z else np.inf
            n += accumulate_pixel(acc, zacc, missing, i + oy, j + ox,
                                  np.float64(rgba[i, j, 0]), np.float64(rgba[i, j, 1]),
                                  np.float64(rgba[i, j, 2]), np.float64(rgba[i, j, 3]),
                                  zz, w, depth_static, srgba, sz)
        nan_rows[i] = n


@parallel
def accumulate_half(acc, zacc, missing, bits, lut, z, has_z, w, oy, ox, depth_static, srgba, sz, nan_rows):
    """:func:`accumulate_float` for a half sub-frame given as a ``uint16`` view."""
    h = bits.shape[0]
    wd = bits.shape[1]
    for i in prange(h):
        n = 0
        for j in range(wd):
            zz = np.float64(z[i, j]) if has_z else np.inf
            n += accumulate_pixel(acc, zacc, missing, i + oy, j + ox,
                                  np.float64(lut[bits[i, j, 0]]), np.float64(lut[bits[i, j, 1]]),
                                  np.float64(lut[bits[i, j, 2]]), np.float64(lut[bits[i, j, 3]]),
                                  zz, w, depth_static, srgba, sz)
        nan_rows[i] = n


@parallel
def finish_accumulation(acc, missing, add_static, srgba, out):
    """``out = acc / (1 - missing)`` (+ ``S`` with a depth-composited static layer); NaN where nothing was valid."""
    h = acc.shape[0]
    wd = acc.shape[1]
    for i in prange(h):
        for j in range(wd):
            valid = 1.0 - missing[i, j]
            for k in range(4):
                if valid > 1e-12:
                    v = acc[i, j, k] / valid
                else:
                    v = np.nan
                if add_static:
                    v += np.float64(srgba[i, j, k])
                out[i, j, k] = v


# --------------------------------------------------------------------------- vector blur

#: an edge pixel of an opaque surface is modelled as a straight edge when a neighbour is at least this opaque
OPAQUE = 0.999
#: and its coverage is between these (outside them the pixel is a uniform box)
EDGE_MIN, EDGE_MAX = 1e-3, 0.999


@inline
def _ramp_integral(s, top):
    """The integral from 0 to ``s`` of ``clamp(sigma, 0, top)`` d sigma."""
    if s <= 0.0:
        return 0.0
    if s < top:
        return 0.5 * s * s
    return 0.5 * top * top + top * (s - top)


@inline
def _below_line_x(x0, x1, y0, y1, nx, ny, c):
    """Area of ``[x0, x1] x [y0, y1]`` where ``nx x + ny y <= c``, integrated over x (needs ``|ny| >= |nx|``)."""
    top = y1 - y0
    if ny > 0.0:  # y <= (c - nx x) / ny: a length of clamp(alpha x + beta, 0, top)
        alpha = -nx / ny
        beta = c / ny - y0
    else:  # y >= (c - nx x) / ny
        alpha = nx / ny
        beta = y1 - c / ny
    if alpha == 0.0:
        return (x1 - x0) * min(max(beta, 0.0), top)
    return (_ramp_integral(alpha * x1 + beta, top) - _ramp_integral(alpha * x0 + beta, top)) / alpha


@inline
def rect_below_line(x0, x1, y0, y1, nx, ny, c):
    """Area of the rectangle ``[x0, x1] x [y0, y1]`` on the side ``nx x + ny y <= c`` of a line (unit normal).

    Exact: the covered length across the rectangle is a clamped linear function, integrated in closed
    form along the axis the line is closer to (so the slope stays at most 1).

    >>> float(rect_below_line(0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.25))  # y <= 0.25 of the unit square
    0.25
    """
    if x1 <= x0 or y1 <= y0:
        return 0.0
    if abs(ny) >= abs(nx):
        return _below_line_x(x0, x1, y0, y1, nx, ny, c)
    return _below_line_x(y0, y1, x0, x1, ny, nx, c)


@serial
def edge_plane_pixel(rgba, i, j, out):
    """The straight edge through source pixel ``(i, j)`` of an opaque surface, or none.

    A pixel whose coverage ``a`` is partial (:data:`EDGE_MIN` .. :data:`EDGE_MAX`) next to an opaque one
    (:data:`OPAQUE`) is the edge of an opaque surface crossing it: its covered part is the half of the unit
    box ``n . p <= c`` (``n``, the unit normal, against the Sobel gradient of alpha; ``c`` such that the
    area is ``a``, by bisection) holding the pixel's colour at density ``rgba / a``.  Writes
    ``(nx, ny, c, 1 / a)`` into ``out``, or ``(0, 0, 0, 1)`` for a uniform box (translucent pixels, thin
    features, a flat alpha).
    """
    h = rgba.shape[0]
    wd = rgba.shape[1]
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    out[3] = 1.0
    a = rgba[i, j, 3]
    if not (a > EDGE_MIN and a < EDGE_MAX):
        return
    gx = 0.0
    gy = 0.0
    opaque = False
    for di in range(-1, 2):
        for dj in range(-1, 2):
            y = i + di
            x = j + dj
            an = rgba[y, x, 3] if (y >= 0 and x >= 0 and y < h and x < wd) else 0.0
            if an >= OPAQUE:
                opaque = True
            k = 2.0 if (di == 0 or dj == 0) else 1.0
            gx += dj * k * an
            gy += di * k * an
    g = math.sqrt(gx * gx + gy * gy)
    if not opaque or not (g > 0.5 and g < np.inf):  # (an infinite alpha has no edge direction)
        return
    nx = -gx / g
    ny = -gy / g
    lo = min(0.0, nx) + min(0.0, ny)
    hi = max(0.0, nx) + max(0.0, ny)
    for _ in range(48):
        mid = 0.5 * (lo + hi)
        if rect_below_line(0.0, 1.0, 0.0, 1.0, nx, ny, mid) < a:
            lo = mid
        else:
            hi = mid
    out[0] = nx
    out[1] = ny
    out[2] = 0.5 * (lo + hi)
    out[3] = 1.0 / a


@parallel
def edge_planes(rgba, planes):
    """:func:`edge_plane_pixel` of every source pixel into ``planes`` ``(h, w, 4)``."""
    for i in prange(rgba.shape[0]):
        for j in range(rgba.shape[1]):
            edge_plane_pixel(rgba, i, j, planes[i, j])


@serial
def bucket_samples(rgba, z, u, v, t, oy, ox, out_h, out_w, offsets, order, target, wts, cover, planes):
    """Scatter pass of one time slice: each source pixel's box footprint split over the output pixels.

    Source pixel ``(i, j)`` (the unit box ``[j, j+1] x [i, i+1]``) moves to
    ``(i + t v, j + t u)`` (output coordinates, source origin at ``(oy, ox)``)
    and overlaps up to four output pixels; entry ``4 s + k`` (source index
    ``s``, corner ``k``) gets the overlap area in ``wts`` (bilinear weights,
    summing to 1; for an edge pixel with a plane in ``planes``
    (:func:`edge_planes`) the area of its covered part there, summing to its
    coverage) and its output pixel in ``target`` (-1: empty source,
    outside the output, or zero overlap).  ``cover`` gets every source
    pixel's overlap, empty ones included (what moved onto each output
    pixel: less than 1 where an object left and nothing took its place).
    ``offsets`` (``out_h * out_w + 1``) and ``order`` (entries) describe the
    entries of every output pixel, nearest Z first; equal Z keeps source
    order (deterministic).
    """
    h = rgba.shape[0]
    wd = rgba.shape[1]
    npx = out_h * out_w
    for k in range(npx + 1):
        offsets[k] = 0
    for k in range(npx):
        cover[k] = 0.0
    for i in range(h):
        for j in range(wd):
            s = i * wd + j
            for k in range(4):
                target[4 * s + k] = -1
                wts[4 * s + k] = 0.0
            fy = i + oy + t * v[i, j]
            fx = j + ox + t * u[i, j]
            if fy != fy or fx != fx:
                continue
            y0 = math.floor(fy)
            x0 = math.floor(fx)
            dy = fy - y0
            dx = fx - x0
            empty = (rgba[i, j, 0] == 0.0 and rgba[i, j, 1] == 0.0 and rgba[i, j, 2] == 0.0
                     and rgba[i, j, 3] == 0.0)
            nx = planes[i, j, 0]
            ny = planes[i, j, 1]
            edge = nx != 0.0 or ny != 0.0
            for k in range(4):
                ty = int(y0) + (k >> 1)
                tx = int(x0) + (k & 1)
                wy = dy if (k >> 1) else 1.0 - dy
                wx = dx if (k & 1) else 1.0 - dx
                wk = wy * wx
                if not wk > 0.0 or ty < 0 or tx < 0 or ty >= out_h or tx >= out_w:
                    continue
                p = ty * out_w + tx
                cover[p] += wk
                if empty:
                    continue
                if edge:  # the covered part of the box: the overlap, in the box's own coordinates, below its edge
                    ax = (k & 1) - dx
                    ay = (k >> 1) - dy
                    wk = rect_below_line(max(ax, 0.0), min(ax + 1.0, 1.0), max(ay, 0.0), min(ay + 1.0, 1.0),
                                         nx, ny, planes[i, j, 2])
                    if not wk > 0.0:
                        continue
                target[4 * s + k] = p
                wts[4 * s + k] = wk
                offsets[p + 1] += 1
    for k in range(npx):
        offsets[k + 1] += offsets[k]
    # fill, using offsets[p] as a cursor, then restore it
    for e in range(4 * h * wd):
        p = target[e]
        if p >= 0:
            order[offsets[p]] = e
            offsets[p] += 1
    for k in range(npx, 0, -1):
        offsets[k] = offsets[k - 1]
    offsets[0] = 0
    # insertion sort of each bucket by Z (buckets are small: a few overlapping footprints)
    for p in range(npx):
        a0 = offsets[p]
        a1 = offsets[p + 1]
        for m in range(a0 + 1, a1):
            e = order[m]
            s = e >> 2
            zs = z[s // wd, s % wd]
            q = m - 1
            while q >= a0 and z[(order[q] >> 2) // wd, (order[q] >> 2) % wd] > zs:
                order[q + 1] = order[q]
                q -= 1
            order[q + 1] = e


@serial
def fill_hole(rgba, z, u, v, si, sj, ahead, out_px):
    """Colour for the part of an output pixel that nothing moved onto although its source pixel was not empty.

    The object that was there has moved on; what it uncovered is the
    background it leaves behind, so the nearest farther (or empty) source
    pixel is looked for from ``(si, sj)`` against the direction the object
    went (``ahead`` = +1 when it moved along its vector, -1 when against
    it, i.e. at times before the frame's), then, failing that, the other
    way.  Writes rgba and Z into ``out_px``; returns False when no such
    pixel is found within the motion's length.
    """
    h = rgba.shape[0]
    wd = rgba.shape[1]
    du = u[si, sj]
    dv = v[si, sj]
    n = math.sqrt(du * du + dv * dv)
    if not n > 0.0:
        return False
    zp = z[si, sj]
    steps = int(math.ceil(n)) + 2
    for sign in (-ahead, ahead):
        for k in range(1, steps + 1):
            y = int(math.floor(si + sign * k * dv / n + 0.5))
            x = int(math.floor(sj + sign * k * du / n + 0.5))
            if y < 0 or x < 0 or y >= h or x >= wd:
                break
            empty = (rgba[y, x, 0] == 0.0 and rgba[y, x, 1] == 0.0 and rgba[y, x, 2] == 0.0
                     and rgba[y, x, 3] == 0.0)
            if empty or z[y, x] > zp:
                for c in range(4):
                    out_px[c] = rgba[y, x, c]
                out_px[4] = z[y, x] if not empty else np.inf
                return True
    return False


@inline
def area_over(cr, cg, cb, ca, free, px, w, density=1.0):
    """Front-to-back step for a footprint covering area ``w`` of the pixel with premultiplied ``px``
    (per unit area: ``density * px``; an edge pixel's covered part has ``1 / coverage``).

    ``free`` is the area no nearer footprint has covered yet.  The footprint
    takes free area first (footprints of one surface tile the pixel, so
    they add up); whatever of it is left lies under the nearer ones and
    shows through their mean transparency there.  With ``w = 1`` this is
    ``over``; footprints that do not overlap simply add.
    """
    f = min(w, free)
    g = w - f
    k = f
    if g > 0.0:
        covered = 1.0 - free
        tau = 1.0 - ca / covered if covered > 0.0 else 1.0
        if tau < 0.0:
            tau = 0.0
        elif tau > 1.0:
            tau = 1.0
        k += g * tau
    k *= density
    return cr + k * px[0], cg + k * px[1], cb + k * px[2], ca + k * px[3], free - f


@parallel
def composite_slice(rgba, z, u, v, ahead, oy, ox, offsets, order, wts, cover, weight, static_mode, srgba, sz,
                    fill_holes, acc, zacc, scratch, planes):
    """Area-weighted front-to-back composite of each output pixel's footprints of one slice, added with ``weight``.

    ``static_mode`` 0: no static layer; 1: the static pixel (area 1) is
    behind every footprint (``over``); 2: it is placed among them by its Z.
    With ``fill_holes`` and no static layer, the area nothing moved onto
    (``1 - cover``) of a pixel whose source was not empty is filled from
    :func:`fill_hole` at that pixel's Z; with a static layer the static
    layer is what shows there.  ``scratch`` is ``(out_h, 5)`` float64
    workspace (one row per output row).
    """
    out_h = acc.shape[0]
    out_w = acc.shape[1]
    h = rgba.shape[0]
    wd = rgba.shape[1]
    for y in prange(out_h):
        for x in range(out_w):
            p = y * out_w + x
            cr = 0.0
            cg = 0.0
            cb = 0.0
            ca = 0.0
            free = 1.0
            zmin = np.inf
            static_done = static_mode == 0
            zs = np.inf
            if static_mode == 2:
                zs = sz[y, x]
            a0 = offsets[p]
            a1 = offsets[p + 1]
            hole = 0.0
            fz = np.inf
            if fill_holes and static_mode == 0 and cover[p] < 1.0:
                si = y - oy
                sj = x - ox
                if si >= 0 and sj >= 0 and si < h and sj < wd:
                    if not (rgba[si, sj, 0] == 0.0 and rgba[si, sj, 1] == 0.0
                            and rgba[si, sj, 2] == 0.0 and rgba[si, sj, 3] == 0.0):
                        if fill_hole(rgba, z, u, v, si, sj, ahead, scratch[y]):
                            hole = 1.0 - cover[p]
                            fz = scratch[y, 4]
            for m in range(a0, a1):
                e = order[m]
                s = e >> 2
                i = s // wd
                j = s % wd
                zz = z[i, j]
                if hole > 0.0 and fz < zz:
                    cr, cg, cb, ca, free = area_over(cr, cg, cb, ca, free, scratch[y], hole)
                    if fz < zmin:
                        zmin = fz
                    hole = 0.0
                if not static_done and zs < zz:
                    cr, cg, cb, ca, free = area_over(cr, cg, cb, ca, free, srgba[y, x], 1.0)
                    if zs < zmin:
                        zmin = zs
                    static_done = True
                cr, cg, cb, ca, free = area_over(cr, cg, cb, ca, free, rgba[i, j], wts[e], planes[i, j, 3])
                if zz < zmin:
                    zmin = zz
            if hole > 0.0:
                cr, cg, cb, ca, free = area_over(cr, cg, cb, ca, free, scratch[y], hole)
                if fz < zmin:
                    zmin = fz
            if not static_done:
                cr, cg, cb, ca, free = area_over(cr, cg, cb, ca, free, srgba[y, x], 1.0)
                if static_mode == 2 and zs < zmin:
                    zmin = zs
            acc[y, x, 0] += weight * cr
            acc[y, x, 1] += weight * cg
            acc[y, x, 2] += weight * cb
            acc[y, x, 3] += weight * ca
            if zmin < zacc[y, x]:
                zacc[y, x] = zmin


# --------------------------------------------------------------------------- features (strobing)

@serial
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@serial
def label_components(mask, labels, parent, newlab):
    """8-connected components of ``mask`` (two-pass union-find); labels 1..n, 0 = background.

    ``parent`` and ``newlab`` are int64 workspaces of ``mask.size + 1`` entries.
    Returns n.
    """
    h = mask.shape[0]
    w = mask.shape[1]
    nxt = 1
    parent[0] = 0
    for i in range(h):
        for j in range(w):
            labels[i, j] = 0
            if not mask[i, j]:
                continue
            best = 0
            # already visited neighbours: W, NW, N, NE
            for di, dj in ((0, -1), (-1, -1), (-1, 0), (-1, 1)):
                y = i + di
                x = j + dj
                if y < 0 or x < 0 or x >= w:
                    continue
                lab = labels[y, x]
                if lab == 0:
                    continue
                if best == 0:
                    best = lab
                else:
                    ra = _find(parent, best)
                    rb = _find(parent, lab)
                    if ra != rb:
                        if ra < rb:
                            parent[rb] = ra
                        else:
                            parent[ra] = rb
            if best == 0:
                parent[nxt] = nxt
                best = nxt
                nxt += 1
            labels[i, j] = best
    # consecutive labels: a root is the smallest label of its set, so it is renumbered first
    n = 0
    for lab in range(1, nxt):
        r = _find(parent, lab)
        if r == lab:
            n += 1
            newlab[lab] = n
        else:
            newlab[lab] = newlab[r]
    for i in range(h):
        for j in range(w):
            if labels[i, j] != 0:
                labels[i, j] = newlab[labels[i, j]]
    return n


@serial
def component_stats(labels, alpha, n, ox, oy, dirs, stats):
    """Per component: pixel count, alpha sum, alpha-weighted x and y sums, projected ranges.

    ``stats`` is ``(n, 4 + 2 K)`` float64 for ``K = len(dirs)`` unit
    directions: columns 4 + 2k and 5 + 2k hold the min and max of
    ``(x, y) . dirs[k]`` over the component's pixel centres, in absolute
    pixel coordinates (the array's origin is ``(ox, oy)``).
    """
    nd = dirs.shape[0]
    for lab in range(n):
        stats[lab, 0] = 0.0
        stats[lab, 1] = 0.0
        stats[lab, 2] = 0.0
        stats[lab, 3] = 0.0
        for k in range(nd):
            stats[lab, 4 + 2 * k] = np.inf
            stats[lab, 5 + 2 * k] = -np.inf
    for i in range(labels.shape[0]):
        for j in range(labels.shape[1]):
            lab = labels[i, j] - 1
            if lab < 0:
                continue
            a = np.float64(alpha[i, j])
            x = j + ox + 0.5
            y = i + oy + 0.5
            stats[lab, 0] += 1.0
            stats[lab, 1] += a
            stats[lab, 2] += a * x
            stats[lab, 3] += a * y
            for k in range(nd):
                d = x * dirs[k, 0] + y * dirs[k, 1]
                if d < stats[lab, 4 + 2 * k]:
                    stats[lab, 4 + 2 * k] = d
                if d > stats[lab, 5 + 2 * k]:
                    stats[lab, 5 + 2 * k] = d
