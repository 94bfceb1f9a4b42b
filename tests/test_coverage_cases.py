"""Duff's beta: all 16 corner cases by hand, against exact half-plane areas, and its invariants."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from naive_flat import halfplane_area, naive_beta
from rgbaz.kernels.coverage import corner_beta

# corners (TL, TR, BR, BL); g >= 0: f in front.  Hand-computed beta for each of the 16 sign cases.
# +1/-1 values put every crossing at the middle of its edge; 3/-1 puts it a quarter from the 3.
CASES = [
    # mask (bits TL=1 TR=2 BR=4 BL=8), g, beta
    (0, (-1, -1, -1, -1), 0.0),                 # whole b
    (15, (1, 1, 1, 1), 1.0),                    # whole f
    (1, (1, -1, -1, -1), 0.125),                # f corner TL: s = t = 1/2 -> st/2
    (2, (-1, 1, -1, -1), 0.125),
    (4, (-1, -1, 1, -1), 0.125),
    (8, (-1, -1, -1, 1), 0.125),
    (14, (-1, 1, 1, 1), 0.875),                 # b corner TL: 1 - st/2
    (13, (1, -1, 1, 1), 0.875),
    (11, (1, 1, -1, 1), 0.875),
    (7, (1, 1, 1, -1), 0.875),
    (3, (1, 1, -1, -1), 0.5),                   # split, top half f: (s + t)/2
    (6, (-1, 1, 1, -1), 0.5),
    (12, (-1, -1, 1, 1), 0.5),
    (9, (1, -1, -1, 1), 0.5),
    (5, (1, -1, 1, -1), 0.5),                   # saddle: X = Y = 1/2 -> 1/4 + 1/4
    (10, (-1, 1, -1, 1), 0.5),
]
# asymmetric crossings: s and t differ
ASYM = [
    ((3, -1, -1, -1), 0.75 * 0.75 / 2),         # TL corner, crossings 3/4 along both edges
    ((-3, 1, 1, 1), 1 - 0.75 * 0.75 / 2),       # b corner TL
    ((3, 1, -1, -1), (0.75 + 0.5) / 2),         # split: left edge 3/4, right edge 1/2
    ((1, -3, 1, -1), 2 * 0.375 * 0.625),       # saddle: X = (1/4 + 1/2)/2, Y = (1/2 + 3/4)/2
    ((3, -1, 1, -1), None),                      # saddle computed by the naive rule
]


@pytest.mark.parametrize("mask,g,beta", CASES)
def test_sixteen_cases(mask, g, beta):
    b, m = corner_beta(*map(float, g))
    assert m == mask
    assert b == pytest.approx(beta, abs=1e-12)
    assert naive_beta(g) == pytest.approx(beta, abs=1e-12)


def test_all_sixteen_masks_covered():
    assert sorted(c[0] for c in CASES) == list(range(16))


@pytest.mark.parametrize("g,beta", ASYM)
def test_asymmetric_crossings(g, beta):
    b, _ = corner_beta(*map(float, g))
    want = naive_beta(g) if beta is None else beta
    assert b == pytest.approx(want, abs=1e-12)


def affine(a, bx, by):
    return tuple(a + bx * x + by * y for x, y in ((0, 0), (1, 0), (1, 1), (0, 1)))


finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(finite, finite, finite)
def test_exact_for_affine_differences(a, bx, by):
    """For planes g is affine: no saddle, and corner/split formulas give the exact area."""
    g = affine(a, bx, by)
    b, m = corner_beta(*g)
    assert m not in (5, 10)
    assert b == pytest.approx(halfplane_area(g), abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(finite, finite, finite, finite)
def test_kernel_equals_naive_and_stays_in_range(g0, g1, g2, g3):
    g = (g0, g1, g2, g3)
    b, _ = corner_beta(*g)
    assert 0.0 <= b <= 1.0
    assert b == pytest.approx(naive_beta(g), abs=1e-12)
    if all(v != 0 for v in g):  # swapping f and b negates g: beta -> 1 - beta
        assert corner_beta(*(-v for v in g))[0] == pytest.approx(1.0 - b, abs=1e-12)


@pytest.mark.parametrize("g", [(0.0, 0.0, 0.0, 0.0), (1e300, -1e300, 1e300, -1e300), (5e-324, -5e-324, 0, 0),
                               (1e-300, -1e300, -1e300, -1e300)])
def test_no_nan_from_extremes(g):
    b, _ = corner_beta(*g)
    assert not math.isnan(b) and 0.0 <= b <= 1.0
