"""numba kernels of the deep operations built on tidy samples: holdout, frontier holdout, recolor.

Each has a serial per-pixel function and a ``prange`` row driver over rows
``row0 .. row1 - 1`` (the ahead-of-time copies split that range into bands,
:mod:`rgbaz.kernels.aot`).  Layouts are those of :mod:`rgbaz.kernels.deep`:
``offsets`` (P + 1,) int64, ``z``/``zb`` (N,) float32, ``col`` (N, C)
float32 with column 3 the alpha.  The formulas are in :mod:`rgbaz.ops.deepops`
and docs/deep.md.
"""
from __future__ import annotations

import numpy as np
from numba import prange

from .deep import split_fraction
from .jit import inline, parallel


# --------------------------------------------------------------------------- holdout (volumetric)
#
# Input: the tidy merge of A with the holdouts, where every column but the alpha holds A's share
# only (the holdouts' colour columns are 0 when they are merged, so OpenEXR's merge rule gives A's
# part of a coincident sample), column ``share`` is A's share of the alpha (A's alpha merged as if
# it were a colour) and column ``share + 1`` is non-zero where A has a piece.  Column 3 is the
# merged alpha of everything.  A slot at transmittance T (everything in front) contributes T times
# its share to the flattened pixel; the output sample gets alpha w / P and colour T c / P, with P
# the part of the pixel A's earlier output samples leave uncovered, so that front-to-back over of
# the output gives back exactly A's contributions.

@inline
def _holdout_count_pixel(p, offsets, col, present):
    n = 0
    for i in range(offsets[p], offsets[p + 1]):
        if col[i, present] != 0.0:
            n += 1
    return n


@parallel
def holdout_count(offsets, col, present, width, out_counts, row0, row1):
    """Output samples per pixel of the volumetric holdout: the merged slots where A has a piece."""
    for row in prange(row0, row1):
        for x in range(width):
            p = row * width + x
            out_counts[p] = _holdout_count_pixel(p, offsets, col, present)


@inline
def _holdout_pixel(p, offsets, z, zb, col, share, out_offsets, out_z, out_zb, out_col):
    ncol = out_col.shape[1]
    T = 1.0  # transmittance of everything in front of the slot
    P = 1.0  # the part of the pixel A's earlier output samples leave uncovered
    o = out_offsets[p]
    for i in range(offsets[p], offsets[p + 1]):
        am = min(max(np.float64(col[i, 3]), 0.0), 1.0)
        if col[i, share + 1] != 0.0:
            w = T * min(max(np.float64(col[i, share]), 0.0), 1.0)
            out_z[o] = z[i]
            out_zb[o] = zb[i]
            if P > 0.0 and T > 0.0:
                for c in range(ncol):
                    if c != 3:
                        out_col[o, c] = T * np.float64(col[i, c]) / P
                out_col[o, 3] = min(w / P, 1.0)
            else:
                for c in range(ncol):
                    out_col[o, c] = 0.0
            P -= w
            o += 1
        T *= 1.0 - am


@parallel
def holdout_rows(offsets, z, zb, col, share, width, out_offsets, out_z, out_zb, out_col, row0, row1):
    """A's samples held out by everything merged with them (see the block comment above)."""
    for row in prange(row0, row1):
        for x in range(width):
            _holdout_pixel(row * width + x, offsets, z, zb, col, share, out_offsets, out_z, out_zb, out_col)


# --------------------------------------------------------------------------- frontier (oiiotool --deepholdout)

@inline
def _opaque_z_pixel(p, offsets, zb, col):
    # OpenImageIO's DeepData::opaque_z: the back of the first sample (in stored order) with alpha >= 1
    for i in range(offsets[p], offsets[p + 1]):
        if col[i, 3] >= 1.0:
            return zb[i]
    return np.float32(np.inf)


@parallel
def opaque_z_rows(offsets, zb, col, width, out, row0, row1):
    """Per pixel, where the holdout becomes opaque (+inf where it never does)."""
    for row in prange(row0, row1):
        for x in range(width):
            p = row * width + x
            out[p] = _opaque_z_pixel(p, offsets, zb, col)


@inline
def _frontier_pixel(p, offsets, z, zb, t):
    """(samples kept unchanged, 1 if the next one is kept split at t else 0), oiiotool's rule:
    cut at the first sample (stored order) starting behind t; if any kept sample straddles t,
    split it there and cut at the first sample (after splitting) ending behind t."""
    s0, s1 = offsets[p], offsets[p + 1]
    n1 = s1 - s0
    straddles = False
    for k in range(s1 - s0):
        i = s0 + k
        if z[i] > t:
            n1 = k
            break
        if z[i] < t and t < zb[i]:
            straddles = True
    if not straddles:
        return n1, 0
    for k in range(n1):
        i = s0 + k
        if z[i] < t and t < zb[i]:
            return k, 1
        if zb[i] > t:
            return k, 0
    return n1, 0


@parallel
def frontier_count(offsets, z, zb, thresh, width, out_counts, row0, row1):
    """Samples per pixel kept by the frontier holdout (``thresh``: the holdout's opaque Z per pixel)."""
    for row in prange(row0, row1):
        for x in range(width):
            p = row * width + x
            n, split = _frontier_pixel(p, offsets, z, zb, np.float32(thresh[p]))
            out_counts[p] = n + split


@parallel
def frontier_fill(offsets, z, zb, col, thresh, width, out_offsets, out_z, out_zb, out_col, row0, row1):
    """Copy the kept samples; a straddling last one keeps its part in front of the threshold."""
    ncol = col.shape[1]
    for row in prange(row0, row1):
        for x in range(width):
            p = row * width + x
            t = np.float32(thresh[p])
            n, split = _frontier_pixel(p, offsets, z, zb, t)
            s0, o = offsets[p], out_offsets[p]
            for k in range(n):
                out_z[o + k] = z[s0 + k]
                out_zb[o + k] = zb[s0 + k]
                for c in range(ncol):
                    out_col[o + k, c] = col[s0 + k, c]
            if split:
                i, d = s0 + n, o + n
                x_front = (np.float64(t) - np.float64(z[i])) / (np.float64(zb[i]) - np.float64(z[i]))
                a = min(max(np.float64(col[i, 3]), 0.0), 1.0)
                out_z[d] = z[i]
                out_zb[d] = t
                pa = 0.0
                for c in range(ncol):
                    if c != 3:
                        r = split_fraction(a, np.float64(col[i, c]), x_front)
                        pa = r[0]
                        out_col[d, c] = r[1]
                out_col[d, 3] = pa


# --------------------------------------------------------------------------- recolor

@inline
def _recolor_pixel(p, offsets, col, flat, target, ncolour, out_col):
    s0, s1 = offsets[p], offsets[p + 1]
    n = s1 - s0
    if n == 0:
        return
    # B_i, the alpha of samples i.. composited (back to front, kept in the output's alpha column until
    # the forward pass overwrites it); A = B_0 is the flattened alpha of the deep pixel
    B = 0.0
    for i in range(s1 - 1, s0 - 1, -1):
        a = min(max(np.float64(col[i, 3]), 0.0), 1.0)
        B = a + (1.0 - a) * B
        out_col[i, 3] = B
    A = B
    Fa = min(max(np.float64(flat[p, 3]), 0.0), 1.0)
    # Sample i's share of the flattened pixel is T_i a_i / A; with the goal alpha G (Fa with target, else
    # A) it contributes w_i = G T_i a_i / A to the output's alpha, so the output's transmittance in front
    # of it is P_i = 1 - G F_i / A (F_i = 1 - T_i, the alpha in front) = (T_i B_i + (1 - G) F_i) / A:
    # a sum of non-negative terms, where 1 - (the contributions in front) cancels catastrophically behind
    # a nearly opaque sample (an ulp of the front alpha became a relative error of 4e-5 two samples on).
    # Without target, G = A: P_i = T_i, each alpha stays the sample's own and its colour is flat a_i / A.
    T = 1.0  # transmittance in front of sample i in the input
    F = 0.0  # ... and the alpha in front of it, accumulated itself (1 - T rounds a tiny alpha away)
    for i in range(s0, s1):
        a = min(max(np.float64(col[i, 3]), 0.0), 1.0)
        Bi = np.float64(out_col[i, 3])
        if A > 0.0:
            if target:
                den = T * Bi + (1.0 - Fa) * F  # = A P_i
                seen = den > 0.0
                k = T * a / den if seen else 0.0  # share / P_i
                na = min(Fa * k, 1.0)
            else:
                seen = T > 0.0
                k = a / A if seen else 0.0
                na = a if seen else 0.0
        else:  # a pixel without alpha: its samples share the colour equally, one after another
            P = 1.0 - (Fa if target else 0.0) * (i - s0) / n
            seen = P > 0.0
            k = 1.0 / (n * P) if seen else 0.0
            na = min((Fa if target else 0.0) / (n * P), 1.0) if seen else 0.0
        for c in range(ncolour):
            out_col[i, c] = np.float64(flat[p, c]) * k
        out_col[i, 3] = na
        T *= 1.0 - a
        F += (1.0 - F) * a


@parallel
def recolor_rows(offsets, col, flat, target, ncolour, width, out_col, row0, row1):
    """Give each tidy deep sample its share of the flat colour (``flat`` (P, 4) per pixel):
    colour ``F share / P_i``, alpha ``share goal / P_i`` (``goal``: the flat alpha with ``target``,
    else the deep pixel's own), ``P_i`` the output's transmittance in front of the sample."""
    for row in prange(row0, row1):
        for x in range(width):
            _recolor_pixel(row * width + x, offsets, col, flat, target, ncolour, out_col)
