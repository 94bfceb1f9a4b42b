"""numba kernels of billboard cards (docs/cards.md): rasterising textured quads into layers.

A card arrives here as one row of a parameter table (built by
:mod:`rgbaz.ops.cards`, layout ``P_*`` below):

* a 3x3 homography from continuous pixel position to texture position,
  ``(s', t', q') = H (x, y, 1)``, ``s = s'/q'``, ``t = t'/q'`` (exact for
  perspective and orthographic cameras: a plane maps to the image plane
  by a projective map);
* camera depth as an affine function of texture position, ``z = D . (s, t, 1)``,
  and so as a ratio of affine functions of pixel position;
* the card's visible outline on screen, a convex polygon of up to
  ``MAX_EDGES`` edges as half-planes ``a x + b y + c >= 0`` (the part of the
  quad whose texture is not empty, clipped at the near plane in camera space
  by the caller), and that texture rectangle;
* its pixel bounding box, colour multipliers and its texture pyramid (each
  level's texels, and per texel two bounds: the texture's peak and its local
  roughness around it, see ``rgbaz.ops.cards.bound_levels``).

Per pixel (:func:`card_pixel`):

* **coverage** is the exact area of the pixel square clipped by the
  outline's half-planes (Sutherland-Hodgman), not a count of samples;
* **Z** is the closest depth over the covered part: depth along a plane is
  monotonic along any screen line, so its minimum over the convex covered
  polygon is at one of the polygon's vertices (the closest filter of
  rendered layers, exactly);
* **colour** is the texture integrated over the covered part: ``Kx x Ky``
  sample positions on a regular grid in the pixel are mapped through the
  homography (perspective-correct) and looked up bilinearly in a mip level
  chosen from the pixel's footprint in texture space along each screen axis
  (anisotropic: ``Kx`` follows the footprint along x, ``Ky`` along y), and the
  samples that fall on the card are averaged.  The result is multiplied by
  the coverage, so an edge pixel gets the exact covered area times the
  texture's mean over the covered part.  (A regular grid, not a jittered or
  n-rooks one: its tensor-product midpoint rule integrates the bilinear
  texture's patches best, measured against the supersampled reference.)
  The texture bounds at the pixel's footprint decide first: no value there,
  the pixel is empty; flat, one sample; smooth, 2 x 2.

The drivers composite every card covering a pixel in depth order
(:func:`render_rows`): each row's fragments are gathered, grouped by pixel
with a stable counting sort, ordered by Z with a stable insertion sort (ties:
the earlier card wins) and either composited front to back with ``over``
(flat output), counted (deep, pass 1), or written as deep samples (pass 2).
Rows are handled by interleaved chunks, each with its own scratch
(preallocated by the caller), so the work is parallel and the memory bounded
by one row's fragments per chunk.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

# the card table's layout, the modes and the fragment record live in codes: the wrappers use them without numba
from .codes import (AFFINE_BEND, F_A, F_CARD, F_R, F_X, F_Z, MAX_EDGES, MAX_POLY, MODE_COUNT,  # noqa: F401
                    MODE_DEEP, MODE_FLAT, NFRAG, NPARAM, P_BOX, P_D, P_E, P_H, P_LEV, P_MUL, P_NE, P_NLEV, P_RECT,
                    P_ZN, P_ZNEAR)
from .jit import SERIAL, parallel, serial

#: the per-pixel function takes many arrays: inlined into the row driver (numba IR inlining), as
#: in :mod:`rgbaz.kernels.deep`, since a call per fragment passing the tables costs more than its work
pixel = numba.njit(inline="always", **SERIAL)



@serial
def bilinear(atlas, off, w, h, s, t):
    """Premultiplied RGBA at texture position (s, t) in [0, 1]^2 of one level (texel centres at
    ``(i + 0.5) / w``), clamped to the edge texels.  The weights are float64, so that they sum to
    exactly 1 after rounding: an opaque texture gives alpha 1, not 1 - ulp."""
    u = s * w - 0.5
    v = t * h - 0.5
    fi = math.floor(u)
    fj = math.floor(v)
    fu = u - fi
    fv = v - fj
    i0 = int(fi)
    j0 = int(fj)
    i1 = i0 + 1
    j1 = j0 + 1
    # (s, t) is inside [0, 1]^2, so only these two clamps can apply at each end
    if i0 < 0:
        i0 = 0
    if j0 < 0:
        j0 = 0
    if i1 > w - 1:
        i1 = w - 1
    if j1 > h - 1:
        j1 = h - 1
    w00 = (1.0 - fu) * (1.0 - fv)
    w10 = fu * (1.0 - fv)
    w01 = (1.0 - fu) * fv
    w11 = fu * fv
    a00 = off + j0 * w + i0
    a10 = off + j0 * w + i1
    a01 = off + j1 * w + i0
    a11 = off + j1 * w + i1
    r = w00 * atlas[a00, 0] + w10 * atlas[a10, 0] + w01 * atlas[a01, 0] + w11 * atlas[a11, 0]
    g = w00 * atlas[a00, 1] + w10 * atlas[a10, 1] + w01 * atlas[a01, 1] + w11 * atlas[a11, 1]
    b = w00 * atlas[a00, 2] + w10 * atlas[a10, 2] + w01 * atlas[a01, 2] + w11 * atlas[a11, 2]
    a = w00 * atlas[a00, 3] + w10 * atlas[a10, 3] + w01 * atlas[a01, 3] + w11 * atlas[a11, 3]
    return r, g, b, a


@serial
def clip_polygon(src, n, dst, a, b, c):
    """Sutherland-Hodgman: the part of polygon ``src[:, :n]`` where ``a x + b y + c >= 0``, into ``dst``."""
    m = 0
    if n == 0:
        return 0
    px = src[0, n - 1]
    py = src[1, n - 1]
    pe = a * px + b * py + c
    for i in range(n):
        qx = src[0, i]
        qy = src[1, i]
        qe = a * qx + b * qy + c
        if qe >= 0.0:
            if pe < 0.0:
                f = pe / (pe - qe)
                dst[0, m] = px + f * (qx - px)
                dst[1, m] = py + f * (qy - py)
                m += 1
            dst[0, m] = qx
            dst[1, m] = qy
            m += 1
        elif pe >= 0.0:
            f = pe / (pe - qe)
            dst[0, m] = px + f * (qx - px)
            dst[1, m] = py + f * (qy - py)
            m += 1
        px = qx
        py = qy
        pe = qe
    return m


@serial
def texture_at(P, c, x, y):
    """Texture position (s, t) and camera depth at continuous pixel position (x, y); ok False where
    the line of sight is parallel to the card."""
    q = P[c, 6] * x + P[c, 7] * y + P[c, 8]
    if q == 0.0:
        return 0.0, 0.0, 0.0, False
    inv = 1.0 / q
    s = (P[c, 0] * x + P[c, 1] * y + P[c, 2]) * inv
    t = (P[c, 3] * x + P[c, 4] * y + P[c, 5]) * inv
    z = (P[c, P_ZN] * x + P[c, P_ZN + 1] * y + P[c, P_ZN + 2]) * inv
    return s, t, z, True


@serial
def depth_at(P, c, x, y):
    """Camera depth of the card's plane at continuous pixel position (x, y) (+inf if parallel)."""
    q = P[c, 6] * x + P[c, 7] * y + P[c, 8]
    if q == 0.0:
        return np.inf
    return (P[c, P_ZN] * x + P[c, P_ZN + 1] * y + P[c, P_ZN + 2]) / q


@serial
def texture_jacobian(P, c, x, y):
    """Texture position (s, t) at pixel position (x, y), its derivatives along screen x and y, and
    the relative change of the homography's denominator over one pixel (how far from affine the map
    is there); ok False where the sight line is parallel."""
    q = P[c, 6] * x + P[c, 7] * y + P[c, 8]
    if q == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.inf, False
    inv = 1.0 / q
    s = (P[c, 0] * x + P[c, 1] * y + P[c, 2]) * inv
    t = (P[c, 3] * x + P[c, 4] * y + P[c, 5]) * inv
    dsx = (P[c, 0] - s * P[c, 6]) * inv
    dtx = (P[c, 3] - t * P[c, 6]) * inv
    dsy = (P[c, 1] - s * P[c, 7]) * inv
    dty = (P[c, 4] - t * P[c, 7]) * inv
    bend = (abs(P[c, 6]) + abs(P[c, 7])) * abs(inv)
    return s, t, dsx, dtx, dsy, dty, bend, True


@serial
def level_for(size, nlev):
    """The first mip level whose texels are at least ``size`` level-0 texels (levels halve)."""
    lv = 0
    span = 1.0
    while span < size and lv < nlev - 1:
        span *= 2.0
        lv += 1
    return lv


@serial
def sampling(fx, fy, nlev, kmin, kmax, density):
    """Mip level and samples per axis for a footprint of (fx, fy) level-0 texels per pixel.

    The level is the finest one on which ``kmax`` samples per axis are no
    further apart than a texel (level 0 up to ``kmax`` texels per pixel);
    ``density`` samples per texel of that level, at least ``kmin`` and at
    most ``kmax`` per axis.
    """
    level = level_for(max(fx, fy) / kmax, nlev)
    scale = density / (1 << level)
    kx = int(math.ceil(fx * scale - 1e-9))
    ky = int(math.ceil(fy * scale - 1e-9))
    kx = min(max(kx, kmin), kmax)
    ky = min(max(ky, kmin), kmax)
    return level, kx, ky


@serial
def texel_bounds(levels, bounds, lev0, nlev, s, t, size):
    """(roughness, peak) stored for the texel at (s, t) of the first level whose texels are at least
    ``size`` level-0 texels: bounds over a footprint of that size around (s, t) (see
    rgbaz.ops.cards.bound_levels)."""
    lv = level_for(size, nlev)
    off = levels[lev0 + lv, 0]
    w = levels[lev0 + lv, 1]
    h = levels[lev0 + lv, 2]
    i = min(max(int(s * w), 0), w - 1)
    j = min(max(int(t * h), 0), h - 1)
    k = off + j * w + i
    return bounds[k, 0], bounds[k, 1]


@pixel
def card_pixel(P, c, levels, atlas, bounds, x, y, kmin, kmax, density, flat, smooth, poly):
    """Premultiplied (r, g, b, a), closest Z and ok (False: the card leaves pixel (x, y) empty).

    Where the texture is zero all around the pixel's footprint the pixel is
    empty at once; where its roughness bound there is at most ``flat`` one
    sample is taken, at most ``smooth`` 2 x 2, else as :func:`sampling`
    says.  ``poly`` is ``(2, 2, MAX_POLY)`` float64 scratch for the clipped
    polygon.
    """
    ne = int(P[c, P_NE])
    fx = float(x)
    fy = float(y)
    # the outline's half-planes in pixel-local coordinates (corner (0, 0) at (x, y))
    full = True
    for k in range(ne):
        a = P[c, P_E + 3 * k]
        b = P[c, P_E + 3 * k + 1]
        cl = P[c, P_E + 3 * k + 2] + a * fx + b * fy
        e00 = cl
        e10 = cl + a
        e01 = cl + b
        e11 = cl + a + b
        if e00 < 0.0 and e10 < 0.0 and e01 < 0.0 and e11 < 0.0:
            return 0.0, 0.0, 0.0, 0.0, np.inf, False
        if e00 < 0.0 or e10 < 0.0 or e01 < 0.0 or e11 < 0.0:
            full = False
    # the texture's bounds over the pixel's footprint: nothing there, or how many samples it needs
    lev0 = int(P[c, P_LEV])
    nlev = int(P[c, P_NLEV])
    w0 = levels[lev0, 1]
    h0 = levels[lev0, 2]
    sm, tm, dsx, dtx, dsy, dty, bend, okc = texture_jacobian(P, c, fx + 0.5, fy + 0.5)
    if not okc:
        return 0.0, 0.0, 0.0, 0.0, np.inf, False
    ftx = math.sqrt((dsx * w0) ** 2 + (dtx * h0) ** 2)
    fty = math.sqrt((dsy * w0) ** 2 + (dty * h0) ** 2)
    sc = min(max(sm, 0.0), 1.0)
    tc = min(max(tm, 0.0), 1.0)
    rv, peak = texel_bounds(levels, bounds, lev0, nlev, sc, tc, max(ftx, fty))
    if peak == 0.0:
        return 0.0, 0.0, 0.0, 0.0, np.inf, False
    if full:
        cover = 1.0
        cx = 0.5
        cy = 0.5
        # depth along the plane is monotonic along screen lines: the nearest point is a corner
        zmin = min(min(depth_at(P, c, fx, fy), depth_at(P, c, fx + 1.0, fy)),
                   min(depth_at(P, c, fx, fy + 1.0), depth_at(P, c, fx + 1.0, fy + 1.0)))
    else:
        src = poly[0]
        dst = poly[1]
        src[0, 0] = 0.0
        src[1, 0] = 0.0
        src[0, 1] = 1.0
        src[1, 1] = 0.0
        src[0, 2] = 1.0
        src[1, 2] = 1.0
        src[0, 3] = 0.0
        src[1, 3] = 1.0
        n = 4
        for k in range(ne):
            a = P[c, P_E + 3 * k]
            b = P[c, P_E + 3 * k + 1]
            cl = P[c, P_E + 3 * k + 2] + a * fx + b * fy
            n = clip_polygon(src, n, dst, a, b, cl)
            tmp = src
            src = dst
            dst = tmp
            if n < 3:
                return 0.0, 0.0, 0.0, 0.0, np.inf, False
        area2 = 0.0
        mx = 0.0
        my = 0.0
        for i in range(n):
            j = i + 1 if i + 1 < n else 0
            cr = src[0, i] * src[1, j] - src[0, j] * src[1, i]
            area2 += cr
            mx += (src[0, i] + src[0, j]) * cr
            my += (src[1, i] + src[1, j]) * cr
        cover = 0.5 * abs(area2)
        if cover > 1.0:
            cover = 1.0
        if cover <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, np.inf, False
        if abs(area2) > 1e-12:
            cx = mx / (3.0 * area2)
            cy = my / (3.0 * area2)
        else:
            cx = 0.0
            cy = 0.0
            for i in range(n):
                cx += src[0, i]
                cy += src[1, i]
            cx /= n
            cy /= n
        zmin = np.inf
        for i in range(n):
            zmin = min(zmin, depth_at(P, c, fx + src[0, i], fy + src[1, i]))
    # texture: a regular grid of samples, those on the card averaged
    level, kx, ky = sampling(ftx, fty, nlev, kmin, kmax, density)
    if rv <= flat:
        kx = 1
        ky = 1
    elif rv <= smooth:
        kx = min(kx, 2)
        ky = min(ky, 2)
    off = levels[lev0 + level, 0]
    lw = levels[lev0 + level, 1]
    lh = levels[lev0 + level, 2]
    sr = 0.0
    sg = 0.0
    sb = 0.0
    sa = 0.0
    m = 0
    dx = 1.0 / kx
    if full and bend < AFFINE_BEND:
        # inside the card and the map affine to within 1e-6 across the pixel: texture positions by
        # steps from the centre, no division and no test per sample
        for j in range(ky):
            oy = (j + 0.5) / ky - 0.5
            s = sm + dsx * (0.5 * dx - 0.5) + dsy * oy
            t = tm + dtx * (0.5 * dx - 0.5) + dty * oy
            for _ in range(kx):
                r, g, b, a = bilinear(atlas, off, lw, lh, s, t)
                sr += r
                sg += g
                sb += b
                sa += a
                s += dsx * dx
                t += dtx * dx
        m = kx * ky
    else:
        zn = P[c, P_ZNEAR]
        s0 = P[c, P_RECT]
        t0 = P[c, P_RECT + 1]
        s1 = P[c, P_RECT + 2]
        t1 = P[c, P_RECT + 3]
        # the homography is affine in (x, y) before the division: step it along each sample row
        h0_ = P[c, 0]
        h3_ = P[c, 3]
        h6_ = P[c, 6]
        for j in range(ky):
            py = fy + (j + 0.5) / ky
            px = fx + 0.5 * dx
            sp = P[c, 0] * px + P[c, 1] * py + P[c, 2]
            tp = P[c, 3] * px + P[c, 4] * py + P[c, 5]
            qp = P[c, 6] * px + P[c, 7] * py + P[c, 8]
            zp = P[c, P_ZN] * px + P[c, P_ZN + 1] * py + P[c, P_ZN + 2]
            for _ in range(kx):
                if qp != 0.0:
                    inv = 1.0 / qp
                    s = sp * inv
                    t = tp * inv
                    if zp * inv > zn and s >= s0 and s <= s1 and t >= t0 and t <= t1:
                        r, g, b, a = bilinear(atlas, off, lw, lh, s, t)
                        sr += r
                        sg += g
                        sb += b
                        sa += a
                        m += 1
                sp += h0_ * dx
                tp += h3_ * dx
                qp += h6_ * dx
                zp += P[c, P_ZN] * dx
    if m == 0:
        # a sliver between the samples: the texture at the covered part's centroid
        s, t, z, ok = texture_at(P, c, fx + cx, fy + cy)
        s = min(max(s, P[c, P_RECT]), P[c, P_RECT + 2])
        t = min(max(t, P[c, P_RECT + 1]), P[c, P_RECT + 3])
        sr, sg, sb, sa = bilinear(atlas, off, lw, lh, s, t)
        m = 1
    k = cover / m
    r = sr * k * P[c, P_MUL]
    g = sg * k * P[c, P_MUL + 1]
    b = sb * k * P[c, P_MUL + 2]
    a = sa * k * P[c, P_MUL + 3]
    if r == 0.0 and g == 0.0 and b == 0.0 and a == 0.0:
        return 0.0, 0.0, 0.0, 0.0, np.inf, False
    return r, g, b, a, zmin, True


@serial
def sort_pixel(frag, perm, lo, hi):
    """Stable insertion sort of ``perm[lo:hi]`` by fragment Z (few fragments per pixel)."""
    for i in range(lo + 1, hi):
        p = perm[i]
        z = frag[p, F_Z]
        j = i - 1
        while j >= lo and frag[perm[j], F_Z] > z:
            perm[j + 1] = perm[j]
            j -= 1
        perm[j + 1] = p


@parallel
def render_rows(P, levels, atlas, bounds, wx0, wy0, width, height, kmin, kmax, density, flat, smooth, mode,
                frag, perm, starts, poly, out_rgba, out_z, counts, offsets, deep_rgba, deep_z, ch0, ch1):
    """Render every card of ``P`` into the window (wx0, wy0, width x height) and composite per pixel.

    ``mode``: :data:`MODE_FLAT` writes ``out_rgba`` ``(H, W, 4)`` float32 and
    ``out_z`` ``(H, W)`` (front-to-back ``over`` in Z order, Z of the nearest
    fragment); :data:`MODE_COUNT` writes the number of fragments of each
    pixel into ``counts`` ``(H * W,)``; :data:`MODE_DEEP` writes them, sorted
    by Z, at ``offsets`` into ``deep_rgba`` ``(N, 4)`` and ``deep_z`` ``(N,)``.
    Scratch per chunk: ``frag`` ``(chunks, cap, NFRAG)`` float64, ``perm``
    ``(chunks, cap)`` int64, ``starts`` ``(chunks, W + 1)`` int64 and ``poly``
    ``(chunks, 2, 2, MAX_POLY)``; ``cap`` bounds one row's fragments.  Chunk
    ``k`` handles rows ``k, k + chunks, ...``; the call does chunks ``ch0 .. ch1 - 1`` (all of them:
    ``0, chunks``; the compiled copy's threads take bands of them, :mod:`rgbaz.kernels.aot`).
    """
    nchunks = frag.shape[0]
    ncards = P.shape[0]
    for ch in prange(ch0, ch1):
        fr = frag[ch]
        pm = perm[ch]
        st = starts[ch]
        pl = poly[ch]
        for row in range(ch, height, nchunks):
            y = wy0 + row
            nf = 0
            for c in range(ncards):
                if y < P[c, P_BOX + 1] or y > P[c, P_BOX + 3]:
                    continue
                x0 = max(int(P[c, P_BOX]), wx0)
                x1 = min(int(P[c, P_BOX + 2]), wx0 + width - 1)
                for x in range(x0, x1 + 1):
                    r, g, b, a, z, ok = card_pixel(P, c, levels, atlas, bounds, x, y, kmin, kmax,
                                                   density, flat, smooth, pl)
                    if ok:
                        fr[nf, F_Z] = z
                        fr[nf, F_R] = r
                        fr[nf, F_R + 1] = g
                        fr[nf, F_R + 2] = b
                        fr[nf, F_A] = a
                        fr[nf, F_CARD] = c
                        fr[nf, F_X] = x - wx0
                        nf += 1
            # group by pixel (stable counting sort), then order each pixel's fragments by Z
            for i in range(width + 1):
                st[i] = 0
            for f in range(nf):
                st[int(fr[f, F_X]) + 1] += 1
            for i in range(width):
                st[i + 1] += st[i]
            for f in range(nf):
                xi = int(fr[f, F_X])
                pm[st[xi]] = f
                st[xi] += 1
            # st[i] is now the end of pixel i's run; its start is st[i - 1] (0 for i = 0)
            lo = 0
            for xi in range(width):
                hi = st[xi]
                if hi - lo > 1:
                    sort_pixel(fr, pm, lo, hi)
                pix = row * width + xi
                if mode == MODE_FLAT:
                    ar = 0.0
                    ag = 0.0
                    ab = 0.0
                    aa = 0.0
                    zf = np.inf
                    for i in range(lo, hi):
                        f = pm[i]
                        tr = 1.0 - aa
                        ar += tr * fr[f, F_R]
                        ag += tr * fr[f, F_R + 1]
                        ab += tr * fr[f, F_R + 2]
                        aa += tr * fr[f, F_A]
                        if i == lo:
                            zf = fr[f, F_Z]
                    out_rgba[row, xi, 0] = ar
                    out_rgba[row, xi, 1] = ag
                    out_rgba[row, xi, 2] = ab
                    out_rgba[row, xi, 3] = aa
                    out_z[row, xi] = zf
                elif mode == MODE_COUNT:
                    counts[pix] = hi - lo
                else:
                    o = offsets[pix]
                    for i in range(lo, hi):
                        f = pm[i]
                        deep_rgba[o, 0] = fr[f, F_R]
                        deep_rgba[o, 1] = fr[f, F_R + 1]
                        deep_rgba[o, 2] = fr[f, F_R + 2]
                        deep_rgba[o, 3] = fr[f, F_A]
                        deep_z[o] = fr[f, F_Z]
                        o += 1
                lo = hi
