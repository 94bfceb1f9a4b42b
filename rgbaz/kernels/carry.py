"""Kernels for the channels beyond the beauty (:mod:`rgbaz.ops.carry`, docs/channels.md).

The common case, two inputs that both have the channel on the output window
(``(H, W)`` C-contiguous arrays, float32 or uint32 alike), in one pass per
channel: each output value is read from the two inputs' values at the same
pixel and written once, where the numpy form of the same rule makes several
passes and temporaries.  The other cases (one input lacks the channel, the
windows differ, three or more inputs) stay in numpy in :mod:`rgbaz.ops.carry`.

* :func:`over2_colour_rows`: ``a + (1 - alpha_a) b`` in float32, as the
  numpy form computes it (the transmittance in float32, then the product);
* :func:`over2_data_rows`: ``a`` where its alpha is non-zero, else ``b``
  where its alpha is non-zero, else ``fill`` (the front-most contributing
  input; ``b`` is never behind an opaque ``a`` there, as ``a``'s alpha is 0);
* :func:`nearest2_rows`: the index of the input that wins the pixel by
  ``zmin``'s order (computed once per view);
* :func:`pick2_rows`: ``a`` where ``idx`` is 0, ``b`` where it is 1, else
  ``fill`` (``zmin``'s winner, and ``comp``'s data channels);
* :func:`weighted2_rows`: ``w_a a + w_b b`` in float64 with the per-pixel
  weights of ``comp`` (a term whose weight is 0 is not read, as the comp
  kernel does not read a layer hidden behind an opaque one), rounded once to
  float32, or to half through float32 when the comp would have been half.

Pixels are independent and each is computed by the same operations, so the
bytes do not depend on the thread count.
"""
from __future__ import annotations

import numpy as np
from numba import prange

from .half import half_bits, half_to_f64
from .jit import inline, parallel


@inline
def over2_colour(a, b, alpha_a):
    t = np.float32(1.0) - alpha_a
    return a + t * b


@parallel
def over2_colour_rows(a, alpha_a, b, out):
    """``out = a + (1 - alpha_a) b`` (float32) per pixel: a colour-like channel of ``a over b``."""
    h, w = out.shape
    for i in prange(h):
        ar = a[i]
        br = b[i]
        al = alpha_a[i]
        orow = out[i]
        for j in range(w):
            orow[j] = over2_colour(ar[j], br[j], al[j])


@parallel
def over2_data_rows(a, alpha_a, b, alpha_b, fill, out):
    """A data channel of ``a over b``: ``a`` where ``alpha_a != 0``, else ``b`` where ``alpha_b != 0``,
    else ``fill[0]`` (float32 or uint32 values copied as they are)."""
    h, w = out.shape
    f = fill[0]
    for i in prange(h):
        ar = a[i]
        br = b[i]
        aa = alpha_a[i]
        ab = alpha_b[i]
        orow = out[i]
        for j in range(w):
            v = f
            v = br[j] if ab[j] != 0.0 else v
            v = ar[j] if aa[j] != 0.0 else v
            orow[j] = v


@parallel
def pick2_rows(idx, a, b, fill, out):
    """``out`` = ``a`` where ``idx`` is 0, ``b`` where it is 1, else ``fill[0]`` (the winner's value)."""
    h, w = out.shape
    f = fill[0]
    for i in prange(h):
        ir = idx[i]
        ar = a[i]
        br = b[i]
        orow = out[i]
        for j in range(w):
            k = ir[j]
            v = f
            v = ar[j] if k == 0 else v
            v = br[j] if k == 1 else v
            orow[j] = v


@inline
def nearest_key(ne, z):
    """zmin's order as one float32 key (smaller wins): a real depth itself, +inf just below the
    largest float, NaN the largest float, an empty pixel +inf (never wins)."""
    k = z
    k = np.float32(3.4028232635611926e38) if z == np.inf else k  # nextafter(max, 0)
    k = np.float32(3.4028234663852886e38) if z != z else k  # float32 max
    return k if ne else np.float32(np.inf)


@parallel
def nearest2_rows(ne_a, z_a, ne_b, z_b, idx):
    """``idx`` (int8) = the nearest non-empty of two inputs: 0 for a, 1 for b (ties go to a), -1 where
    both are empty (``ne_*``: 1 where the input is non-empty; ``rgbaz.ops.carry.nearest_input``)."""
    h, w = idx.shape
    for i in prange(h):
        nar = ne_a[i]
        nbr = ne_b[i]
        zar = z_a[i]
        zbr = z_b[i]
        orow = idx[i]
        for j in range(w):
            ka = nearest_key(nar[j] != 0, zar[j])
            kb = nearest_key(nbr[j] != 0, zbr[j])
            k = np.int8(1) if kb < ka else np.int8(0)
            orow[j] = np.int8(-1) if (nar[j] == 0 and nbr[j] == 0) else k


@inline
def weighted2(wa, a, wb, b):
    # selects rather than branches, so that the row loop vectorises
    ta = wa * np.float64(a)
    tb = wb * np.float64(b)
    v = 0.0 + (0.0 if wa == 0.0 else ta)
    return v + (0.0 if wb == 0.0 else tb)


@parallel
def weighted2_rows(wa, a, wb, b, half, out):
    """``out = w_a a + w_b b`` (float64 weights and sum) rounded once: to float32, or with ``half`` to
    half (the float32 of the half bits, decoded by arithmetic: a table look-up would not vectorise)."""
    h, w = out.shape
    for i in prange(h):
        war = wa[i]
        ar = a[i]
        wbr = wb[i]
        br = b[i]
        orow = out[i]
        if half:
            for j in range(w):
                orow[j] = np.float32(half_to_f64(half_bits(weighted2(war[j], ar[j], wbr[j], br[j]))))
        else:
            for j in range(w):
                orow[j] = np.float32(weighted2(war[j], ar[j], wbr[j], br[j]))
