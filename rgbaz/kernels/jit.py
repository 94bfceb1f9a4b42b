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

#: options for per-pixel (serial) functions, inlined into drivers
SERIAL = dict(nogil=True, cache=True, fastmath=FASTMATH)
#: options for row-parallel drivers (``prange`` over rows)
PARALLEL = dict(nogil=True, cache=True, fastmath=FASTMATH, parallel=True)

serial = numba.njit(**SERIAL)
parallel = numba.njit(**PARALLEL)


def set_threads(n: int | None) -> None:
    """Use ``n`` numba threads (None/0 = all available)."""
    if n:
        numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
