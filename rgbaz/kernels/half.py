"""IEEE half floats inside numba kernels.

numba has no float16 on the CPU, so half images travel into kernels as
``uint16`` views.  Decoding is a 65536-entry float32 table (exact and a
single load); encoding rounds to nearest, ties to even, arithmetically
from the float64 value, which is exact for every float32 input.
"""
from __future__ import annotations

import math

import numpy as np

from .jit import serial

#: float32 value of every half bit pattern
HALF_TO_FLOAT = np.arange(65536, dtype=np.uint32).astype(np.uint16).view(np.float16).astype(np.float32)


@serial
def half_bits(v):
    """The half bit pattern nearest to ``v`` (round half to even; overflow to inf; NaN kept).

    >>> int(half_bits(1.0)), int(half_bits(-2.0)), int(half_bits(65520.0))
    (15360, 49152, 31744)
    """
    if v != v:
        return np.uint16(0x7E00)
    sign = 0
    if v < 0.0 or (v == 0.0 and math.copysign(1.0, v) < 0.0):
        sign = 0x8000
        v = -v
    if v == math.inf:
        return np.uint16(sign | 0x7C00)
    if v == 0.0:
        return np.uint16(sign)
    m, e = math.frexp(v)  # v = m * 2**e, 0.5 <= m < 1
    # half normal range: 2**-14 <= v < 65520 (rounds to inf at >= 65520)
    if e >= -13:  # v >= 2**-14: normal
        # mantissa with 11 significant bits: v = q * 2**(e-11), q in [1024, 2048)
        q = np.rint(m * 2048.0)
        if q >= 2048.0:
            q = 1024.0
            e += 1
        hexp = e - 1 + 15
        if hexp >= 31:
            return np.uint16(sign | 0x7C00)
        return np.uint16(sign | (hexp << 10) | (int(q) - 1024))
    # subnormal: v = q * 2**-24
    q = np.rint(v * 16777216.0)
    return np.uint16(sign | int(q))


@serial
def half_value(bits, lut):
    return lut[bits]
