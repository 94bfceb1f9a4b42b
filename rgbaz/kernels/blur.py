"""numba kernels of motion blur: sub-frame accumulation, vector splatting, feature labelling.

Accumulation (seed A.3, "multiple frame buffers ... filtered to form the
final output image") adds ``w_i * rgba_i`` of one sub-frame into a float64
accumulator covering the union window, keeps the nearest Z, and leaves a
pixel's NaN colour out (its weight goes to ``missing`` so the result can be
renormalised) instead of spreading it.  With a static layer composited by
depth per sub-frame, the accumulator holds ``sum w_i (C_i - S)`` where
``C_i`` is the depth-ordered ``over`` of sub-frame ``i`` and the static
layer ``S``; ``C_i - S`` is 0 wherever the sub-frame is empty, so only the
sub-frame's own data window is visited.

Vector blur scatters every pixel of one frame to ``p + t (u, v)`` for each
time slice ``t``, sorts the samples landing on a pixel by Z and composites
them front to back (``over``), so a near fast object smears over the far
background and not the other way round.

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

@serial
def bucket_samples(rgba, z, u, v, t, oy, ox, out_h, out_w, offsets, order, target):
    """Scatter pass of one time slice: counting sort of the source pixels by target pixel, then by Z.

    Source pixel ``(i, j)`` lands on ``round(i + t v), round(j + t u)``
    (in output coordinates, source origin at ``(oy, ox)``).  Empty pixels
    and pixels landing outside the output are left out (``target = -1``).
    ``offsets`` (``out_h * out_w + 1``) and ``order`` (source indices)
    describe the samples of every output pixel, nearest Z first; equal Z
    keeps source order (deterministic).
    """
    h = rgba.shape[0]
    wd = rgba.shape[1]
    npx = out_h * out_w
    for k in range(npx + 1):
        offsets[k] = 0
    for i in range(h):
        for j in range(wd):
            s = i * wd + j
            target[s] = -1
            if (rgba[i, j, 0] == 0.0 and rgba[i, j, 1] == 0.0 and rgba[i, j, 2] == 0.0
                    and rgba[i, j, 3] == 0.0):
                continue
            ty = math.floor(i + oy + t * v[i, j] + 0.5)
            tx = math.floor(j + ox + t * u[i, j] + 0.5)
            if ty != ty or tx != tx or ty < 0 or tx < 0 or ty >= out_h or tx >= out_w:
                continue
            p = int(ty) * out_w + int(tx)
            target[s] = p
            offsets[p + 1] += 1
    for k in range(npx):
        offsets[k + 1] += offsets[k]
    # fill, using offsets[p] as a cursor, then restore it
    for s in range(h * wd):
        p = target[s]
        if p >= 0:
            order[offsets[p]] = s
            offsets[p] += 1
    for k in range(npx, 0, -1):
        offsets[k] = offsets[k - 1]
    offsets[0] = 0
    # insertion sort of each bucket by Z (buckets are small: a few overlapping samples)
    for p in range(npx):
        a0 = offsets[p]
        a1 = offsets[p + 1]
        for m in range(a0 + 1, a1):
            s = order[m]
            zs = z[s // wd, s % wd]
            q = m - 1
            while q >= a0 and z[order[q] // wd, order[q] % wd] > zs:
                order[q + 1] = order[q]
                q -= 1
            order[q + 1] = s


@serial
def fill_hole(rgba, z, u, v, si, sj, out_px):
    """Colour for an output pixel that no sample reached although its source pixel was not empty.

    The object that was there has moved away; what was behind it is
    unknown, so the nearest farther (or empty) source pixel along that
    object's motion, on either side, stands in for the uncovered
    background.  Writes rgba and Z into ``out_px``; returns False when no
    such pixel is found within the motion's length.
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
    for k in range(1, steps + 1):
        for sign in (1.0, -1.0):
            y = int(math.floor(si + sign * k * dv / n + 0.5))
            x = int(math.floor(sj + sign * k * du / n + 0.5))
            if y < 0 or x < 0 or y >= h or x >= wd:
                continue
            empty = (rgba[y, x, 0] == 0.0 and rgba[y, x, 1] == 0.0 and rgba[y, x, 2] == 0.0
                     and rgba[y, x, 3] == 0.0)
            if empty or z[y, x] > zp:
                for c in range(4):
                    out_px[c] = rgba[y, x, c]
                out_px[4] = z[y, x] if not empty else np.inf
                return True
    return False


@inline
def over_behind(cr, cg, cb, ca, px):
    """The front-to-back ``over`` step: the running result ``(cr, cg, cb, ca)`` over the pixel ``px``
    (4 values, premultiplied) behind it."""
    t = 1.0 - ca
    return cr + t * px[0], cg + t * px[1], cb + t * px[2], ca + t * px[3]


@parallel
def composite_slice(rgba, z, u, v, oy, ox, offsets, order, weight, static_mode, srgba, sz,
                    fill_holes, acc, zacc, scratch):
    """Front-to-back ``over`` of each output pixel's samples of one slice, added with ``weight``.

    ``static_mode`` 0: no static layer; 1: the static pixel is behind every
    sample (``over``); 2: it is placed among the samples by its Z.  ``scratch``
    is ``(out_h, 5)`` float64 workspace for hole filling (one row per thread's row).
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
            zmin = np.inf
            static_done = static_mode == 0
            zs = np.inf
            if static_mode == 2:
                zs = sz[y, x]
            a0 = offsets[p]
            a1 = offsets[p + 1]
            if a0 == a1 and fill_holes:
                si = y - oy
                sj = x - ox
                if si >= 0 and sj >= 0 and si < h and sj < wd:
                    if not (rgba[si, sj, 0] == 0.0 and rgba[si, sj, 1] == 0.0
                            and rgba[si, sj, 2] == 0.0 and rgba[si, sj, 3] == 0.0):
                        if fill_hole(rgba, z, u, v, si, sj, scratch[y]):
                            fz = scratch[y, 4]
                            if not static_done and zs < fz:
                                cr, cg, cb, ca = over_behind(cr, cg, cb, ca, srgba[y, x])
                                if zs < zmin:
                                    zmin = zs
                                static_done = True
                            cr, cg, cb, ca = over_behind(cr, cg, cb, ca, scratch[y])
                            if fz < zmin:
                                zmin = fz
            for m in range(a0, a1):
                s = order[m]
                i = s // wd
                j = s % wd
                zz = z[i, j]
                if not static_done and zs < zz:
                    cr, cg, cb, ca = over_behind(cr, cg, cb, ca, srgba[y, x])
                    if zs < zmin:
                        zmin = zs
                    static_done = True
                cr, cg, cb, ca = over_behind(cr, cg, cb, ca, rgba[i, j])
                if zz < zmin:
                    zmin = zz
            if not static_done:
                cr, cg, cb, ca = over_behind(cr, cg, cb, ca, srgba[y, x])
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
