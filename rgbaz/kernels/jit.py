"""JIT options for every kernel, in one place.

``cache=True`` keeps compiled kernels on disk between runs (start-up time
matters in a shell).  fastmath is restricted to flags that do not assume
the absence of NaN or inf: Z = +inf is ordinary data (empty pixels, sky),
so ``nnan``/``ninf`` are never set.  ``reassoc`` is left out so results do
not depend on how LLVM vectorises a loop.
"""
from __future__ import annotations

import numba

FASTMATH = {"nsz", "arcp", "contract"}

#: options for per-pixel (serial) functions called from the drivers
SERIAL = dict(nogil=True, cache=True, fastmath=FASTMATH)
#: options for row-parallel drivers (``prange`` over rows)
PARALLEL = dict(nogil=True, cache=True, fastmath=FASTMATH, parallel=True)

serial = numba.njit(**SERIAL)
parallel = numba.njit(**PARALLEL)

#: a serial function inlined into its callers at numba-IR level.  A cached jitted function called
#: from another stays a real (indirect) call: per pixel that passes every array struct (with tuples
#: of arrays it was 4x slower) and it stops LLVM vectorising the caller's loop.  Each inlined call
#: site adds compile time, so it is for small per-value and per-pixel functions.
inline = numba.njit(inline="always", **SERIAL)
