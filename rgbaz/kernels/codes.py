"""Constants shared by the kernels and their Python wrappers, importable without numba.

(The wrappers of :mod:`rgbaz.ops` need them on the ahead-of-time path of
:mod:`rgbaz.kernels.aot`, which must not load numba.)
"""
from __future__ import annotations

import numpy as np

#: float32 value of every half bit pattern
HALF_TO_FLOAT = np.arange(65536, dtype=np.uint32).astype(np.uint16).view(np.float16).astype(np.float32)

#: comp methods (kernel ``mode``)
MODE_AUTO = 0
MODE_ANALYTIC = 1
MODE_SUBSAMPLE = 2

#: comp's per-pixel debug flags
FLAG_EXAMINED = 1  # a cluster of two or more layers: coverage was computed
FLAG_CONFUSED = 2  # the layers' order changes inside the pixel

#: deep flatten Z rules (kernel ``z_rule``)
Z_FRONT = 0
Z_ALPHA_WEIGHTED = 1
Z_OPAQUE = 2

#: the two-layer comp visits rows (phase 2) and chunks of rows (phase 1) in this many interleaved sets,
#: so that each thread's share of the iterations spans the whole image (load balance)
ROW_INTERLEAVE = 16


def interleaved_iterations(n: int) -> int:
    """How many loop iterations visit ``n`` rows (or chunks) in :data:`ROW_INTERLEAVE` interleaved sets."""
    return ROW_INTERLEAVE * -(-n // ROW_INTERLEAVE)
