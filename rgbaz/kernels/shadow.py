"""Numba kernels of the drop-shadow pass (docs/design.md, "Drop shadows"): gather, not scatter.

Every output pixel is split into ``S`` sub-samples.  A sub-sample's line of
sight meets the ground plane at ``G``; from ``G`` a ray is marched towards the
light through each *occluder layer* (the casters seen by the camera, or a
depth layer rendered from the light) and tested against the layer's depth
interval ``[zf, zb]`` per pixel (front surface to the back surface of the
thickness model).  The pixel's coverage is the mean over its sub-samples,
so it is fractional and has no holes, unlike projecting caster points onto
the plane (scatter), which leaves gaps wherever the projection stretches.

The march runs in the occluder layer's own pixel grid: the ray is clipped to
the layer's camera-space bounding box (so a light grazing the plane gives a
finite march), its two ends are projected, and it is walked in steps of at
most ``step`` pixels.  A point on a 3-D line projects linearly in homogeneous
coordinates, so the screen parameter ``lam`` maps back to the ray parameter by
perspective-correct interpolation ``t = lam w0 / ((1 - lam) w1 + lam w0)``
(exact for perspective and orthographic layers).  In each step the ray's
layer depth spans ``[za, zb]``; it hits the pixel under the step's midpoint if
that span overlaps the pixel's ``[zf, zb]``.  Within one layer a ray is
occluded by the largest alpha it hits (a surface crossed at several pixels
is one surface, not several); across layers transmissions multiply.

Soft shadows: each sub-sample also carries an offset ``(jx, jy)`` on a disc of
radius ``softness / 2`` perpendicular to the light direction, i.e. an area
light whose penumbra is ``softness`` times the occluder's distance from the
ground along the light (distribution ray tracing, Cook et al. 1984).

All arithmetic is float64.  Matrices are Imath row-vector style
(``p_row @ M``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from .jit import parallel, serial

#: more steps than this on one ray means the clipped segment is absurdly long on screen
MAX_STEPS = 1 << 16


@serial
def sight_line(c2n, u, v):
    """Camera-space line ``A + z B`` of the points that project to NDC (u, v); see rgbaz.core.camera."""
    a11 = c2n[0, 0] - u * c2n[0, 3]
    a12 = c2n[1, 0] - u * c2n[1, 3]
    a21 = c2n[0, 1] - v * c2n[0, 3]
    a22 = c2n[1, 1] - v * c2n[1, 3]
    det = a11 * a22 - a12 * a21
    r1 = -(c2n[3, 0] - u * c2n[3, 3])
    r2 = -(c2n[3, 1] - v * c2n[3, 3])
    s1 = -(c2n[2, 0] - u * c2n[2, 3])
    s2 = -(c2n[2, 1] - v * c2n[2, 3])
    if det == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False
    ax = (r1 * a22 - a12 * r2) / det
    ay = (a11 * r2 - r1 * a21) / det
    bx = (s1 * a22 - a12 * s2) / det
    by = (a11 * s2 - s1 * a21) / det
    return ax, ay, 0.0, bx, by, 1.0, True


@serial
def ground_point(c2n, win, plane, px, py):
    """Camera-space point where the line of sight through continuous pixel (px, py) meets the plane.

    Returns (x, y, z, ok); ok is False where the plane is not visible there
    (line of sight parallel to it, or meeting it behind the camera).
    """
    u = (px - win[0]) / win[2]
    v = (py - win[1]) / win[3]
    ax, ay, az, bx, by, bz, ok = sight_line(c2n, u, v)
    if not ok:
        return 0.0, 0.0, 0.0, False
    den = plane[0] * bx + plane[1] * by + plane[2] * bz
    num = -(plane[0] * ax + plane[1] * ay + plane[2] * az + plane[3])
    if den == 0.0:
        return 0.0, 0.0, 0.0, False
    z = num / den
    if not (z > 0.0) or not math.isfinite(z):
        return 0.0, 0.0, 0.0, False
    return ax + z * bx, ay + z * by, az + z * bz, True


@serial
def perpendicular_basis(dx, dy, dz):
    """Two unit vectors perpendicular to the unit vector (dx, dy, dz) and to each other."""
    if abs(dx) < 0.6:
        hx, hy, hz = 1.0, 0.0, 0.0
    else:
        hx, hy, hz = 0.0, 1.0, 0.0
    e1x = dy * hz - dz * hy
    e1y = dz * hx - dx * hz
    e1z = dx * hy - dy * hx
    n = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
    e1x /= n
    e1y /= n
    e1z /= n
    e2x = dy * e1z - dz * e1y
    e2y = dz * e1x - dx * e1z
    e2z = dx * e1y - dy * e1x
    return e1x, e1y, e1z, e2x, e2y, e2z


@serial
def march_layer(gx, gy, gz, dx, dy, dz, t_hi, lc, ln, lwin, ox, oy, zf, zb, alpha, edge, bbox, step,
                round_edges):
    """Occlusion (0..1) of the ray ``g + t d``, ``0 <= t <= t_hi``, by one occluder layer.

    ``g``, ``d`` are in the viewing camera's space; ``lc`` maps that space to
    the layer's camera space and ``ln`` the layer's camera space to its
    homogeneous NDC; ``lwin`` is the layer's display window
    ``[x0, y0, width, height]`` and ``(ox, oy)`` its data-window origin;
    ``zf``, ``zb``, ``alpha`` are (H, W) and ``bbox`` the layer-camera box
    ``[xmin, xmax, ymin, ymax, zmin, zmax]`` of every occluding point.
    ``edge`` (H, W, 3) holds, for the anti-aliased outline pixels of opaque
    occluders, the inward normal ``(nx, ny)`` of the outline inside the pixel
    and the offset ``c``: a ray point at ``(fx, fy)`` inside the pixel is
    covered when ``nx (fx - 1/2) + ny (fy - 1/2) >= c``.  Elsewhere the
    normal is 0 and the pixel occludes by its alpha.  Without it every ray
    through an outline pixel would be darkened by that pixel's alpha, which
    grows the shadow outwards by up to a pixel.  With ``round_edges`` (the
    mirror model, whose interval is symmetric about the silhouette) the
    interval of an outline pixel also narrows towards the outline like the
    ``sqrt`` profile of a round edge: full width at the pixel's inner side
    (distance ``d1`` from the outline, where a closest-filtered Z was
    taken), zero on the outline, ``sqrt(s / d1)`` of it in between.
    """
    # the ray in the layer's camera space (lc is affine: directions skip the translation row)
    px = gx * lc[0, 0] + gy * lc[1, 0] + gz * lc[2, 0] + lc[3, 0]
    py = gx * lc[0, 1] + gy * lc[1, 1] + gz * lc[2, 1] + lc[3, 1]
    pz = gx * lc[0, 2] + gy * lc[1, 2] + gz * lc[2, 2] + lc[3, 2]
    qx = dx * lc[0, 0] + dy * lc[1, 0] + dz * lc[2, 0]
    qy = dx * lc[0, 1] + dy * lc[1, 1] + dz * lc[2, 1]
    qz = dx * lc[0, 2] + dy * lc[1, 2] + dz * lc[2, 2]
    t0 = 0.0
    t1 = t_hi
    for axis in range(3):
        if axis == 0:
            p, q = px, qx
        elif axis == 1:
            p, q = py, qy
        else:
            p, q = pz, qz
        lo = bbox[2 * axis]
        hi = bbox[2 * axis + 1]
        if q == 0.0:
            if p < lo or p > hi:
                return 0.0
        else:
            ta = (lo - p) / q
            tb = (hi - p) / q
            if ta > tb:
                ta, tb = tb, ta
            if ta > t0:
                t0 = ta
            if tb < t1:
                t1 = tb
    if not (t0 <= t1) or not math.isfinite(t1):
        return 0.0
    # homogeneous NDC of the clipped ends
    ax = px + t0 * qx
    ay = py + t0 * qy
    az = pz + t0 * qz
    bx = px + t1 * qx
    by = py + t1 * qy
    bz = pz + t1 * qz
    hx0 = ax * ln[0, 0] + ay * ln[1, 0] + az * ln[2, 0] + ln[3, 0]
    hy0 = ax * ln[0, 1] + ay * ln[1, 1] + az * ln[2, 1] + ln[3, 1]
    w0 = ax * ln[0, 3] + ay * ln[1, 3] + az * ln[2, 3] + ln[3, 3]
    hx1 = bx * ln[0, 0] + by * ln[1, 0] + bz * ln[2, 0] + ln[3, 0]
    hy1 = bx * ln[0, 1] + by * ln[1, 1] + bz * ln[2, 1] + ln[3, 1]
    w1 = bx * ln[0, 3] + by * ln[1, 3] + bz * ln[2, 3] + ln[3, 3]
    if not (w0 > 0.0 and w1 > 0.0):
        return 0.0
    s0x = lwin[0] + hx0 / w0 * lwin[2]
    s0y = lwin[1] + hy0 / w0 * lwin[3]
    s1x = lwin[0] + hx1 / w1 * lwin[2]
    s1y = lwin[1] + hy1 / w1 * lwin[3]
    length = math.sqrt((s1x - s0x) ** 2 + (s1y - s0y) ** 2)
    if not math.isfinite(length):
        return 0.0
    n = int(math.ceil(length / step))
    if n < 1:
        n = 1
    if n > MAX_STEPS:
        n = MAX_STEPS
    h = zf.shape[0]
    w = zf.shape[1]
    occ = 0.0
    dt = t1 - t0
    for i in range(n):
        lm = (i + 0.5) / n
        mx = s0x + lm * (s1x - s0x)
        my = s0y + lm * (s1y - s0y)
        fcol = math.floor(mx)
        frow = math.floor(my)
        col = int(fcol) - ox
        row = int(frow) - oy
        if col < 0 or col >= w or row < 0 or row >= h:
            continue
        a = alpha[row, col]
        if not (a > 0.0):
            continue
        nx = edge[row, col, 0]
        ny = edge[row, col, 1]
        lo = zf[row, col]
        hi = zb[row, col]
        if nx != 0.0 or ny != 0.0:
            s_in = nx * (mx - fcol - 0.5) + ny * (my - frow - 0.5) - edge[row, col, 2]
            a = 1.0 if s_in >= 0.0 else 0.0
            if round_edges and a > 0.0:
                d1 = 0.5 * (abs(nx) + abs(ny)) - edge[row, col, 2]
                if d1 > 0.0 and s_in < d1:
                    mid = 0.5 * (lo + hi)
                    half = 0.5 * (hi - lo) * math.sqrt(s_in / d1)
                    lo = mid - half
                    hi = mid + half
        if not (a > occ):
            continue
        la = i / n
        lb = (i + 1.0) / n
        ta = t0 + dt * (la * w0 / ((1.0 - la) * w1 + la * w0))
        tb = t0 + dt * (lb * w0 / ((1.0 - lb) * w1 + lb * w0))
        za = pz + ta * qz
        zz = pz + tb * qz
        zlo = min(za, zz)
        zhi = max(za, zz)
        if zhi >= lo and zlo <= hi:
            occ = a
            if occ >= 1.0:
                return 1.0
    return occ


@serial
def shadow_pixel(row, col, ox, oy, c2n, win, plane, sub, jit, light_kind, light, lc, ln, lwin,
                 lorig, zf, zb, alpha, edge, bbox, step, round_edges):
    """Shadow coverage and plane-visible fraction of one output pixel (see module docstring)."""
    ns = sub.shape[0]
    nl = zf.shape[0]
    cov = 0.0
    vis = 0.0
    for k in range(ns):
        gx, gy, gz, ok = ground_point(c2n, win, plane, ox + col + sub[k, 0], oy + row + sub[k, 1])
        if not ok:
            continue
        vis += 1.0
        if light_kind == 0:
            lx, ly, lz = light[0], light[1], light[2]
            scale = 1.0
            t_hi = np.inf
        else:
            lx, ly, lz = light[0] - gx, light[1] - gy, light[2] - gz
            scale = math.sqrt(lx * lx + ly * ly + lz * lz)
            if not (scale > 0.0):
                continue
            lx /= scale
            ly /= scale
            lz /= scale
            t_hi = 1.0
        jx = jit[k, 0]
        jy = jit[k, 1]
        if jx != 0.0 or jy != 0.0:
            e1x, e1y, e1z, e2x, e2y, e2z = perpendicular_basis(lx, ly, lz)
            lx += jx * e1x + jy * e2x
            ly += jx * e1y + jy * e2y
            lz += jx * e1z + jy * e2z
        lx *= scale
        ly *= scale
        lz *= scale
        trans = 1.0
        for j in range(nl):
            occ = march_layer(gx, gy, gz, lx, ly, lz, t_hi, lc, ln, lwin, lorig[0], lorig[1],
                              zf[j], zb[j], alpha[j], edge[j], bbox[j], step, round_edges)
            trans *= 1.0 - occ
            if trans <= 0.0:
                break
        cov += 1.0 - trans
    return cov / ns, vis / ns


@parallel
def gather_shadow(out_cov, out_vis, ox, oy, c2n, win, plane, sub, jit, light_kind, light, lc, ln,
                  lwin, lorig, zf, zb, alpha, edge, bbox, step, round_edges):
    """Row-parallel driver of :func:`shadow_pixel` over the output window (preallocated outputs)."""
    h, w = out_cov.shape
    for row in prange(h):
        for col in range(w):
            c, v = shadow_pixel(row, col, ox, oy, c2n, win, plane, sub, jit, light_kind, light, lc,
                                ln, lwin, lorig, zf, zb, alpha, edge, bbox, step, round_edges)
            out_cov[row, col] = c
            out_vis[row, col] = v


# --------------------------------------------------------------------------- the mirror thickness model

@serial
def end_silhouette_depth(z1, a1, z2, has_inner, closest):
    """Depth of the silhouette at the end of a run, extrapolated from its last two pixels.

    Near the outline of a round object depth goes like ``z = zs - k sqrt(d)``
    with ``d`` the distance inside the outline.  The end pixel's coverage
    ``a1`` puts the outline ``a1`` pixels from its inner edge; its Z (closest
    filter: the nearest depth, at the inner edge) is at ``d1 = a1`` and the
    next pixel's at ``d2 = a1 + 1`` (centre filter: ``a1 / 2`` and
    ``a1 + 1/2``).  Solving for ``zs`` gives the silhouette; ``k < 0`` (an
    edge nearer than the inside, e.g. a box corner) is clamped to 0 so the
    silhouette is never in front of the end pixel.
    """
    if not has_inner:
        return z1
    a = min(max(a1, 0.0), 1.0)
    if closest:
        d1 = a
        d2 = a + 1.0
    else:
        d1 = 0.5 * a
        d2 = a + 0.5
    k = (z1 - z2) / (math.sqrt(d2) - math.sqrt(d1))
    if not (k > 0.0):
        return z1
    return z1 + k * math.sqrt(d1)


@serial
def mirror_depth(x, i, j, zl, zr, bx, by, perspective):
    """Depth of the mirror surface at run pixel ``x`` between outline depths ``zl`` (at i) and ``zr`` (at j).

    Orthographic: linear between the ends.  Perspective: the chords of a
    round object along lines of sight from the eye have their midpoints on
    the circle through the eye and the two outline points (the outline points
    are tangent points, so they lie on the Thales circle of the eye and the
    cross-section's centre).  With sight lines ``X = z b`` (``b_z = 1``) and
    the circle ``|X|^2 = 2 X.K``, ``K = p T_l + q T_r`` from the two ends,
    the mirror depth at ``x`` is ``2 b.K / |b|^2``.
    """
    if j == i:
        return zl
    f = (x - i) / (j - i)
    linear = zl + f * (zr - zl)
    if not perspective:
        return linear
    tlx = zl * bx[i]
    tly = zl * by[i]
    tlz = zl
    trx = zr * bx[j]
    try_ = zr * by[j]
    trz = zr
    ll = tlx * tlx + tly * tly + tlz * tlz
    rr = trx * trx + try_ * try_ + trz * trz
    lr = tlx * trx + tly * try_ + tlz * trz
    det = 4.0 * (ll * rr - lr * lr)
    if not (det > 1e-12 * ll * rr):
        return linear
    p = (ll * 2.0 * rr - 2.0 * lr * rr) / det
    q = (2.0 * ll * rr - 2.0 * lr * ll) / det
    kx = p * tlx + q * trx
    ky = p * tly + q * try_
    kz = p * tlz + q * trz
    b2 = bx[x] * bx[x] + by[x] * by[x] + 1.0
    zm = 2.0 * (bx[x] * kx + by[x] * ky + kz) / b2
    if not math.isfinite(zm):
        return linear
    return zm


@serial
def silhouette_runs(z, alpha, bx, by, perspective, closest, out, weight):
    """Per pixel of one scanline: the depth of the mirror surface through its run's two outline ends.

    A run is a maximal stretch of covered pixels (alpha > 0, finite z).  A
    run touching the end of the scanline is cut by the data window: that end
    is not a silhouette, so the other end's depth is used for both; a run cut
    at both ends gets weight 0 (no estimate).  ``bx``, ``by`` are the pixels'
    sight-line directions per unit depth (used for perspective cameras).
    """
    n = z.shape[0]
    i = 0
    while i < n:
        if not (alpha[i] > 0.0 and math.isfinite(z[i])):
            out[i] = 0.0
            weight[i] = 0.0
            i += 1
            continue
        j = i
        while j + 1 < n and alpha[j + 1] > 0.0 and math.isfinite(z[j + 1]):
            j += 1
        inner = j > i
        zl = end_silhouette_depth(z[i], alpha[i], z[min(i + 1, j)], inner, closest)
        zr = end_silhouette_depth(z[j], alpha[j], z[max(j - 1, i)], inner, closest)
        cut_l = i == 0
        cut_r = j == n - 1
        wgt = 1.0
        one_sided = False
        if cut_l and cut_r:
            wgt = 0.0
        elif cut_l:
            zl = zr
            one_sided = True
        elif cut_r:
            zr = zl
            one_sided = True
        for x in range(i, j + 1):
            if one_sided:
                out[x] = zl
            else:
                out[x] = mirror_depth(x, i, j, zl, zr, bx, by, perspective)
            weight[x] = wgt
        i = j + 1


@parallel
def silhouette_rows(z, alpha, bx, by, perspective, closest, out, weight):
    """Row-parallel driver of :func:`silhouette_runs` (transpose the inputs for columns)."""
    for r in prange(z.shape[0]):
        silhouette_runs(z[r], alpha[r], bx[r], by[r], perspective, closest, out[r], weight[r])


# --------------------------------------------------------------------------- blobs

@serial
def label_fill(mask, labels, stack, seed_row, seed_col, label):
    """8-connected flood fill of ``mask`` from a seed with ``label``; ``stack`` is preallocated (H*W, 2)."""
    h, w = mask.shape
    top = 0
    stack[0, 0] = seed_row
    stack[0, 1] = seed_col
    labels[seed_row, seed_col] = label
    top = 1
    while top > 0:
        top -= 1
        r = stack[top, 0]
        c = stack[top, 1]
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                rr = r + dr
                cc = c + dc
                if rr < 0 or rr >= h or cc < 0 or cc >= w:
                    continue
                if mask[rr, cc] and labels[rr, cc] == 0:
                    labels[rr, cc] = label
                    stack[top, 0] = rr
                    stack[top, 1] = cc
                    top += 1


@serial
def label_components(mask, labels, stack):
    """Label the 8-connected components of ``mask`` 1, 2, ... in scan order; returns their count."""
    h, w = mask.shape
    n = 0
    for r in range(h):
        for c in range(w):
            if mask[r, c] and labels[r, c] == 0:
                n += 1
                label_fill(mask, labels, stack, r, c, n)
    return n


@serial
def blob_pixel(row, col, ox, oy, c2n, win, plane, sub, blobs):
    """Blob shadow coverage and plane-visible fraction of one pixel.

    ``blobs`` rows: centre (3), axis 1 (3), axis 2 (3) (unit, in the plane),
    radius 1, radius 2, ramp width, all in the viewing camera's space.  A
    ground point at radial distance ``rho`` from the centre, where the
    ellipse's radius in that direction is ``r``, is covered
    ``clamp(1/2 - (rho - r) / width, 0, 1)`` (a hard edge when width is 0);
    blobs combine as ``1 - prod(1 - a)``.
    """
    ns = sub.shape[0]
    cov = 0.0
    vis = 0.0
    for k in range(ns):
        gx, gy, gz, ok = ground_point(c2n, win, plane, ox + col + sub[k, 0], oy + row + sub[k, 1])
        if not ok:
            continue
        vis += 1.0
        trans = 1.0
        for b in range(blobs.shape[0]):
            qx = gx - blobs[b, 0]
            qy = gy - blobs[b, 1]
            qz = gz - blobs[b, 2]
            s = qx * blobs[b, 3] + qy * blobs[b, 4] + qz * blobs[b, 5]
            t = qx * blobs[b, 6] + qy * blobs[b, 7] + qz * blobs[b, 8]
            rho = math.sqrt(s * s + t * t)
            r1 = blobs[b, 9]
            r2 = blobs[b, 10]
            width = blobs[b, 11]
            if rho > 0.0:
                cs = s / rho / r1
                sn = t / rho / r2
                r = 1.0 / math.sqrt(cs * cs + sn * sn)
            else:
                r = min(r1, r2)
            d = rho - r
            if width > 0.0:
                a = 0.5 - d / width
                a = min(max(a, 0.0), 1.0)
            else:
                a = 1.0 if d < 0.0 else 0.0
            trans *= 1.0 - a
        cov += 1.0 - trans
    return cov / ns, vis / ns


@parallel
def gather_blobs(out_cov, out_vis, ox, oy, c2n, win, plane, sub, blobs):
    """Row-parallel driver of :func:`blob_pixel`."""
    h, w = out_cov.shape
    for row in prange(h):
        for col in range(w):
            c, v = blob_pixel(row, col, ox, oy, c2n, win, plane, sub, blobs)
            out_cov[row, col] = c
            out_vis[row, col] = v
