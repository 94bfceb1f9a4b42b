"""IEEE half floats inside numba kernels.

numba has no float16 on the CPU, so half images travel into kernels as
``uint16`` views (or, four channels at a time, as ``uint64`` views of a
whole RGBA pixel).  Two ways to decode:

* :data:`HALF_TO_FLOAT`, a 65536-entry float32 table: exact and one load,
  the simplest choice in scalar code;
* :func:`half_to_f64`, the CPU's half conversion (x86 F16C) or, without
  it, bit arithmetic: no memory access, the same values, and LLVM
  vectorises it (a table lookup is a gather), so the streaming kernels
  use it.

Encoding (:func:`half_bits`) rounds the float64 value to nearest, ties to
even, directly (no double rounding through float32), by bit arithmetic on
its IEEE pattern; written without branches so that it vectorises too.
"""
from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .codes import HALF_TO_FLOAT  # noqa: F401  (re-exported: the kernels' table)
from .jit import inline


# --------------------------------------------------------------------------- bit casts (no memory)

@intrinsic
def f64_bits(typingctx, v):
    """The IEEE bits of a float64 as uint64 (an LLVM bitcast)."""
    if not isinstance(v, types.Float) or v.bitwidth != 64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return types.uint64(types.float64), codegen


@intrinsic
def bits_f64(typingctx, v):
    """The float64 with IEEE bits ``v`` (uint64)."""
    if not isinstance(v, types.Integer) or v.bitwidth != 64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.uint64), codegen


@intrinsic
def f32_bits(typingctx, v):
    """The IEEE bits of a float32 as int32 (an LLVM bitcast)."""
    if not isinstance(v, types.Float) or v.bitwidth != 32:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(32))
    return types.int32(types.float32), codegen


@intrinsic
def bits_f32(typingctx, v):
    """The float32 with IEEE bits ``v`` (the low 32 bits of an integer: numba widens uint32 sums)."""
    if not isinstance(v, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        x = args[0]
        if v.bitwidth > 32:
            x = builder.trunc(x, ir.IntType(32))
        elif v.bitwidth < 32:
            x = builder.zext(x, ir.IntType(32))
        return builder.bitcast(x, ir.FloatType())
    return types.float32(v), codegen


# --------------------------------------------------------------------------- encode

_F64_INF = np.uint64(0x7FF0000000000000)
_HALF_OVERFLOW = np.uint64((1023 + 16) << 52)   # |v| >= 65536: inf (or NaN)
_HALF_NORMAL = np.uint64((1023 - 14) << 52)     # |v| >= 2**-14: half normal
_SUBNORMAL_MAGIC = np.uint64(((1023 - 15) + (52 - 10) + 1) << 52)  # 2**28: ulp = 2**-24
_REBIAS = np.uint64((1023 - 15) << 52)
_ROUND = np.uint64((1 << 41) - 1)
_SIGN = np.uint64(1 << 63)


@inline
def half_bits(v):
    """The half bit pattern nearest to float64 ``v`` (round half to even; overflow to inf; NaN -> quiet NaN).

    F. Giesen's float_to_half_fast3_rtne widened to float64: the three
    ranges (inf/NaN, subnormal, normal) are all computed and one is
    selected, so a loop of encodings vectorises.  Bit-identical to
    ``numpy.float16(v)`` (tests/test_over.py checks every half and every
    midpoint), about 10x faster than a frexp route.

    >>> int(half_bits(1.0)), int(half_bits(-2.0)), int(half_bits(65520.0)), int(half_bits(2.0 ** -24))
    (15360, 49152, 31744, 1)
    """
    u = f64_bits(np.float64(v))
    sign = (u >> np.uint64(48)) & np.uint64(0x8000)
    u = u & ~_SIGN
    special = np.uint64(0x7E00) if u > _F64_INF else np.uint64(0x7C00)
    # adding 2**28 rounds to a multiple of 2**-24 (the half subnormal step), ties to even
    subnormal = f64_bits(bits_f64(u) + bits_f64(_SUBNORMAL_MAGIC)) - _SUBNORMAL_MAGIC
    # re-bias the exponent and round the 42 dropped mantissa bits to nearest even;
    # a carry out of the mantissa correctly bumps the exponent (65520 -> inf)
    odd = (u >> np.uint64(42)) & np.uint64(1)
    normal = (u - _REBIAS + _ROUND + odd) >> np.uint64(42)
    o = normal
    o = subnormal if u < _HALF_NORMAL else o
    o = special if u >= _HALF_OVERFLOW else o
    return np.uint16(o | sign)


# --------------------------------------------------------------------------- decode

_F32_MAGIC = np.float32(2.0 ** -14)  # the value of the float32 pattern used for half subnormals


@inline
def half_to_f64_arith(h):
    """float64 value of half bits ``h`` (any unsigned integer type; only the low 16 bits are used).

    The exponent is re-biased into a float32 pattern; inf/NaN get the
    float32 all-ones exponent and subnormals are renormalised by one
    subtraction (F. Giesen's half_to_float).  Exact: equal to
    ``HALF_TO_FLOAT[h]`` for every pattern.

    >>> half_to_f64_arith(15360), half_to_f64_arith(1), half_to_f64_arith(0xFC00)
    (1.0, 5.960464477539063e-08, -inf)
    """
    hh = np.uint32(h) & np.uint32(0xFFFF)
    u = (hh & np.uint32(0x7FFF)) << np.uint32(13)
    e = u & np.uint32(0x0F800000)
    u = u + np.uint32((127 - 15) << 23)
    special = bits_f32(u + np.uint32((128 - 16) << 23))
    subnormal = bits_f32(u + np.uint32(1 << 23)) - _F32_MAGIC
    r = bits_f32(u)
    r = special if e == np.uint32(0x0F800000) else r
    r = subnormal if e == np.uint32(0) else r
    v = np.float64(r)
    return -v if (hh & np.uint32(0x8000)) != np.uint32(0) else v


@intrinsic
def _fpext_half(typingctx, v):
    """LLVM ``fpext half -> double`` of the low 16 bits of ``v`` (vcvtph2ps with F16C)."""
    if not isinstance(v, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        x = args[0]
        if v.bitwidth > 16:
            x = builder.trunc(x, ir.IntType(16))
        elif v.bitwidth < 16:
            x = builder.zext(x, ir.IntType(16))
        return builder.fpext(builder.bitcast(x, ir.HalfType()), ir.DoubleType())
    return types.float64(v), codegen


@inline
def half_to_f64_f16c(h):
    """float64 value of half bits ``h`` by the CPU's half conversion (x86 F16C); only where it exists."""
    return _fpext_half(h)


def target_has_f16c() -> bool:
    """True when numba compiles for a CPU with the F16C half conversions (without them LLVM would
    call a runtime helper the JIT does not provide)."""
    import llvmlite.binding as llvm
    from numba.core import config

    if config.CPU_NAME and config.CPU_NAME != "host":
        features = config.CPU_FEATURES or ""
    else:
        features = llvm.get_host_cpu_features().flatten()
    return "+f16c" in features.split(",")


#: float64 value of half bits (any unsigned integer type, low 16 bits): the hardware conversion where
#: the CPU has it (about 1.6x faster ``over``), else :func:`half_to_f64_arith`; both are exact
half_to_f64 = half_to_f64_f16c if target_has_f16c() else half_to_f64_arith
