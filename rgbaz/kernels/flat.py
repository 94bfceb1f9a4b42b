"""Flat compositing kernels: N-ary ``over`` and ``zmin`` (Porter & Duff 1984; Duff 1985).

Layout every driver shares (the public wrappers in :mod:`rgbaz.ops.composite`
build it):

* ``rgbas`` the N layers' colour stacked in one ``(N, h, w, 4)`` array:
  ``uint16`` (the bits of half floats, decoded through ``lut`` =
  :data:`rgbaz.kernels.half.HALF_TO_FLOAT`) or ``float32``.  Layer k is
  ``rgbas[k]``, its pixels at ``[:h_k, :w_k]`` and 0 (empty) beyond, which
  reads exactly like "outside the layer's data window".  One array type for
  every N: numba compiles each driver once, not once per layer count (a
  tuple of N arrays is a new type for every N: 10 s to minutes of compile);
* ``zs`` ``(N, h, w)`` float32 depths (+inf where a layer has no Z or no
  pixel; ``(N, 1, 1)`` when no layer has Z and ``with_z`` is false);
* ``offs`` ``(N, 2)`` int64: row and column of layer k's data window inside
  the output window (sprites need no copy padded to the output window;
  outside its window a layer is empty);
* ``out_rgba`` ``(H, W, 4)`` of the same type as the inputs, ``out_z``
  ``(H, W)`` float32.

Pixels are independent and every pixel is computed by the same sequence of
float64 operations, so the output bytes do not depend on the thread count.
Where the result is one input pixel unchanged (everything else empty or
hidden) its bits are copied, which is exact and skips the half encoding.
"""
from __future__ import annotations

import numpy as np
from numba import prange, types
from numba.extending import overload

from .half import half_bits, half_to_f64
from .jit import inline, parallel, serial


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
    """Write float64 ``v`` into ``out[i, j, c]``: half bits for uint16 arrays, as it is for float64, float32
    otherwise."""
    raise NotImplementedError


@overload(store, jit_options=dict(cache=True))
def _store_impl(out, i, j, c, v):
    if isinstance(out.dtype, types.Integer):
        def impl(out, i, j, c, v):
            out[i, j, c] = half_from_f64(v)
    elif out.dtype == types.float64:  # comp's per-layer weights (rgbaz.ops.carry): not rounded
        def impl(out, i, j, c, v):
            out[i, j, c] = v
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

@inline
def over_pixel(rgbas, zs, has_z, offs, lut, out_rgba, out_z, with_z, i, j):
    """Front-to-back ``over`` of every layer at output pixel (i, j).

    rgb = sum_k T_k rgb_k, a = sum_k T_k a_k with T_0 = 1, T_k+1 = T_k (1 - a_k)
    (Porter-Duff over applied left to right: A over (B over C) = (A over B) over C).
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
def over_rows(rgbas, zs, has_z, offs, lut, out_rgba, out_z, with_z, row0, row1):
    """Row-parallel driver of :func:`over_pixel` over output rows ``row0 .. row1 - 1``."""
    w = out_rgba.shape[1]
    for i in prange(row0, row1):
        for j in range(w):
            over_pixel(rgbas, zs, has_z, offs, lut, out_rgba, out_z, with_z, i, j)


# --------------------------------------------------------------------------- zmin

@inline
def zmin_pixel(rgbas, zs, offs, out_rgba, out_z, i, j):
    """rgbaz of the nearest non-empty input at (i, j) (Duff's zmin).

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
def zmin_rows(rgbas, zs, offs, out_rgba, out_z, row0, row1):
    """Row-parallel driver of :func:`zmin_pixel` over output rows ``row0 .. row1 - 1``."""
    w = out_rgba.shape[1]
    for i in prange(row0, row1):
        for j in range(w):
            zmin_pixel(rgbas, zs, offs, out_rgba, out_z, i, j)


@parallel
def encode_half_rows(src, out):
    """``out`` (uint16) = half bits of float64/float32 ``src`` (the encoder the kernels use, over an
    array: tests check it against numpy)."""
    for i in prange(src.shape[0]):
        for j in range(src.shape[1]):
            out[i, j] = half_from_f64(src[i, j])


# --------------------------------------------------------------------------- two layers on one grid
#
# The common case (two layers with the same data window) has kernels of its own: no stacked copy,
# no window tests, one pass over contiguous rows, and every pixel computed by the same branch-free
# sequence (all candidate results are formed and one is selected) so that LLVM vectorises the
# row loop.  Half pixels travel as one uint64 (four channels: R in the low 16 bits, A in the top).
# They give the same bytes as the general kernels above (tests/test_over.py, test_zmin.py).

#: every bit of a packed half RGBA pixel but the four sign bits: zero <=> the pixel is empty
_HALF4_NONSIGN = np.uint64(0x7FFF7FFF7FFF7FFF)
_HALF_ONE = np.uint64(0x3C00)
_M16 = np.uint64(0xFFFF)
_S16 = np.uint64(16)
_S32 = np.uint64(32)
_S48 = np.uint64(48)


@inline
def half4_empty(v):
    """True when the packed half pixel ``v`` is empty (every channel +-0)."""
    return (v & _HALF4_NONSIGN) == np.uint64(0)


@inline
def over2_z(f_in, b_in, zf, zb):
    """Z of ``over`` for two layers: the front-most contributing Z that is not NaN, else a NaN one, else inf.

    ``f_in``/``b_in`` say which layers contribute (non-empty; b not behind an opaque f).
    """
    z = np.float32(np.inf)
    z = zb if b_in else z
    z = zf if f_in else z
    z = zb if (b_in and zb == zb) else z
    z = zf if (f_in and zf == zf) else z
    return z


@inline
def half4_over(fv, bv):
    """``f over b`` of two packed half pixels, in float64, rounded to half once per channel."""
    t = 1.0 - half_to_f64(fv >> _S48)
    v = np.uint64(0)
    for c in range(4):  # one call site per helper: numba-IR inlining is slow to compile
        sh = np.uint64(16 * c)
        x = half_to_f64((fv >> sh) & _M16) + t * half_to_f64((bv >> sh) & _M16)
        v |= np.uint64(half_bits(x)) << sh
    return v


@inline
def half4_over_select(fv, bv):
    """(pixel, f contributes, b contributes) of ``f over b`` with the copy rules of :func:`over_pixel`:
    one contributing layer is copied bit for bit, none gives 0."""
    fe = half4_empty(fv)
    be = half4_empty(bv)
    f_opaque = (fv >> _S48) == _HALF_ONE
    v = half4_over(fv, bv)
    v = fv if (be or f_opaque) else v
    v = bv if fe else v
    v = np.uint64(0) if (fe and be) else v
    return v, not fe, (not be) and (fe or not f_opaque)


@parallel
def over2_half_rows(f, fz, b, bz, out, out_z, with_z):
    """``f over b`` for two packed-half layers on the output grid (``(H, W)`` uint64, Z ``(H, W)``)."""
    h, w = out.shape
    for i in prange(h):
        fr = f[i]
        br = b[i]
        orow = out[i]
        if with_z:
            fzr = fz[i]
            bzr = bz[i]
            ozr = out_z[i]
            for j in range(w):
                v, f_in, b_in = half4_over_select(fr[j], br[j])
                orow[j] = v
                ozr[j] = over2_z(f_in, b_in, fzr[j], bzr[j])
        else:
            for j in range(w):
                v, _, _ = half4_over_select(fr[j], br[j])
                orow[j] = v


@inline
def f32x4_empty(p, j):
    return (p[j, 0] == 0.0) & (p[j, 1] == 0.0) & (p[j, 2] == 0.0) & (p[j, 3] == 0.0)


@parallel
def over2_float_rows(f, fz, b, bz, out, out_z, with_z):
    """``f over b`` for two float32 layers on the output grid (``(H, W, 4)``, Z ``(H, W)``)."""
    h, w = out.shape[0], out.shape[1]
    for i in prange(h):
        fr = f[i]
        br = b[i]
        orow = out[i]
        for j in range(w):
            fe = f32x4_empty(fr, j)
            be = f32x4_empty(br, j)
            fa = np.float64(fr[j, 3])
            f_opaque = fa == 1.0
            t = 1.0 - fa
            copy_f = be or f_opaque
            for ch in range(4):
                v = np.float32(np.float64(fr[j, ch]) + t * np.float64(br[j, ch]))
                v = fr[j, ch] if copy_f else v
                v = br[j, ch] if fe else v
                v = np.float32(0.0) if (fe and be) else v
                orow[j, ch] = v
            if with_z:
                out_z[i, j] = over2_z(not fe, (not be) and (fe or not f_opaque), fz[i, j], bz[i, j])


@inline
def zmin2_b_wins(f_empty, b_empty, zf, zb):
    """True when b is the zmin winner over f (see :func:`zmin_pixel`: real Z < NaN Z < empty, ties to f)."""
    b_real = zb == zb
    return (not b_empty) and ((b_real and (f_empty or not (zf == zf) or zb < zf))
                              or (f_empty and not b_real))


@parallel
def zmin2_half_rows(f, fz, b, bz, out, out_z):
    """zmin of two packed-half layers on the output grid."""
    h, w = out.shape
    for i in prange(h):
        fr = f[i]
        br = b[i]
        fzr = fz[i]
        bzr = bz[i]
        orow = out[i]
        ozr = out_z[i]
        for j in range(w):
            fv = fr[j]
            bv = br[j]
            zf = fzr[j]
            zb = bzr[j]
            fe = half4_empty(fv)
            be = half4_empty(bv)
            b_wins = zmin2_b_wins(fe, be, zf, zb)
            none = fe and be
            v = bv if b_wins else fv
            orow[j] = np.uint64(0) if none else v
            z = zb if b_wins else zf
            ozr[j] = np.float32(np.inf) if none else z


@parallel
def zmin2_float_rows(f, fz, b, bz, out, out_z):
    """zmin of two float32 layers on the output grid."""
    h, w = out.shape[0], out.shape[1]
    for i in prange(h):
        fr = f[i]
        br = b[i]
        fzr = fz[i]
        bzr = bz[i]
        orow = out[i]
        ozr = out_z[i]
        for j in range(w):
            zf = fzr[j]
            zb = bzr[j]
            fe = f32x4_empty(fr, j)
            be = f32x4_empty(br, j)
            b_wins = zmin2_b_wins(fe, be, zf, zb)
            none = fe and be
            for ch in range(4):
                v = br[j, ch] if b_wins else fr[j, ch]
                orow[j, ch] = np.float32(0.0) if none else v
            z = zb if b_wins else zf
            ozr[j] = np.float32(np.inf) if none else z
