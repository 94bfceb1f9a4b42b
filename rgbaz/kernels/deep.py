"""numba kernels for decoding deep EXR chunks (see :mod:`rgbaz.io.deep`).

All blocks of a part are inflated by zlib into one concatenated buffer;
these kernels then undo OpenEXR's byte predictor and interleave, turn the
running per-line sample counts into per-pixel counts, and scatter each
line's channel-by-channel samples into the flat sample arrays.  They run
in parallel over blocks / chunks; validation (negative counts, sizes)
is done by the numpy callers.
"""
from __future__ import annotations

import numpy as np
from numba import prange

from .jit import parallel, serial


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


@parallel
def unpredict_blocks(src, starts, lens, predicted, dst):
    """For every block ``k``: ``dst[block] = undo_predictor_interleave(src[block])``
    when ``predicted[k]``, else a copy."""
    for k in prange(starts.size):
        s, n = starts[k], lens[k]
        if predicted[k]:
            _unpredict_one(src, dst, s, n)
        else:
            for i in range(n):
                dst[s + i] = src[s + i]


@parallel
def table_counts(tables, table_starts, cx0, cy0, cw, ch, row_start, counts, row_totals):
    """Per-pixel counts from running per-row counts.

    ``tables`` is the int32 view of all decoded count tables; chunk ``k``
    covers ``cw[k] x ch[k]`` pixels at ``(cx0[k], cy0[k])`` of ``counts``
    (relative to the data window).  ``row_totals[row_start[k] + r]`` gets
    the running count at the end of row ``r``.  Negative counts are written
    as they are; the caller rejects them.
    """
    for k in prange(table_starts.size):
        p = table_starts[k]
        for r in range(ch[k]):
            prev = 0
            for c in range(cw[k]):
                cum = np.int64(tables[p])
                counts[cy0[k] + r, cx0[k] + c] = cum - prev
                prev = cum
                p += 1
            row_totals[row_start[k] + r] = prev


@parallel
def scatter_samples(data, data_starts, cx0, cy0, ch, row_start, row_totals, offsets, width,
                    sizes, group, column, out16, out32):
    """Copy each chunk's samples (per row, per channel) to their places in the flat layout.

    Channel ``c`` has ``sizes[c]`` bytes a sample; when ``group[c]`` is 2
    it goes to ``out16[:, column[c]]``, 4 to ``out32[:, column[c]]``,
    0 means it is skipped.
    """
    nch = sizes.size
    for k in prange(data_starts.size):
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
