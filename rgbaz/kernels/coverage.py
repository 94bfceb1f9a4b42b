"""Duff's ``comp``: corner-depth coverage of confused pixels, and sub-pixel sampling.

References: T. Duff, "Compositing 3-D rendered images", SIGGRAPH 1985
(its ``comp`` equation and the 16 corner cases); docs/design.md, "Operators".

Per pixel and layer a *local depth model* is estimated in reciprocal depth
``w = 1/z``: for a plane, ``w`` is affine in screen space, so the model

    w(x, y) = wc + gx * x + gy * y        x, y in [-1/2, 1/2] (pixel units, y down)

is exact for planes and the zero crossing of ``w_f - w_b`` along a pixel
edge, found by linear interpolation, is where the planes really meet.

* ``gx``, ``gy`` come from one-sided differences with the pixel's own
  neighbours (the central difference when both sides agree; across a depth
  discontinuity only the side confirmed by the next pixel further out is
  used).  A neighbour is used only if it is non-empty, has a real depth and
  its alpha is at least ``ALPHA_REL`` times the pixel's own alpha: an
  anti-aliased edge pixel with a sliver of coverage has the depth of the
  sliver, not of its centre, so it would bend the slope; relative (not
  absolute) so that uniformly translucent layers still have neighbours.
* With ``--z-filter closest`` the stored depth is the minimum over the
  pixel, i.e. the *largest* ``w`` over the pixel square, ``wc + (|gx| + |gy|)/2``,
  so the centre estimate is the stored value minus that half footprint.
* ``w`` is computed in float64 from the float32 Z; Z = +inf is ``w = 0`` (an
  ordinary value), Z = 0 is ``w = +inf`` (in front of everything, never
  interpolated), NaN or negative Z is "no depth" (behind every real depth,
  in front of empty), empty pixels take no part.

Confused pixels (Duff): the sign of ``w_f - w_b`` differs between corners.
``beta`` (the fraction of the pixel where f is in front) follows the four
classes of Duff's corner cases: whole, corner ``s t / 2``, split ``(s + t) / 2`` and
the two-opposite-corners saddle (axis-aligned quadrants from the averaged
edge fractions).  A corner where both depths are equal counts as "f in
front" (ties go to the earlier input).

Work is spent only where needed: a cheap test on float32 ``W = 1/Z`` arrays
bounds each layer's depth range over the pixel from its four neighbours;
where no two ranges overlap the layers are composited with ``over`` in depth
order.  Overlapping layers form *clusters* (chained by overlap, front to
back): a cluster of two is composited with the analytic 16-case kernel, a
cluster of three or more (``comp`` is not associative) by sampling the
models at K x K points, sorting the layers per point, ``over`` front to back
and averaging.  The clusters are then composited with ``over`` in depth
order.

Modes: ``MODE_AUTO`` as above; ``MODE_ANALYTIC`` every pixel with two or
more layers of real depth is one cluster (the 16-case kernel for two
layers); ``MODE_SUBSAMPLE`` every pixel is sampled with all its layers
(the accuracy reference).
"""
from __future__ import annotations

import numpy as np
from numba import prange, types
from numba.extending import overload

from .codes import FLAG_CONFUSED, FLAG_EXAMINED, MODE_ANALYTIC, MODE_AUTO, MODE_SUBSAMPLE, ROW_INTERLEAVE
from .flat import (clear_pixel, copy_pixel, f32x4_empty, half4_empty, half4_over_select, load, local_index,
                   pixel_empty, store)
from .half import bits_f32, f32_bits
from .jit import inline, parallel, serial

#: a neighbour takes part in a slope estimate when its alpha >= ALPHA_REL * the pixel's alpha
ALPHA_REL = 0.5
#: two one-sided differences describe the same surface when they differ by at most this fraction
AGREE = 0.5
#: relative slack of the float32 W ranges used to find candidate pixels (float32 rounding is 6e-8)
W_SLACK = 1e-6

CLASS_EMPTY = 0
CLASS_DEPTH = 1   # a real depth: 0 < z <= inf
CLASS_NEAR = 2    # z == 0: at the eye, in front of everything
CLASS_NODEPTH = 3  # z NaN or negative




# --------------------------------------------------------------------------- W = 1/Z

@serial
def reciprocal_depth(z):
    """float32 ``1/z`` with the conventions above: 0 -> +inf, inf -> 0, NaN/negative -> -inf."""
    if z > 0.0:
        return np.float32(1.0 / np.float64(z))
    if z == 0.0:
        return np.float32(np.inf)
    return np.float32(-np.inf)


@parallel
def reciprocal_depth_rows(px, z, lut, out_w, out_range):
    """``out_w = 1/z`` per pixel (see :func:`reciprocal_depth`), NaN where the pixel is empty;
    ``out_range[i] = (min, max)`` of the non-NaN W of row i (a cheap first disjointness test)."""
    h, w = z.shape
    for i in prange(h):
        lo = np.inf
        hi = -np.inf
        for j in range(w):
            if pixel_empty(px, i, j):
                out_w[i, j] = np.float32(np.nan)
            else:
                v = reciprocal_depth(z[i, j])
                out_w[i, j] = v
                lo = min(lo, np.float64(v))
                hi = max(hi, np.float64(v))
        out_range[i, 0] = lo
        out_range[i, 1] = hi


@inline
def w_step(v, u, other):
    """``|v - u|`` when the neighbour's W ``u`` is a real depth (``0 <= u < inf``), else ``other``.

    The one test of which neighbours bound a pixel's depth range: an empty
    (NaN), no-depth (-inf) or at-the-eye (+inf) neighbour is a discontinuity,
    not a slope.  float64 ``v`` gives the float64 step; float32 ``v`` and
    ``u`` (and ``other``) the float32 one.
    """
    return abs(v - u) if (u >= 0.0 and u < np.inf) else other


@inline
def w_range(wv, sx, sy, closest):
    """(lo, hi): the W range over a pixel of W ``wv`` whose largest steps to its neighbours are ``sx``
    along the row and ``sy`` down the column, widened by a float rounding margin.

    With ``closest`` the stored W is the pixel's largest (its nearest depth), so the range is below it.
    """
    s = sx + sy
    slack = W_SLACK * (wv + s) + 1e-300
    if closest:
        return wv - s - slack, wv + slack
    return wv - 0.5 * s - slack, wv + 0.5 * s + slack


@serial
def smaller_step(v, a, b, has_a, has_b):
    """The smaller of |v - a| and |b - v| over the neighbours that exist and are real depths."""
    s = w_step(v, a, np.inf) if has_a else np.inf
    if has_b:
        s = min(s, w_step(v, b, np.inf))
    return s if s < np.inf else 0.0


@parallel
def depth_extent_rows(wl, out_range):
    """Per row of a W array: (smallest W, largest W, largest footprint) over non-empty pixels.

    The footprint of a pixel is ``sum over axes of the smaller one-sided |dW|``
    (a depth discontinuity on one side is not a slope).  W = +inf (Z = 0)
    and -inf (no depth) are included in the range, so a layer holding them
    is never "disjoint" from a layer it could be confused with.
    """
    h, w = wl.shape
    for i in prange(h):
        lo = np.inf
        hi = -np.inf
        step = 0.0
        for j in range(w):
            v = np.float64(wl[i, j])
            if v != v:
                continue
            lo = min(lo, v)
            hi = max(hi, v)
            if v == np.inf or v == -np.inf:
                continue
            s = (smaller_step(v, wl[i, j - 1] if j > 0 else 0.0, wl[i, j + 1] if j + 1 < w else 0.0,
                              j > 0, j + 1 < w)
                 + smaller_step(v, wl[i - 1, j] if i > 0 else 0.0, wl[i + 1, j] if i + 1 < h else 0.0,
                                i > 0, i + 1 < h))
            step = max(step, s)
        out_range[i, 0] = lo
        out_range[i, 1] = hi
        out_range[i, 2] = step


# --------------------------------------------------------------------------- local depth model

@inline
def agree(a, b, scale):
    return abs(a - b) <= AGREE * max(abs(a), abs(b)) + 1e-9 * scale


@inline
def axis_slope(w0, okm, dm, okmm, dmm, okp, dp, okpp, dpp):
    """Slope of w along one axis from one-sided differences.

    ``dm = w0 - w[-1]``, ``dmm = w[-1] - w[-2]``, ``dp = w[+1] - w0``,
    ``dpp = w[+2] - w[+1]`` (``ok*`` say which exist).  Both sides agreeing:
    their mean (exact for planes and second order for curved surfaces).
    Disagreeing (a depth discontinuity on one side): the side confirmed by
    the next difference further out; if both or neither are, the smaller
    one (a jump is the larger).  One side only: that side.  None: 0.
    """
    if okm and okp:
        if agree(dm, dp, w0):
            return 0.5 * (dm + dp)
        cm = okmm and agree(dm, dmm, w0)
        cp = okpp and agree(dp, dpp, w0)
        if cm and not cp:
            return dm
        if cp and not cm:
            return dp
        return dm if abs(dm) <= abs(dp) else dp
    if okm:
        return dm
    if okp:
        return dp
    return 0.0


@inline
def neighbour_w(px, z, lut, r, c, alpha_min):
    """(usable, w) of a neighbour: inside the layer, non-empty, real depth, alpha >= alpha_min."""
    if r < 0 or c < 0 or r >= px.shape[0] or c >= px.shape[1]:
        return False, 0.0
    zn = z[r, c]
    if not (zn > 0.0):
        return False, 0.0
    if pixel_empty(px, r, c):
        return False, 0.0
    if load(px[r, c, 3], lut) < alpha_min:
        return False, 0.0
    return True, 1.0 / np.float64(zn)


@serial
def layer_model(px, z, lut, r, c, closest):
    """(wc, gx, gy): the local reciprocal-depth model of a layer at its pixel (r, c).

    The pixel must have a real depth (0 < z <= inf).  See the module text.
    """
    w0 = 1.0 / np.float64(z[r, c])
    amin = ALPHA_REL * load(px[r, c, 3], lut)
    ok1, w1 = neighbour_w(px, z, lut, r, c - 1, amin)
    ok2, w2 = neighbour_w(px, z, lut, r, c - 2, amin)
    ok3, w3 = neighbour_w(px, z, lut, r, c + 1, amin)
    ok4, w4 = neighbour_w(px, z, lut, r, c + 2, amin)
    gx = axis_slope(w0, ok1, w0 - w1, ok1 and ok2, w1 - w2, ok3, w3 - w0, ok3 and ok4, w4 - w3)
    ok1, w1 = neighbour_w(px, z, lut, r - 1, c, amin)
    ok2, w2 = neighbour_w(px, z, lut, r - 2, c, amin)
    ok3, w3 = neighbour_w(px, z, lut, r + 1, c, amin)
    ok4, w4 = neighbour_w(px, z, lut, r + 2, c, amin)
    gy = axis_slope(w0, ok1, w0 - w1, ok1 and ok2, w1 - w2, ok3, w3 - w0, ok3 and ok4, w4 - w3)
    wc = w0
    if closest:
        wc = w0 - 0.5 * (abs(gx) + abs(gy))
    return wc, gx, gy


#: :func:`layer_model` inlined (phase 2 of the two-layer comp computes two per candidate pixel)
layer_model_inlined = inline(layer_model.py_func)


# --------------------------------------------------------------------------- the 16 cases

@inline
def edge_fraction(gp, gq):
    """Where ``g`` crosses zero on the edge from P to Q, as a fraction from P (signs of gp, gq differ)."""
    t = gp / (gp - gq)
    if t < 0.0:
        return 0.0
    if t > 1.0:
        return 1.0
    return t


@serial
def corner_beta(g0, g1, g2, g3):
    """Duff's beta from the corner differences ``g = w_f - w_b`` (TL, TR, BR, BL); returns (beta, mask).

    Bit k of ``mask`` is set when f is in front at corner k (``g >= 0``).

    * mask 0 / 15 (whole): 0 / 1;
    * one f corner k: ``s t / 2``, s and t the crossing fractions on the two
      edges at k measured from k; one b corner: ``1 - s t / 2`` likewise;
    * two adjacent f corners (split): ``(s + t) / 2``, measured from the f
      corners along the two crossed edges;
    * two opposite f corners (saddle): X = mean crossing fraction of the top
      and bottom edges (from the left), Y = mean of the left and right edges
      (from the top); f holds the quadrants at its corners.

    >>> round(corner_beta(1.0, -1.0, -1.0, -1.0)[0], 6)   # TL corner, s = t = 1/2
    0.125
    """
    m = 0
    if g0 >= 0.0:
        m |= 1
    if g1 >= 0.0:
        m |= 2
    if g2 >= 0.0:
        m |= 4
    if g3 >= 0.0:
        m |= 8
    if m == 0:
        return 0.0, m
    if m == 15:
        return 1.0, m
    # single corners: f corner (one bit) or b corner (three bits)
    if m == 1 or m == 14:
        v = 0.5 * edge_fraction(g0, g1) * edge_fraction(g0, g3)
        return (v if m == 1 else 1.0 - v), m
    if m == 2 or m == 13:
        v = 0.5 * edge_fraction(g1, g0) * edge_fraction(g1, g2)
        return (v if m == 2 else 1.0 - v), m
    if m == 4 or m == 11:
        v = 0.5 * edge_fraction(g2, g1) * edge_fraction(g2, g3)
        return (v if m == 4 else 1.0 - v), m
    if m == 8 or m == 7:
        v = 0.5 * edge_fraction(g3, g2) * edge_fraction(g3, g0)
        return (v if m == 8 else 1.0 - v), m
    # splits: f on one side, fractions measured from the f corners
    if m == 3:   # TL, TR: top
        return 0.5 * (edge_fraction(g0, g3) + edge_fraction(g1, g2)), m
    if m == 6:   # TR, BR: right
        return 0.5 * (edge_fraction(g1, g0) + edge_fraction(g2, g3)), m
    if m == 12:  # BR, BL: bottom
        return 0.5 * (edge_fraction(g2, g1) + edge_fraction(g3, g0)), m
    if m == 9:   # BL, TL: left
        return 0.5 * (edge_fraction(g3, g2) + edge_fraction(g0, g1)), m
    # saddles (5: TL+BR, 10: TR+BL)
    x = 0.5 * (edge_fraction(g0, g1) + edge_fraction(g3, g2))
    y = 0.5 * (edge_fraction(g0, g3) + edge_fraction(g1, g2))
    if m == 5:
        b = x * y + (1.0 - x) * (1.0 - y)
    else:
        b = (1.0 - x) * y + x * (1.0 - y)
    return min(1.0, max(0.0, b)), m


@inline
def model_corners_beta(wcf, gxf, gyf, wcb, gxb, gyb):
    """beta of f against b from their local models evaluated at the four corners."""
    dc = wcf - wcb
    dx = 0.5 * (gxf - gxb)
    dy = 0.5 * (gyf - gyb)
    return corner_beta(dc - dx - dy, dc + dx - dy, dc + dx + dy, dc - dx + dy)


# --------------------------------------------------------------------------- the pixel

@serial
def over_acc(acc, trans, r, g, b, a):
    """acc += trans * (r, g, b, a); returns the new transmittance trans * (1 - a)."""
    acc[0] += trans * r
    acc[1] += trans * g
    acc[2] += trans * b
    acc[3] += trans * a
    return trans * (1.0 - a)


@inline
def beta_blend(beta, fr, fg, fb, fa, br, bg, bb, ba):
    """Duff's comp: ``beta (f over b) + (1 - beta) (b over f)`` of two premultiplied pixels.

    The pure cases are not blended, so that an inf colour in the hidden
    order cannot turn into 0 * inf = NaN.
    """
    if beta >= 1.0:
        return fr + (1.0 - fa) * br, fg + (1.0 - fa) * bg, fb + (1.0 - fa) * bb, fa + (1.0 - fa) * ba
    if beta <= 0.0:
        return br + (1.0 - ba) * fr, bg + (1.0 - ba) * fg, bb + (1.0 - ba) * fb, ba + (1.0 - ba) * fa
    nb = 1.0 - beta
    return (beta * (fr + (1.0 - fa) * br) + nb * (br + (1.0 - ba) * fr),
            beta * (fg + (1.0 - fa) * bg) + nb * (bg + (1.0 - ba) * fg),
            beta * (fb + (1.0 - fa) * bb) + nb * (bb + (1.0 - ba) * fb),
            beta * (fa + (1.0 - fa) * ba) + nb * (ba + (1.0 - ba) * fa))


@inline
def layer_w_range(wl, r, c, closest):
    """(lo, hi): the W range of a layer over its pixel (r, c), which has a real depth, bounded by the
    largest one-sided step to a neighbour of real depth along each axis (:func:`w_step`)."""
    wv = np.float64(wl[r, c])
    sx = 0.0
    sy = 0.0
    if c > 0:
        sx = w_step(wv, wl[r, c - 1], 0.0)
    if c + 1 < wl.shape[1]:
        sx = max(sx, w_step(wv, wl[r, c + 1], 0.0))
    if r > 0:
        sy = w_step(wv, wl[r - 1, c], 0.0)
    if r + 1 < wl.shape[0]:
        sy = max(sy, w_step(wv, wl[r + 1, c], 0.0))
    return w_range(wv, sx, sy, closest)


@inline
def classify_layers(rgbas, ws, offs, closest, mode, i, j, cls, key, lo, hi):
    """Per layer k at output pixel (i, j): its class ``cls[k]``, its W ``key[k]`` and its W range over
    the pixel ``lo[k] .. hi[k]`` (the W itself but for a real depth with MODE_AUTO).  Returns how many
    layers are present (not empty there)."""
    npresent = 0
    for k in range(len(rgbas)):
        px = rgbas[k]
        r, c = local_index(px.shape[0], px.shape[1], offs, k, i, j)
        cls[k] = CLASS_EMPTY
        if r < 0 or pixel_empty(px, r, c):
            continue
        npresent += 1
        wv = np.float64(ws[k][r, c])
        if wv == np.inf:
            cls[k] = CLASS_NEAR
        elif wv == -np.inf:
            cls[k] = CLASS_NODEPTH
        else:
            cls[k] = CLASS_DEPTH
        key[k] = wv
        lo[k] = wv
        hi[k] = wv
        if cls[k] == CLASS_DEPTH and mode == MODE_AUTO:
            a, b = layer_w_range(ws[k], r, c, closest)
            lo[k] = a
            hi[k] = b
    return npresent


@inline
def depth_order(cls, key, order):
    """``order[:m]`` = the present layers, the largest key (nearest) first, ties to the earlier input
    (an insertion sort: a pixel has few layers); returns m."""
    m = 0
    for k in range(len(cls)):
        if cls[k] != CLASS_EMPTY:
            order[m] = k
            m += 1
    for a in range(1, m):
        v = order[a]
        b = a - 1
        while b >= 0 and key[order[b]] < key[v]:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = v
    return m


@inline
def cluster_end(cls, lo, hi, order, start, m, mode):
    """End (exclusive, in ``order``) of the cluster that starts at ``order[start]``: the layers of real
    depth behind it whose W ranges chain by overlap (every one with MODE_ANALYTIC, every layer with
    MODE_SUBSAMPLE); any other layer is a cluster of its own."""
    end = start + 1
    k0 = order[start]
    if mode == MODE_SUBSAMPLE:
        end = m
    elif cls[k0] == CLASS_DEPTH:
        cl = lo[k0]
        while end < m and cls[order[end]] == CLASS_DEPTH:
            ke = order[end]
            if mode == MODE_AUTO and hi[ke] < cl:
                break
            cl = min(cl, lo[ke])
            end += 1
    return end


@inline
def layer_pixel(rgbas, offs, lut, k, i, j):
    """(r, g, b, a) float64 of layer k at output pixel (i, j), which it covers."""
    px = rgbas[k]
    r, c = local_index(px.shape[0], px.shape[1], offs, k, i, j)
    return load(px[r, c, 0], lut), load(px[r, c, 1], lut), load(px[r, c, 2], lut), load(px[r, c, 3], lut)


@inline
def cluster_models(rgbas, zs, offs, lut, cls, key, order, start, end, closest, i, j, model):
    """``model[k]`` = (wc, gx, gy) for each layer k of the cluster ``order[start:end]``: its local depth
    model (:func:`layer_model`) for a real depth, its constant W otherwise."""
    for q in range(start, end):
        k = order[q]
        if cls[k] == CLASS_DEPTH:
            px = rgbas[k]
            r, c = local_index(px.shape[0], px.shape[1], offs, k, i, j)
            wc, gx, gy = layer_model(px, zs[k], lut, r, c, closest)
            model[k, 0] = wc
            model[k, 1] = gx
            model[k, 2] = gy
        else:
            model[k, 0] = key[k]
            model[k, 1] = 0.0
            model[k, 2] = 0.0


@inline
def comp_pair(rgbas, offs, lut, ka, kb, model, i, j, acc, trans, debug, first, out_beta, out_flags):
    """A cluster of two layers (Duff's 16 cases, :func:`beta_blend`) ``over`` onto ``acc``; returns the
    new transmittance.  ``f`` is the earlier input of the two; ``first``: the pixel's front cluster
    (whose beta the debug output shows)."""
    kf = min(ka, kb)
    kb = max(ka, kb)
    beta, msk = model_corners_beta(model[kf, 0], model[kf, 1], model[kf, 2],
                                   model[kb, 0], model[kb, 1], model[kb, 2])
    fr, fg, fb, fa = layer_pixel(rgbas, offs, lut, kf, i, j)
    br, bg, bb, ba = layer_pixel(rgbas, offs, lut, kb, i, j)
    cr, cg, cb, ca = beta_blend(beta, fr, fg, fb, fa, br, bg, bb, ba)
    trans = over_acc(acc, trans, cr, cg, cb, ca)
    if debug:
        if msk != 0 and msk != 15:
            out_flags[i, j] |= FLAG_CONFUSED
        out_flags[i, j] |= FLAG_EXAMINED
        if first and kf == 0:
            out_beta[i, j] = beta
    return trans


@inline
def write_composite(rgbas, offs, single, acc, out_rgba, i, j):
    """``out_rgba[i, j]``: 0 when nothing contributed (``single`` -1), the one contributing layer's
    pixel bit for bit (``single`` >= 0), else the accumulated colour."""
    if single == -1:
        clear_pixel(out_rgba, i, j)
    elif single >= 0:
        px = rgbas[single]
        r, c = local_index(px.shape[0], px.shape[1], offs, single, i, j)
        copy_pixel(px, r, c, out_rgba, i, j)
    else:
        store(out_rgba, i, j, 0, acc[0])
        store(out_rgba, i, j, 1, acc[1])
        store(out_rgba, i, j, 2, acc[2])
        store(out_rgba, i, j, 3, acc[3])


@inline
def comp_pixel(rgbas, zs, ws, offs, lut, closest, mode, k_sub, i, j,
               out_rgba, out_z, debug, out_beta, out_flags,
               cls, key, lo, hi, order, model, acc):
    """Composite all layers at output pixel (i, j); scratch arrays are this row's (length N).

    The present layers in depth order form clusters (:func:`cluster_end`), which go ``over`` the
    result front to back: a lone layer as it is, two by Duff's 16 cases, more by sampling their
    models.  Z is the front layer's.
    """
    npresent = classify_layers(rgbas, ws, offs, closest, mode, i, j, cls, key, lo, hi)
    if debug:
        out_beta[i, j] = 0.0
        out_flags[i, j] = 0
    if npresent == 0:
        clear_pixel(out_rgba, i, j)
        out_z[i, j] = np.inf
        return
    m = depth_order(cls, key, order)
    front = order[0]
    fpx = rgbas[front]
    fr, fc = local_index(fpx.shape[0], fpx.shape[1], offs, front, i, j)
    out_z[i, j] = zs[front][fr, fc]

    for ch in range(4):
        acc[ch] = 0.0
    trans = 1.0
    single = -1  # the one layer contributing unchanged, -2 when a cluster or several layers do
    start = 0
    while start < m and trans != 0.0:
        end = cluster_end(cls, lo, hi, order, start, m, mode)
        k0 = order[start]
        if end - start == 1:
            cr, cg, cb, ca = layer_pixel(rgbas, offs, lut, k0, i, j)
            trans = over_acc(acc, trans, cr, cg, cb, ca)
            single = k0 if single == -1 else -2
            if debug and start == 0 and k0 == 0:
                out_beta[i, j] = 1.0
        else:
            single = -2
            cluster_models(rgbas, zs, offs, lut, cls, key, order, start, end, closest, i, j, model)
            if end - start == 2 and mode != MODE_SUBSAMPLE:
                trans = comp_pair(rgbas, offs, lut, order[start], order[start + 1], model, i, j, acc, trans,
                                  debug, start == 0, out_beta, out_flags)
            else:
                trans = sample_cluster(rgbas, offs, lut, order, start, end, model, k_sub, i, j,
                                       acc, trans, debug, out_beta, out_flags)
        start = end
    write_composite(rgbas, offs, single, acc, out_rgba, i, j)


@serial
def sample_cluster(rgbas, offs, lut, order, start, end, model, k_sub, i, j,
                   acc, trans, debug, out_beta, out_flags):
    """Composite the cluster ``order[start:end]`` by K x K point sampling of the layer models.

    At each point ``((a + 1/2)/K - 1/2, (b + 1/2)/K - 1/2)`` the layers are
    ordered by model ``w`` (nearest first, ties to the earlier input) and
    composited front to back with ``over``; the point results are averaged
    and the average goes ``over`` onto ``acc``.  Returns the new transmittance.
    """
    sr = 0.0
    sg = 0.0
    sb = 0.0
    sa = 0.0
    first0 = 0
    changed = False
    first_prev = -1
    inv = 1.0 / k_sub
    for a_ in range(k_sub):
        y = (a_ + 0.5) * inv - 0.5
        for b_ in range(k_sub):
            x = (b_ + 0.5) * inv - 0.5
            used = np.int64(0)
            t = 1.0
            pr = 0.0
            pg = 0.0
            pb = 0.0
            pa = 0.0
            first = -1
            for _step in range(start, end):
                best = -1
                bw = -np.inf
                for q in range(start, end):
                    kq = order[q]
                    if used & (np.int64(1) << kq):
                        continue
                    wq = model[kq, 0] + model[kq, 1] * x + model[kq, 2] * y
                    if best < 0 or wq > bw or (wq == bw and kq < best):
                        best = kq
                        bw = wq
                used |= np.int64(1) << best
                if first < 0:
                    first = best
                if t != 0.0:
                    px = rgbas[best]
                    r, c = local_index(px.shape[0], px.shape[1], offs, best, i, j)
                    al = load(px[r, c, 3], lut)
                    pr += t * load(px[r, c, 0], lut)
                    pg += t * load(px[r, c, 1], lut)
                    pb += t * load(px[r, c, 2], lut)
                    pa += t * al
                    t = t * (1.0 - al)
            sr += pr
            sg += pg
            sb += pb
            sa += pa
            if first == 0:
                first0 += 1
            if first_prev >= 0 and first != first_prev:
                changed = True
            first_prev = first
    nn = 1.0 / (k_sub * k_sub)
    if debug:
        out_flags[i, j] |= FLAG_EXAMINED
        if changed:
            out_flags[i, j] |= FLAG_CONFUSED
        if start == 0:
            out_beta[i, j] = first0 * nn
    return over_acc(acc, trans, sr * nn, sg * nn, sb * nn, sa * nn)


@parallel
def comp_rows(rgbas, zs, ws, offs, lut, closest, mode, k_sub, out_rgba, out_z, debug,
              out_beta, out_flags, s_cls, s_key, s_lo, s_hi, s_order, s_model, s_acc, row0, row1):
    """Row-parallel driver of :func:`comp_pixel` over output rows ``row0 .. row1 - 1``; ``s_*`` are
    per-row scratch arrays (H, N[, 3|4]).

    ``rgbas``, ``zs``, ``offs`` as in :mod:`rgbaz.kernels.flat` (the layers stacked: one compiled
    signature for any N); ``ws`` ``(N, h, w)`` float32 W = 1/Z of each layer, NaN where empty.
    """
    w = out_rgba.shape[1]
    for i in prange(row0, row1):
        cls = s_cls[i]
        key = s_key[i]
        lo = s_lo[i]
        hi = s_hi[i]
        order = s_order[i]
        model = s_model[i]
        acc = s_acc[i]
        for j in range(w):
            comp_pixel(rgbas, zs, ws, offs, lut, closest, mode, k_sub, i, j,
                       out_rgba, out_z, debug, out_beta, out_flags,
                       cls, key, lo, hi, order, model, acc)


# --------------------------------------------------------------------------- two layers on one grid
#
# ``comp`` of two layers sharing the output window (the common case) in two phases:
#
# 1. one streaming pass (rows in parallel, in chunks that keep W = 1/Z of three rows of each layer
#    in a ring buffer, so each Z is inverted once): ``over`` of the two layers in the per-pixel depth
#    order (what every pixel that is not a candidate gets), the candidate test of comp_pixel (both
#    layers of real depth and, with MODE_AUTO, overlapping W ranges over the pixel from the
#    4-neighbours; a float32 superset first, the float64 test on the few pixels it lets through),
#    a compact list of candidate columns per row, and each row's W range per layer;
# 2. the analytic 16-case kernel on the listed candidates only (about 1% of a typical frame).
#
# Every row loop of phase 1 is branch-free so that it vectorises; the result has the same bytes as
# comp_rows (tests/test_comp.py).

_I32_MAX = np.int32(2147483647)
_I32_MIN = np.int32(-2147483648)
_I32_MAG = np.int32(0x7FFFFFFF)


@inline
def sortable_f32(v):
    """An int32 that orders like the float32 ``v`` (not NaN): min/max reductions on it vectorise."""
    b = f32_bits(v)
    return b ^ ((b >> np.int32(31)) & _I32_MAG)


def px_empty(prow, j):
    """True when pixel j of a row (packed-half ``(W,)`` uint64 or float32 ``(W, 4)``) is empty."""
    raise NotImplementedError


@overload(px_empty, inline="always", jit_options=dict(cache=True))
def _px_empty_impl(prow, j):
    if prow.ndim == 1:
        def impl(prow, j):
            return half4_empty(prow[j])
    else:
        def impl(prow, j):
            return f32x4_empty(prow, j)
    return impl


def over_in_order(frow, brow, j, swap, orow):
    """``orow[j]`` = front over back (rows of packed-half ``(W,)`` uint64 or float32 ``(W, 4)`` arrays),
    front = b when ``swap`` else f, with the copy rules of over_pixel."""
    raise NotImplementedError


@overload(over_in_order, inline="always", jit_options=dict(cache=True))
def _over_in_order_impl(frow, brow, j, swap, orow):
    if frow.ndim == 1:
        def impl(frow, brow, j, swap, orow):
            fv = frow[j]
            bv = brow[j]
            v, _, _ = half4_over_select(bv if swap else fv, fv if swap else bv)
            orow[j] = v
    elif orow.dtype == types.float64:  # comp's per-layer weights (rgbaz.ops.carry): not rounded
        def impl(frow, brow, j, swap, orow):
            fe = f32x4_empty(frow, j)
            be = f32x4_empty(brow, j)
            front_empty = be if swap else fe
            back_empty = fe if swap else be
            fa = np.float64(brow[j, 3] if swap else frow[j, 3])
            t = 1.0 - fa
            copy_front = back_empty or fa == 1.0
            for ch in range(4):
                x = np.float64(brow[j, ch] if swap else frow[j, ch])
                y = np.float64(frow[j, ch] if swap else brow[j, ch])
                v = x + t * y
                v = x if copy_front else v
                v = y if front_empty else v
                v = 0.0 if (front_empty and back_empty) else v
                orow[j, ch] = v
    else:
        def impl(frow, brow, j, swap, orow):
            fe = f32x4_empty(frow, j)
            be = f32x4_empty(brow, j)
            front_empty = be if swap else fe
            back_empty = fe if swap else be
            fa = np.float64(brow[j, 3] if swap else frow[j, 3])
            t = 1.0 - fa
            copy_front = back_empty or fa == 1.0
            for ch in range(4):
                x = brow[j, ch] if swap else frow[j, ch]
                y = frow[j, ch] if swap else brow[j, ch]
                v = np.float32(np.float64(x) + t * np.float64(y))
                v = x if copy_front else v
                v = y if front_empty else v
                v = np.float32(0.0) if (front_empty and back_empty) else v
                orow[j, ch] = v
    return impl


@inline
def fill_w_row(prow, zrow, wrow):
    """``wrow[1 + j]`` = W of pixel j of a row (see :func:`reciprocal_depth`), NaN where empty; the
    two padding entries are left alone (NaN: no neighbour)."""
    for j in range(zrow.shape[0]):
        zz = zrow[j]
        v = np.float32(np.float32(1.0) / zz)  # = float32(1/float64(z)): one rounding either way
        v = np.float32(np.inf) if zz == 0.0 else v
        v = np.float32(-np.inf) if not (zz > 0.0 or zz == 0.0) else v
        wrow[1 + j] = np.float32(np.nan) if px_empty(prow, j) else v


@inline
def w_row_range(wrow, out):
    """``out[0], out[1]`` = min and max of the non-NaN W of a row (inf, -inf when none)."""
    lo = _I32_MAX
    hi = _I32_MIN
    for j in range(1, wrow.shape[0] - 1):
        v = wrow[j]
        k = sortable_f32(v)
        lo = min(lo, k if v == v else _I32_MAX)
        hi = max(hi, k if v == v else _I32_MIN)
    out[0] = np.inf if lo == _I32_MAX else np.float64(bits_f32(lo ^ ((lo >> np.int32(31)) & _I32_MAG)))
    out[1] = -np.inf if hi == _I32_MIN else np.float64(bits_f32(hi ^ ((hi >> np.int32(31)) & _I32_MAG)))


@inline
def w_bounds(up, row, down, j, closest):
    """(lo, hi): the W range of a layer over pixel j from its 4-neighbours (:func:`layer_w_range` on
    padded rows)."""
    wv = np.float64(row[j + 1])
    sx = max(w_step(wv, row[j], 0.0), w_step(wv, row[j + 2], 0.0))
    sy = max(w_step(wv, up[j + 1], 0.0), w_step(wv, down[j + 1], 0.0))
    return w_range(wv, sx, sy, closest)


@inline
def depth_order_row(fr, br, order):
    """``order[j]``: 0 when f is in front (the larger W; ties and f alone go to f), 1 when b is, 2 when
    both are empty (W NaN).  ``fr``, ``br`` are padded W rows."""
    for j in range(order.shape[0]):
        vf = fr[j + 1]
        vb = br[j + 1]
        o = np.uint8(1) if (vb == vb) and (not (vf == vf) or vb > vf) else np.uint8(0)
        order[j] = np.uint8(2) if not (vf == vf or vb == vb) else o


@serial
def over_in_order_row(frow, brow, order, orow):
    """One row of ``over`` in the per-pixel depth order (see :func:`over_in_order`)."""
    for j in range(order.shape[0]):
        over_in_order(frow, brow, j, order[j] == 1, orow)


@inline
def front_z_row(fzrow, bzrow, order, ozrow):
    """One row of Z: the front layer's Z, inf where both layers are empty."""
    for j in range(order.shape[0]):
        o = order[j]
        z = bzrow[j] if o == 1 else fzrow[j]
        ozrow[j] = np.float32(np.inf) if o == 2 else z


@serial
def maybe_candidate_row(fu, fr, fd, bu, br, bd, every, flags):
    """``flags[j]`` = 1 where pixel j may be a candidate: both layers of real depth and their W within
    the sum of both footprints (plus margins far above float32 rounding) of each other.

    A cheap float32 superset of :func:`is_candidate` (which needs float64): the exact test then runs
    on the flagged pixels only.  W rows above, at and below, padded.
    """
    for j in range(flags.shape[0]):
        vf = fr[j + 1]
        vb = br[j + 1]
        both_depth = (vf >= 0.0) & (vf < np.inf) & (vb >= 0.0) & (vb < np.inf)
        zero = np.float32(0.0)
        sf = (max(w_step(vf, fr[j], zero), w_step(vf, fr[j + 2], zero))
              + max(w_step(vf, fu[j + 1], zero), w_step(vf, fd[j + 1], zero)))
        sb = (max(w_step(vb, br[j], zero), w_step(vb, br[j + 2], zero))
              + max(w_step(vb, bu[j + 1], zero), w_step(vb, bd[j + 1], zero)))
        s = sf + sb
        near = abs(vf - vb) <= (s * np.float32(1.0001) + np.float32(4e-6) * (vf + vb + s)
                                + np.float32(1e-37))
        flags[j] = np.uint8(both_depth & (near | every))


@serial
def is_candidate(fu, fr, fd, bu, br, bd, j, closest, every):
    """comp_pixel's test at pixel j (both layers of real depth, checked by the caller): coverage is
    computed when the layers' W ranges over the pixel overlap (always when ``every``)."""
    vf = fr[j + 1]
    vb = br[j + 1]
    lo_f, hi_f = w_bounds(fu, fr, fd, j, closest)
    lo_b, hi_b = w_bounds(bu, br, bd, j, closest)
    overlap = (hi_f >= lo_b) if vb > vf else (hi_b >= lo_f)
    return every or overlap


@parallel
def comp2_rows(f, fz, b, bz, closest, mode, debug, rows_per_chunk, out, out_z, out_beta, out_flags,
               ring, flag_rows, orders, cand, ncand, wrange, k0, k1):
    """Phase 1 (see above).  ``f``, ``b`` packed-half ``(H, W)`` uint64 or float32 ``(H, W, 4)``;
    ``ring`` ``(chunks, 2, 3, W + 2)`` float32 scratch; ``orders`` and ``flag_rows`` ``(chunks, W)`` uint8;
    ``cand`` ``(H, W)`` int32 and ``ncand`` ``(H,)`` int64 receive the candidate columns;
    ``wrange`` ``(H, 2, 2)`` float64 the (min, max) W of each row and layer.  Iterations ``k0 .. k1 - 1``
    of :func:`~rgbaz.kernels.codes.interleaved_iterations` over the chunks (all: 0 and that count)."""
    h, w = fz.shape
    nchunks = ring.shape[0]
    mc = -(-nchunks // ROW_INTERLEAVE)
    # beyond the last iteration k would map onto a chunk again (and two bands could share its scratch)
    for k in prange(k0, min(k1, ROW_INTERLEAVE * mc)):
        ch = k // mc + ROW_INTERLEAVE * (k % mc)  # interleaved as in comp2_candidates
        if ch >= nchunks:
            continue
        i0 = ch * rows_per_chunk
        i1 = min(h, i0 + rows_per_chunk)
        wf = ring[ch, 0]
        wb = ring[ch, 1]
        flags = flag_rows[ch]
        for slot in range(3):  # the padding columns: no neighbour beyond the window's edge
            wf[slot, 0] = np.nan
            wf[slot, w + 1] = np.nan
            wb[slot, 0] = np.nan
            wb[slot, w + 1] = np.nan
        # W rows i0 - 1 .. i1 (row r into slot r % 3); row i is composited once row i + 1 is in
        for r in range(i0 - 1, i1 + 1):
            if i0 >= i1:
                break
            slot = (r + 3) % 3
            if r >= 0 and r < h:
                fill_w_row(f[r], fz[r], wf[slot])
                fill_w_row(b[r], bz[r], wb[slot])
            else:
                wf[slot, :] = np.nan
                wb[slot, :] = np.nan
            i = r - 1
            if i < i0:
                continue
            fu, fr, fd = wf[(i + 2) % 3], wf[i % 3], wf[(i + 1) % 3]
            bu, br, bd = wb[(i + 2) % 3], wb[i % 3], wb[(i + 1) % 3]
            w_row_range(fr, wrange[i, 0])
            w_row_range(br, wrange[i, 1])
            # separate loops with few arrays each: LLVM vectorises a loop only when it can check at
            # run time that its arrays do not overlap, and gives up beyond about eight pairs; the two big
            # row functions are real calls (once per row: free) so that each is compiled once
            order = orders[ch]
            depth_order_row(fr, br, order)
            over_in_order_row(f[i], b[i], order, out[i])
            front_z_row(fz[i], bz[i], order, out_z[i])
            every = mode == MODE_ANALYTIC
            maybe_candidate_row(fu, fr, fd, bu, br, bd, every, flags)
            if debug:
                for j in range(w):
                    out_beta[i, j] = np.float32(1.0) if order[j] == 0 else np.float32(0.0)
                    out_flags[i, j] = np.uint8(0)
            n = 0
            crow = cand[i]
            for j in range(w):
                if flags[j] and is_candidate(fu, fr, fd, bu, br, bd, j, closest, every):
                    crow[n] = j
                    n += 1
            ncand[i] = n


@parallel
def comp2_candidates(pf, zf, pb, zb, lut, closest, cand, ncand, out, debug, out_beta, out_flags, k0, k1):
    """Phase 2: the analytic kernel (comp_pixel's cluster of two) on the listed candidate pixels.

    ``pf``, ``pb`` are the layers as ``(H, W, 4)`` (half bits or float32), ``out`` likewise; Z was
    written by phase 1 (the front layer's Z does not depend on beta).  Iterations ``k0 .. k1 - 1`` of
    :func:`~rgbaz.kernels.codes.interleaved_iterations` over the rows.
    """
    h = ncand.shape[0]
    # prange hands each thread one contiguous block of iterations, and candidates often gather in a
    # band of rows (a crossing in one half of the image): iteration k visits row q + P t (q = k // m,
    # t = k % m), so that every block of iterations samples the whole height
    m = -(-h // ROW_INTERLEAVE)
    for k in prange(k0, min(k1, ROW_INTERLEAVE * m)):  # (no row twice, as in comp2_rows)
        i = k // m + ROW_INTERLEAVE * (k % m)
        if i >= h:
            continue
        for q in range(ncand[i]):
            j = cand[i, q]
            wcf, gxf, gyf = layer_model_inlined(pf, zf, lut, i, j, closest)
            wcb, gxb, gyb = layer_model_inlined(pb, zb, lut, i, j, closest)
            beta, msk = model_corners_beta(wcf, gxf, gyf, wcb, gxb, gyb)
            cr, cg, cb, ca = beta_blend(beta, load(pf[i, j, 0], lut), load(pf[i, j, 1], lut),
                                        load(pf[i, j, 2], lut), load(pf[i, j, 3], lut),
                                        load(pb[i, j, 0], lut), load(pb[i, j, 1], lut),
                                        load(pb[i, j, 2], lut), load(pb[i, j, 3], lut))
            # over_acc onto an empty accumulator, as comp_pixel does
            store(out, i, j, 0, 0.0 + 1.0 * cr)
            store(out, i, j, 1, 0.0 + 1.0 * cg)
            store(out, i, j, 2, 0.0 + 1.0 * cb)
            store(out, i, j, 3, 0.0 + 1.0 * ca)
            if debug:
                confused = msk != 0 and msk != 15
                out_flags[i, j] = np.uint8(FLAG_EXAMINED | FLAG_CONFUSED if confused else FLAG_EXAMINED)
                out_beta[i, j] = np.float32(beta)
