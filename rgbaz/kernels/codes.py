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


# --------------------------------------------------------------------------- cards (rgbaz.kernels.card)

MAX_EDGES = 5          # a quad clipped by the near plane has at most five edges
MAX_POLY = 16          # the pixel square clipped by five half-planes has at most nine vertices

# layout of one row of the card parameter table
P_H = 0                # 9: homography pixel -> texture (row-major)
P_D = 9                # 3: z = D0 s + D1 t + D2
P_NE = 12              # number of outline edges
P_E = 13               # 3 * MAX_EDGES: a, b, c of each edge (inside: a x + b y + c >= 0)
P_BOX = 28             # 4: x0, y0, x1, y1 (inclusive pixel box)
P_MUL = 32             # 4: multipliers of r, g, b, a (colour x opacity, opacity)
P_LEV = 36             # first row of the card's texture in the level table
P_NLEV = 37            # number of mip levels
P_ZNEAR = 38           # samples nearer than this camera depth are off the card
P_ZN = 40              # 3: camera depth as a ratio of affine functions, z = (ZN . (x, y, 1)) / q'
P_RECT = 43            # 4: s0, t0, s1, t1: the part of the texture the outline covers
NPARAM = 48

#: relative change of the homography's denominator across a pixel below which sample positions are
#: stepped affinely (their error is about its square: 1e-6 of the footprint)
AFFINE_BEND = 1e-3

MODE_FLAT = 0
MODE_COUNT = 1
MODE_DEEP = 2

# fragment record in the row scratch
F_Z = 0
F_R = 1
F_A = 4
F_CARD = 5
F_X = 6
NFRAG = 7
