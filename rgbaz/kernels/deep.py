"""numba kernels for decoding deep EXR chunks (see :mod:`rgbaz.io.deep`).

All blocks of a part are inflated by zlib into one concatenated buffer;
these kernels then undo OpenEXR's byte predictor and interleave, turn the
running per-line sample counts into per-pixel counts, and scatter each
line's channel-by-channel samples into the flat sample arrays.  They are
serial on purpose: they are memory-bound and take a few milliseconds for
an HD frame, less than a parallel region's start and barrier cost when the
cores are shared (measured: 43 ms serial against 62 ms with two threads
for v2/LeftView/Trunks.exr on a loaded 2-core machine).  Validation
(negative counts, sizes) is done by the numpy callers.
"""
from __future__ import annotations

import numpy as np
from numba import prange

from .codes import Z_ALPHA_WEIGHTED, Z_FRONT
from .jit import inline, parallel, serial


@serial
def _unpredict_one(src, dst, start, n):
    # running sum mod 256 (d[i] = t[i] - t[i-1] + 128), then re-interleave the two halves
    half = (n + 1) // 2
    acc = np.uint8(0)
    for i in range(n):
        v = src[start + i]
        if i == 0:
            acc = v
        else:
            acc = np.uint8(acc + v + np.uint8(128))
        if i < half:
            dst[start + 2 * i] = acc
        else:
            dst[start + 2 * (i - half) + 1] = acc


@serial
def unpredict_blocks(src, starts, lens, predicted, dst):
    """For every block ``k``: ``dst[block] = undo_predictor_interleave(src[block])``
    when ``predicted[k]``, else a copy."""
    for k in range(starts.size):
        s, n = starts[k], lens[k]
        if predicted[k]:
            _unpredict_one(src, dst, s, n)
        else:
            for i in range(n):
                dst[s + i] = src[s + i]


@serial
def table_counts(tables, table_starts, cx0, cy0, cw, ch, row_start, counts, row_totals):
    """Per-pixel counts from running per-row counts.

    ``tables`` is the int32 view of all decoded count tables; chunk ``k``
    covers ``cw[k] x ch[k]`` pixels at ``(cx0[k], cy0[k])`` of ``counts``
    (relative to the data window).  ``row_totals[row_start[k] + r]`` gets
    the running count at the end of row ``r``.  Negative counts are written
    as they are; the caller rejects them.
    """
    for k in range(table_starts.size):
        p = table_starts[k]
        for r in range(ch[k]):
            prev = 0
            for c in range(cw[k]):
                cum = np.int64(tables[p])
                counts[cy0[k] + r, cx0[k] + c] = cum - prev
                prev = cum
                p += 1
            row_totals[row_start[k] + r] = prev


@serial
def scatter_samples(data, data_starts, cx0, cy0, ch, row_start, row_totals, offsets, width,
                    sizes, group, column, out16, out32):
    """Copy each chunk's samples (per row, per channel) to their places in the flat layout.

    Channel ``c`` has ``sizes[c]`` bytes a sample; when ``group[c]`` is 2
    it goes to ``out16[:, column[c]]``, 4 to ``out32[:, column[c]]``,
    0 means it is skipped.
    """
    nch = sizes.size
    for k in range(data_starts.size):
        pos = data_starts[k]
        for r in range(ch[k]):
            n = row_totals[row_start[k] + r]
            start = offsets[(cy0[k] + r) * width + cx0[k]]
            for c in range(nch):
                sz = sizes[c]
                g = group[c]
                col = column[c]
                if g == 2:
                    for s in range(n):
                        q = pos + 2 * s
                        out16[start + s, col] = np.uint16(data[q]) | (np.uint16(data[q + 1]) << np.uint16(8))
                elif g == 4:
                    for s in range(n):
                        q = pos + 4 * s
                        out32[start + s, col] = (np.uint32(data[q]) | (np.uint32(data[q + 1]) << np.uint32(8))
                                                 | (np.uint32(data[q + 2]) << np.uint32(16))
                                                 | (np.uint32(data[q + 3]) << np.uint32(24)))
                pos += n * sz


# =========================================================================== tidy / merge / flatten
#
# Layout: ``offsets`` (K, P + 1) int64 — K inputs stacked into one set of sample
# arrays, input k's samples of pixel p are ``offsets[k, p] : offsets[k, p + 1]``;
# ``z``/``zb`` (N,) float32 (sanitised: no NaN, zb >= z; zb == z is a point);
# ``col`` (N, C) float32 with column 3 the alpha and every other column a colour
# (or auxiliary) channel associated with it (OpenEXR deep rules).
#
# Tidying one pixel (OpenEXR "Interpreting OpenEXR Deep Pixels", "Making an
# Image Tidy"): every depth that starts or ends a sample is a boundary b_0 <
# ... < b_{u-1}.  Splitting every volume sample at every boundary inside it
# leaves pieces that are either points at some b_j or volumes [b_j, b_{j+1}];
# pieces with the same (Z, ZBack) are merged.  So the output has one slot per
# used point b_j (slot 2j) and per used interval [b_j, b_{j+1}] (slot 2j + 1),
# and slot order *is* (Z, ZBack) order: no sort of samples is needed, only of
# the boundaries.  Pieces arrive at a slot in input order (input 0 first, then
# file order), which fixes the merge order deterministically.

FLT_MIN = np.float64(1.1754943508222875e-38)  # smallest normal float32 (OpenEXR's threshold)
DBL_MAX = np.float64(1.7976931348623157e308)


@serial
def _sort_segment(b, s, m):
    # insertion sort for the short runs deep pixels usually have, numba's sort otherwise
    if m <= 24:
        for i in range(s + 1, s + m):
            v = b[i]
            j = i - 1
            while j >= s and b[j] > v:
                b[j + 1] = b[j]
                j -= 1
            b[j + 1] = v
    else:
        b[s:s + m].sort()


@serial
def _find(b, s, u, v):
    # index of v among the unique sorted boundaries b[s : s + u] (v is always present)
    lo, hi = 0, u - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if b[s + mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@inline
def _tidy_count_pixel(p, offsets, z, zb, comb, bnd, nbnd, slots):
    """Boundaries and slot numbers of pixel p; returns its number of output samples."""
    K = offsets.shape[0]
    s2 = 2 * comb[p]
    s4 = 4 * comb[p]
    if comb[p + 1] - comb[p] == 1:
        # one sample (the common case): nothing to split, merge or sort
        for k in range(K):
            if offsets[k, p + 1] > offsets[k, p]:
                i = offsets[k, p]
                bnd[s2] = z[i]
                if zb[i] > z[i]:
                    bnd[s2 + 1] = zb[i]
                    nbnd[p] = 2
                    slots[s4] = -1
                    slots[s4 + 1] = 0
                    slots[s4 + 2] = -1
                    slots[s4 + 3] = -1
                else:
                    nbnd[p] = 1
                    slots[s4] = 0
                    slots[s4 + 1] = -1
        return 1
    m = 0
    for k in range(K):
        for i in range(offsets[k, p], offsets[k, p + 1]):
            bnd[s2 + m] = z[i]
            m += 1
            if zb[i] > z[i]:
                bnd[s2 + m] = zb[i]
                m += 1
    if m == 0:
        nbnd[p] = 0
        return 0
    _sort_segment(bnd, s2, m)
    u = 1
    for i in range(1, m):
        if bnd[s2 + i] != bnd[s2 + u - 1]:
            bnd[s2 + u] = bnd[s2 + i]
            u += 1
    nbnd[p] = u
    for q in range(2 * u):
        slots[s4 + q] = 0
    for k in range(K):
        for i in range(offsets[k, p], offsets[k, p + 1]):
            j = _find(bnd, s2, u, np.float64(z[i]))
            if zb[i] > z[i]:
                jb = _find(bnd, s2, u, np.float64(zb[i]))
                for q in range(j, jb):
                    slots[s4 + 2 * q + 1] = 1
            else:
                slots[s4 + 2 * j] = 1
    n = 0
    for q in range(2 * u):
        if slots[s4 + q]:
            slots[s4 + q] = n
            n += 1
        else:
            slots[s4 + q] = -1
    return n


@parallel
def tidy_count(offsets, z, zb, comb, width, bnd, nbnd, slots, out_counts, row0, row1):
    """Pass 1 of tidying: output samples per pixel of rows ``row0 .. row1 - 1`` (in parallel)."""
    for row in prange(row0, row1):
        for x in range(width):
            p = row * width + x
            out_counts[p] = _tidy_count_pixel(p, offsets, z, zb, comb, bnd, nbnd, slots)


@serial
def split_fraction(a, c, x):
    """Alpha and colour of the fraction ``x`` (of the depth range) of a volume sample.

    alpha = 1 - (1 - a)**x computed as -expm1(x log1p(-a)); colour scaled by
    the same ratio as alpha.  a = 1 stays opaque with its colour; below
    FLT_MIN alpha and colour scale linearly (the limit for a -> 0).
    (OpenEXR, "Interpreting OpenEXR Deep Pixels", splitVolumeSample.)
    """
    if a >= 1.0:
        return 1.0, c
    if a > FLT_MIN:
        ap = -np.expm1(x * np.log1p(-a))
        return ap, c * (ap / a)
    return a * x, c * x


@serial
def merge_colour(a1, c1, a2, c2):
    """OpenEXR's merge of two coincident samples (mergeOverlappingSamples), one colour channel.

    ``a1``, ``a2`` are already clamped to [0, 1].  Returns the merged colour;
    the merged alpha is a1 + a2 - a1 a2.
    """
    if a1 == 1.0 and a2 == 1.0:
        return (c1 + c2) / 2.0
    if a1 == 1.0:
        return c1
    if a2 == 1.0:
        return c2
    am = a1 + a2 - a1 * a2
    u1 = -np.log1p(-a1)
    v1 = u1 / a1 if u1 < a1 * DBL_MAX else 1.0
    u2 = -np.log1p(-a2)
    v2 = u2 / a2 if u2 < a2 * DBL_MAX else 1.0
    u = u1 + u2
    w = am / u if (u > 1.0 or am < u * DBL_MAX) else 1.0
    return (c1 * v1 + c2 * v2) * w


@serial
def merge_alpha(a1, a2):
    """Merged alpha a1 + a2 - a1 a2, exactly 1 when either sample is opaque (the formula can
    round to 1 - ulp there, which would let a later merge mix colour into an opaque sample)."""
    if a1 == 1.0 or a2 == 1.0:
        return 1.0
    return a1 + a2 - a1 * a2


@serial
def _clamp01(a):
    if a < 0.0:
        return 0.0
    if a > 1.0:
        return 1.0
    return a


@serial
def _put(slot_out, filled, acol, ncol, out_col, piece, pa, data):
    # write piece (colours in piece[:], alpha pa) into output sample slot_out, merging if occupied.
    # A data column (data[c] = 1: normals, IDs, motion) is never blended: the slot keeps the value of
    # the first piece (input order, then file order) that has one (NaN marks an input without the
    # channel), unless that piece had no alpha and this one has (the front-most contributing sample)
    if not filled[slot_out]:
        filled[slot_out] = 1
        for c in range(ncol):
            out_col[slot_out, c] = piece[c] if c != acol else pa
        return
    a1 = _clamp01(np.float64(out_col[slot_out, acol]))
    a2 = _clamp01(pa)
    for c in range(ncol):
        if c == acol:
            continue
        if data[c]:
            e = out_col[slot_out, c]
            if not np.isnan(piece[c]) and (np.isnan(e) or (a1 == 0.0 and a2 > 0.0)):
                out_col[slot_out, c] = piece[c]
        else:
            out_col[slot_out, c] = merge_colour(a1, np.float64(out_col[slot_out, c]), a2, piece[c])
    out_col[slot_out, acol] = merge_alpha(a1, a2)


@inline
def _tidy_fill_pixel(p, offsets, z, zb, col, comb, bnd, nbnd, slots, out_offsets, out_z, out_zb,
                     out_col, filled, piece, data):
    K = offsets.shape[0]
    ncol = col.shape[1]
    acol = 3
    u = nbnd[p]
    if u == 0:
        return
    s2 = 2 * comb[p]
    s4 = 4 * comb[p]
    ob = out_offsets[p]
    # output depths first: slot 2j is the point b_j, slot 2j+1 the volume [b_j, b_j+1]
    for q in range(2 * u):
        k = slots[s4 + q]
        if k >= 0:
            j = q // 2
            out_z[ob + k] = bnd[s2 + j]
            out_zb[ob + k] = bnd[s2 + j] if q % 2 == 0 else bnd[s2 + j + 1]
    for kk in range(K):
        for i in range(offsets[kk, p], offsets[kk, p + 1]):
            zi = np.float64(z[i])
            zbi = np.float64(zb[i])
            j = _find(bnd, s2, u, zi)
            if zbi <= zi:
                slot = ob + slots[s4 + 2 * j]
                for c in range(ncol):
                    piece[c] = col[i, c]
                _put(slot, filled, acol, ncol, out_col, piece, np.float64(col[i, acol]), data)
                continue
            jb = _find(bnd, s2, u, zbi)
            a = _clamp01(np.float64(col[i, acol]))
            length = zbi - zi
            infinite = not (length < np.inf)
            given = False  # for an infinitely long sample: the front-most infinite piece takes it all
            for q in range(j, jb):
                slot = ob + slots[s4 + 2 * q + 1]
                if jb == j + 1:
                    # not split: the sample passes through unchanged
                    for c in range(ncol):
                        piece[c] = col[i, c]
                    _put(slot, filled, acol, ncol, out_col, piece, np.float64(col[i, acol]), data)
                    continue
                plen = bnd[s2 + q + 1] - bnd[s2 + q]
                if infinite:
                    if not (plen < np.inf) and not given:
                        x = 1.0
                        given = True
                    else:
                        x = 0.0
                else:
                    x = plen / length
                pa = 0.0
                for c in range(ncol):
                    if c != acol:
                        r = split_fraction(a, np.float64(col[i, c]), x)
                        pa = r[0]
                        # a data column is not scaled: each piece keeps the sample's value
                        piece[c] = col[i, c] if data[c] else r[1]
                _put(slot, filled, acol, ncol, out_col, piece, pa, data)


@parallel
def tidy_fill(offsets, z, zb, col, comb, width, bnd, nbnd, slots, out_offsets, out_z, out_zb, out_col,
              filled, piece_rows, data, row0, row1):
    """Pass 2 of tidying: split, merge and write the output samples of every pixel of rows
    ``row0 .. row1 - 1`` (in parallel).

    ``filled`` (M,) uint8 zeros marks output samples already written;
    ``piece_rows`` is a (height, C) float64 scratch row per image row; ``data`` (C,) uint8 marks
    the data columns, which are neither scaled by a split nor blended by a merge (:func:`_put`).
    """
    for row in prange(row0, row1):
        piece = piece_rows[row]
        for x in range(width):
            _tidy_fill_pixel(row * width + x, offsets, z, zb, col, comb, bnd, nbnd, slots, out_offsets,
                             out_z, out_zb, out_col, filled, piece, data)


@parallel
def cull_count(offsets, col, threshold, width, out_counts):
    """Samples kept per pixel when everything behind accumulated alpha >= threshold is dropped."""
    height = out_counts.size // width if width > 0 else 0
    for row in prange(height):
        for x in range(width):
            p = row * width + x
            acc = 0.0
            n = 0
            for i in range(offsets[p], offsets[p + 1]):
                n += 1
                acc += (1.0 - acc) * _clamp01(np.float64(col[i, 3]))
                if acc >= threshold:
                    break
            out_counts[p] = n


@parallel
def gather_samples(offsets, z, zb, col, out_offsets, width, out_z, out_zb, out_col):
    """Copy the first ``out_offsets[p+1] - out_offsets[p]`` samples of every pixel."""
    height = (out_offsets.size - 1) // width if width > 0 else 0
    ncol = col.shape[1]
    for row in prange(height):
        for x in range(width):
            p = row * width + x
            src = offsets[p]
            for k in range(out_offsets[p + 1] - out_offsets[p]):
                d = out_offsets[p] + k
                out_z[d] = z[src + k]
                out_zb[d] = zb[src + k]
                for c in range(ncol):
                    out_col[d, c] = col[src + k, c]


@inline
def _flatten_pixel(p, offsets, z, zb, col, z_rule, cull, out_col, out_z, acc):
    ncol = col.shape[1]
    for c in range(ncol):
        acc[c] = 0.0
    A = 0.0
    zf = np.inf
    zw = 0.0
    ww = 0.0
    zo = np.inf
    for i in range(offsets[p], offsets[p + 1]):
        t = 1.0 - A
        if t <= 0.0 or A >= cull:
            break
        a = np.float64(col[i, 3])
        empty = a == 0.0
        for c in range(ncol):
            if c != 3:
                v = np.float64(col[i, c])
                if v != 0.0:
                    empty = False
                acc[c] += t * v
        A += t * a
        if not empty and zf == np.inf:
            zf = np.float64(z[i])
        w = t * a
        if w > 0.0:
            zmid = np.float64(z[i]) if zb[i] <= z[i] else 0.5 * (np.float64(z[i]) + np.float64(zb[i]))
            zw += w * zmid
            ww += w
        if A >= 1.0 and zo == np.inf:
            zo = np.float64(z[i]) if (a >= 1.0 or zb[i] <= z[i]) else np.float64(zb[i])
    nonzero = A != 0.0
    for c in range(ncol):
        out_col[p, c] = acc[c] if c != 3 else A
        if acc[c] != 0.0:
            nonzero = True
    if not nonzero:
        out_z[p] = np.inf  # an empty pixel: its Z means nothing
    elif z_rule == Z_FRONT:
        out_z[p] = zf
    elif z_rule == Z_ALPHA_WEIGHTED:
        out_z[p] = zw / ww if ww > 0.0 else zf
    else:
        out_z[p] = zo


@parallel
def flatten_rows(offsets, z, zb, col, z_rule, cull, width, out_col, out_z, acc_rows, row0, row1):
    """Front-to-back ``over`` of every pixel's (tidy) samples, rows ``row0 .. row1 - 1`` in parallel.

    colour += (1 - A) c ;  A += (1 - A) a, in float64, stopping once A
    reaches ``cull`` (1.0 = composite everything).  Flattened Z by
    ``z_rule`` (see :mod:`rgbaz.ops.deep`).
    """
    for row in prange(row0, row1):
        acc = acc_rows[row]
        for x in range(width):
            _flatten_pixel(row * width + x, offsets, z, zb, col, z_rule, cull, out_col, out_z, acc)
