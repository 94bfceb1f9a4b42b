"""Flat compositing kernels: N-ary ``over`` and ``zmin`` (seed A.6, A.7; Porter & Duff 1984; Duff 1985).

Layout every driver shares (the public wrappers in :mod:`rgbaz.ops.composite`
build it):

* ``rgbas`` a tuple of N ``(h_k, w_k, 4)`` colour arrays, all of one type:
  ``uint16`` (the bits of half floats, decoded through ``lut`` =
  :data:`rgbaz.kernels.half.HALF_TO_FLOAT`) or ``float32``;
* ``zs`` a tuple of N ``(h_k, w_k)`` float32 depth arrays (``(1, 1)``
  placeholders where ``has_z[k]`` is 0);
* ``offs`` ``(N, 2)`` int64: row and column of layer k's data window inside
  the output window (sprites need no padded copy; outside its window a layer
  is empty);
* ``out_rgba`` ``(H, W, 4)`` of the same type as the inputs, ``out_z``
  ``(H, W)`` float32.

Pixels are independent and every pixel is computed by the same sequence of
float64 operations, so the output bytes do not depend on the thread count.
Where the result is one input pixel unchanged (everything else empty or
hidden) its bits are copied, which is exact and skips the half encoding.
"""
from __future__ import annotations

import numba
import numpy as np
from numba import prange, types
from numba.extending import overload

from .half import half_bits
from .jit import SERIAL, parallel, serial

#: per-pixel functions that take the tuples of layer arrays: inlined into their driver at numba-IR
#: level, because a real call per pixel copies every array struct of the tuples (4x slower)
pixel_kernel = numba.njit(inline="always", **SERIAL)


# --------------------------------------------------------------------------- half <-> float64

#: the half encoder (bit arithmetic, vectorisable; see :func:`rgbaz.kernels.half.half_bits`)
half_from_f64 = half_bits


def load(a, lut):
    """float64 value of one stored colour value: ``lut[a]`` for half bits, ``a`` for float32."""
    raise NotImplementedError  # replaced by the overload inside jitted code


@overload(load, jit_options=dict(cache=True))
def _load_impl(a, lut):
    if isinstance(a, types.Integer):
        def impl(a, lut):
            return np.float64(lut[a])
    else:
        def impl(a, lut):
            return np.float64(a)
    return impl


def store(out, i, j, c, v):
    """Write float64 ``v`` into ``out[i, j, c]``: half bits for uint16 arrays, float32 otherwise."""
    raise NotImplementedError


@overload(store, jit_options=dict(cache=True))
def _store_impl(out, i, j, c, v):
    if isinstance(out.dtype, types.Integer):
        def impl(out, i, j, c, v):
            out[i, j, c] = half_from_f64(v)
    else:
        def impl(out, i, j, c, v):
            out[i, j, c] = np.float32(v)
    return impl


# --------------------------------------------------------------------------- pixel helpers

@serial
def local_index(shape0, shape1, offs, k, i, j):
    """Row and column of output pixel (i, j) inside layer k, or (-1, -1) outside its data window."""
    r = i - offs[k, 0]
    c = j - offs[k, 1]
    if r < 0 or c < 0 or r >= shape0 or c >= shape1:
        return -1, -1
    return r, c


def raw_is_zero(v):
    raise NotImplementedError


@overload(raw_is_zero, jit_options=dict(cache=True))
def _raw_is_zero_impl(v):
    if isinstance(v, types.Integer):
        def impl(v):
            return (v & 0x7FFF) == 0
    else:
        def impl(v):
            return v == 0.0
    return impl


def raw_empty4(v0, v1, v2, v3):
    """True when four raw stored values (half bits or float32) are all +-0."""
    raise NotImplementedError


@overload(raw_empty4, jit_options=dict(cache=True))
def _raw_empty4_impl(v0, v1, v2, v3):
    if isinstance(v0, types.Integer):
        def impl(v0, v1, v2, v3):
            return ((v0 | v1 | v2 | v3) & 0x7FFF) == 0
    else:
        def impl(v0, v1, v2, v3):
            return v0 == 0.0 and v1 == 0.0 and v2 == 0.0 and v3 == 0.0
    return impl


@serial
def pixel_empty(px, r, c):
    """True when the stored pixel is empty: alpha 0 and rgb 0 (Z is then ignored)."""
    return (raw_is_zero(px[r, c, 3]) and raw_is_zero(px[r, c, 0]) and raw_is_zero(px[r, c, 1])
            and raw_is_zero(px[r, c, 2]))


@serial
def copy_pixel(src, r, c, out, i, j):
    for ch in range(4):
        out[i, j, ch] = src[r, c, ch]


@serial
def clear_pixel(out, i, j):
    for ch in range(4):
        out[i, j, ch] = 0


# --------------------------------------------------------------------------- over

@pixel_kernel
def over_pixel(rgbas, zs, has_z, offs, lut, out_rgba, out_z, with_z, i, j):
    """Front-to-back ``over`` of every layer at output pixel (i, j).

    rgb = sum_k T_k rgb_k, a = sum_k T_k a_k with T_0 = 1, T_k+1 = T_k (1 - a_k)
    (seed A.6 applied left to right: A over (B over C) = (A over B) over C).
    Empty pixels are skipped and nothing behind an exactly opaque pixel
    (T = 0) is read, so a NaN hidden behind it cannot reach the output.
    Z is the depth of the front-most non-empty pixel with a Z that is not
    NaN (NaN if every non-empty pixel has a NaN Z, +inf if there is none).
    """
    n = len(rgbas)
    r0 = 0.0
    g0 = 0.0
    b0 = 0.0
    a0 = 0.0
    trans = 1.0
    single = -1  # the one contributing layer, -2 when several contribute
    sr = 0
    sc = 0
    zval = np.inf
    zstate = 0  # 0 no non-empty pixel yet, 1 only NaN depths so far, 2 found
    for k in range(n):
        px = rgbas[k]
        r, c = local_index(px.shape[0], px.shape[1], offs, k, i, j)
        if r < 0:
            continue
        v0 = px[r, c, 0]
        v1 = px[r, c, 1]
        v2 = px[r, c, 2]
        v3 = px[r, c, 3]
        if raw_empty4(v0, v1, v2, v3):
            continue
        if with_z and zstate < 2 and has_z[k]:
            zk = zs[k][r, c]
            if zk == zk:
                zval = zk
                zstate = 2
            elif zstate == 0:
                zval = zk
                zstate = 1
        a = load(v3, lut)
        r0 += trans * load(v0, lut)
        g0 += trans * load(v1, lut)
        b0 += trans * load(v2, lut)
        a0 += trans * a
        if single == -1:
            single = k
            sr = r
            sc = c
        else:
            single = -2
        trans = trans * (1.0 - a)
        if trans == 0.0:
            break
    if single == -1:
        clear_pixel(out_rgba, i, j)
    elif single >= 0:
        copy_pixel(rgbas[single], sr, sc, out_rgba, i, j)
    else:
        store(out_rgba, i, j, 0, r0)
        store(out_rgba, i, j, 1, g0)
        store(out_rgba, i, j, 2, b0)
        store(out_rgba, i, j, 3, a0)
    if with_z:
        out_z[i, j] = zval


@parallel
def over_rows(rgbas, zs, has_z, offs, lut, out_rgba, out_z, with_z):
    """Row-parallel driver of :func:`over_pixel` over the whole output window."""
    h, w = out_rgba.shape[0], out_rgba.shape[1]
    for i in prange(h):
        for j in range(w):
            over_pixel(rgbas, zs, has_z, offs, lut, out_rgba, out_z, with_z, i, j)


# --------------------------------------------------------------------------- zmin

@pixel_kernel
def zmin_pixel(rgbas, zs, offs, out_rgba, out_z, i, j):
    """rgbaz of the nearest non-empty input at (i, j) (seed A.7).

    Order: a real Z (smaller first) < NaN Z < empty; ties go to the earlier
    input.  Total and deterministic, hence commutative and associative up to
    which of two exactly tied inputs is kept.
    """
    n = len(rgbas)
    best = -1
    best_rank = 3
    best_z = np.inf
    br = 0
    bc = 0
    for k in range(n):
        px = rgbas[k]
        r, c = local_index(px.shape[0], px.shape[1], offs, k, i, j)
        if r < 0:
            continue
        z = zs[k][r, c]
        # cheap depth test first; emptiness is checked only for a would-be winner
        if z == z:
            if best_rank == 0 and not (z < best_z):
                continue
            rank = 0
        else:
            if best_rank <= 1:
                continue
            rank = 1
        if pixel_empty(px, r, c):
            continue
        best = k
        best_rank = rank
        best_z = z
        br = r
        bc = c
    if best < 0:
        clear_pixel(out_rgba, i, j)
        out_z[i, j] = np.inf
    else:
        copy_pixel(rgbas[best], br, bc, out_rgba, i, j)
        out_z[i, j] = zs[best][br, bc]


@parallel
def zmin_rows(rgbas, zs, offs, out_rgba, out_z):
    """Row-parallel driver of :func:`zmin_pixel`."""
    h, w = out_rgba.shape[0], out_rgba.shape[1]
    for i in prange(h):
        for j in range(w):
            zmin_pixel(rgbas, zs, offs, out_rgba, out_z, i, j)


@parallel
def encode_half_rows(src, out):
    """``out`` (uint16) = half bits of float64/float32 ``src``; used by tests and wrappers."""
    for i in prange(src.shape[0]):
        for j in range(src.shape[1]):
            out[i, j] = half_from_f64(src[i, j])
