"""comp: kernel against the naive reference, exactness for planes, symmetry, modes, hard cases."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from conftest import TOL
from naive_flat import halfplane_area, naive_comp2, naive_subsample, on_grid
from rgbaz.core.errors import UsageError
from rgbaz.core.model import Layer, Window
from rgbaz.ops import composite as C
from test_over import mk

H, W = 12, 14


def plane_layer(a, bx, by, colour, h=H, w=W, closest=True, alpha=1.0, dtype=np.float32, x0=0, y0=0):
    """An opaque plane with reciprocal depth w = a + bx x + by y at pixel centres (x, y in pixels)."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    xx += x0
    yy += y0
    wc = a + bx * xx + by * yy
    stored = wc + 0.5 * (abs(bx) + abs(by)) if closest else wc  # closest filter: the max w over the pixel
    rgba = np.zeros((h, w, 4))
    rgba[..., :3] = np.asarray(colour) * alpha
    rgba[..., 3] = alpha
    return mk(rgba, 1.0 / stored, x0, y0, dtype=dtype)


def exact_planes(pf, pb, cf, cb, h=H, w=W):
    """Box-filtered truth of two opaque planes of constant colour: the exact half-plane areas."""
    out = np.zeros((h, w, 4))
    for i in range(h):
        for j in range(w):
            g = [(pf[0] - pb[0]) + (pf[1] - pb[1]) * (j - 0.5 + dx) + (pf[2] - pb[2]) * (i - 0.5 + dy)
                 for dx, dy in ((0, 0), (1, 0), (1, 1), (0, 1))]
            beta = halfplane_area(g)
            out[i, j, :3] = beta * np.asarray(cf) + (1 - beta) * np.asarray(cb)
            out[i, j, 3] = 1.0
    return out


PF, PB = (0.5, 0.01, 0.002), (0.58, -0.003, 0.001)   # cross along a slanted line
RED, BLUE = (1.0, 0.2, 0.0), (0.0, 0.3, 1.0)


@pytest.mark.parametrize("z_filter", ["closest", "center"])
def test_exact_for_crossing_planes(z_filter):
    closest = z_filter == "closest"
    f = plane_layer(*PF, RED, closest=closest)
    b = plane_layer(*PB, BLUE, closest=closest)
    truth = exact_planes(PF, PB, RED, BLUE)
    out, cov = C.comp([f, b], z_filter=z_filter, with_coverage=True)
    assert cov.confused.sum() >= 8
    np.testing.assert_allclose(out.rgba, truth, atol=2e-5)
    zm = C.zmin([f, b])
    assert np.abs(zm.rgba - truth)[cov.confused].max() > 0.05  # zmin is visibly wrong there


def test_closest_filter_is_accounted_for():
    """Reading closest-filtered Z as centre depth moves the crossing: the error is measurable."""
    f = plane_layer(*PF, RED)
    b = plane_layer(0.58, -0.02, 0.001, BLUE)
    truth = exact_planes(PF, (0.58, -0.02, 0.001), RED, BLUE)
    good = np.abs(C.comp([f, b], z_filter="closest").rgba - truth).max()
    wrong = np.abs(C.comp([f, b], z_filter="center").rgba - truth).max()
    assert good < 1e-4 < 0.05 < wrong


def scene(rng, dtype=np.float32, noise=0.0):
    """Two layers: tilted planes with a depth step, holes, soft edges and noise: exercises every branch."""
    f = plane_layer(0.5, 0.02 * rng.standard_normal(), 0.02 * rng.standard_normal(), rng.random(3),
                    dtype=np.float64)
    b = plane_layer(0.5, 0.02 * rng.standard_normal(), 0.02 * rng.standard_normal(), rng.random(3),
                    dtype=np.float64)
    for layer in (f, b):
        layer.z[:] = layer.z * (1 + noise * rng.standard_normal(layer.z.shape))
        layer.z[:, W // 2 + rng.integers(-3, 3):] *= rng.choice([1.0, 1.5, 0.7])   # a silhouette in the layer
        hole = rng.random((H, W)) < 0.08
        layer.rgba[hole] = 0.0
        layer.z[hole] = np.inf
        soft = rng.random((H, W)) < 0.15
        layer.rgba[soft] *= rng.random((soft.sum(), 1))
    return [mk(layer.rgba, layer.z, dtype=dtype) for layer in (f, b)]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("z_filter", ["closest", "center"])
def test_analytic_matches_naive(seed, z_filter):
    rng = np.random.default_rng(seed)
    layers = scene(rng, noise=0.002 * seed)
    out, cov = C.comp(layers, method="analytic", z_filter=z_filter, with_coverage=True)
    grid, _ = on_grid(layers)
    ref, ref_z, ref_beta = naive_comp2(grid, closest=z_filter == "closest")
    np.testing.assert_allclose(out.rgba, ref, atol=TOL)
    np.testing.assert_array_equal(out.z, ref_z.astype(np.float32))
    np.testing.assert_allclose(cov.beta, ref_beta, atol=TOL)
    # auto does the same work where it matters and over elsewhere: the same bytes
    auto = C.comp(layers, method="auto", z_filter=z_filter)
    np.testing.assert_array_equal(auto.rgba, out.rgba)
    np.testing.assert_array_equal(auto.z, out.z)


def test_half_inputs():
    rng = np.random.default_rng(7)
    layers = scene(rng, dtype=np.float16)
    out = C.comp(layers, method="analytic")
    assert out.rgba.dtype == np.float16
    grid, _ = on_grid(layers)
    ref, _, _ = naive_comp2(grid)
    np.testing.assert_allclose(out.rgba.astype(np.float64), ref, atol=2e-3)


@pytest.mark.parametrize("n", [2, 3])
def test_subsample_matches_naive(n):
    rng = np.random.default_rng(20 + n)
    layers = scene(rng)
    if n == 3:
        layers.append(plane_layer(0.52, 0.004, -0.003, (0.5, 0.5, 0.5), alpha=0.6))
    out = C.comp(layers, method="subsample:3")
    grid, _ = on_grid(layers)
    np.testing.assert_allclose(out.rgba, naive_subsample(grid, 3), atol=TOL)


def test_subsample_converges_to_analytic():
    f, b = plane_layer(*PF, RED), plane_layer(*PB, BLUE)
    truth = exact_planes(PF, PB, RED, BLUE)
    errs = [np.abs(C.comp([f, b], method=f"subsample:{k}").rgba - truth).max() for k in (2, 8, 32)]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 0.02


def test_swap_inputs_swaps_beta():
    rng = np.random.default_rng(11)
    f, b = scene(rng)
    fb, cfb = C.comp([f, b], with_coverage=True)
    bf, cbf = C.comp([b, f], with_coverage=True)
    both = cfb.examined & cbf.examined
    np.testing.assert_allclose(cfb.beta[both], 1.0 - cbf.beta[both], atol=1e-6)
    np.testing.assert_allclose(fb.rgba, bf.rgba, atol=TOL)


def test_three_layers_auto_clusters():
    """Two crossing planes in front of a far backdrop: the pair uses the analytic kernel, then over."""
    f, b = plane_layer(*PF, RED), plane_layer(*PB, BLUE)
    back = plane_layer(0.1, 0.0, 0.0, (0.0, 1.0, 0.0))
    f.rgba[:, :3] *= 0.5
    f.rgba[:, :, 3] = 0.5  # translucent front plane lets the backdrop through
    pair = C.comp([f, b], method="analytic")
    want = C.over([pair, back]).rgba
    got, cov = C.comp([f, back, b], with_coverage=True)
    np.testing.assert_allclose(got.rgba, want, atol=TOL)
    assert cov.confused.any()


def test_disjoint_layers_use_over_and_say_so():
    near = plane_layer(1.0, 0.001, 0.0, RED, alpha=0.5)
    far = plane_layer(0.1, 0.0, 0.001, BLUE)
    msgs = []
    out = C.comp([far, near], log=msgs.append)
    assert any("disjoint" in m for m in msgs)
    np.testing.assert_array_equal(out.rgba, C.over([near, far]).rgba)


def test_hard_depth_values_never_make_nan():
    vals = [0.0, np.inf, np.nan, 1e10, 65504.0, 1e-2, 1e6, -1.0]
    rng = np.random.default_rng(2)
    for _ in range(3):
        zs = [rng.choice(vals, size=(H, W)) for _ in range(2)]
        layers = []
        for z in zs:
            rgba = np.zeros((H, W, 4))
            rgba[..., 3] = rng.choice([0.0, 1.0, 0.5, np.nextafter(1.0, 0)], size=(H, W))
            rgba[..., :3] = rgba[..., 3:4] * 0.5
            rgba[..., 0] += rng.choice([0.0, 0.2], size=(H, W))  # some glow
            layers.append(mk(rgba, z))
        for method in ("auto", "analytic", "subsample:2"):
            out, cov = C.comp(layers, method=method, with_coverage=True)
            assert np.all(np.isfinite(out.rgba)), method
            assert np.all((cov.beta >= 0) & (cov.beta <= 1))


def test_zero_depth_is_in_front_and_equal_depths_tie_to_first():
    a = mk(np.tile([1.0, 0, 0, 1.0], (3, 3, 1)), np.full((3, 3), 2.0))
    b = mk(np.tile([0, 0, 1.0, 1.0], (3, 3, 1)), np.full((3, 3), 2.0))
    np.testing.assert_array_equal(C.comp([a, b]).rgba, a.rgba)        # equal Z everywhere: a first
    np.testing.assert_array_equal(C.comp([b, a]).rgba, b.rgba)
    b.z[1, 1] = 0.0
    out = C.comp([a, b], method="analytic")
    np.testing.assert_array_equal(out.rgba[1, 1], b.rgba[1, 1])
    assert out.z[1, 1] == 0.0


@pytest.mark.parametrize("rel", [1e-6, 1e-4])
def test_near_coplanar_planes(rel):
    """Planes whose depths differ by ~rel (relative) and cross: float64 keeps the crossing."""
    pf = (0.5, 0.5 * rel / 6, 0.0)
    pb = (0.5 + 0.5 * rel * 4.3 / 3, -0.5 * rel / 6, 0.0)   # cross at x = 4.3, inside a pixel
    f, b = plane_layer(*pf, RED), plane_layer(*pb, BLUE)
    out = C.comp([f, b])
    truth = exact_planes(pf, pb, RED, BLUE)
    # float32 Z carries ~6e-8 relative: the crossing is found to a fraction of a pixel
    assert np.abs(out.rgba - truth).max() < (0.2 if rel == 1e-6 else 1e-3)
    assert np.abs(C.zmin([f, b]).rgba - truth).mean() > np.abs(out.rgba - truth).mean()


def test_wide_depth_range():
    """1e-2 .. 1e6 in one image: reciprocal depth keeps both ends exact."""
    for a, s in ((100.0, 1.0), (1e-6, 1e-7)):
        pf, pb = (a, s * 0.3, 0.0), (a * 1.5, -s * 0.3, 0.0)
        f, b = plane_layer(*pf, RED), plane_layer(*pb, BLUE)
        np.testing.assert_allclose(C.comp([f, b]).rgba, exact_planes(pf, pb, RED, BLUE), atol=1e-4)


def test_tiny_and_empty_windows_and_offsets():
    one = mk([[[0.5, 0, 0, 0.5]]], [[1.0]], x0=5, y0=5)
    other = mk([[[0, 0, 0.5, 0.5]]], [[2.0]], x0=6, y0=5)
    none = Layer(np.zeros((0, 0, 4), np.float32), np.zeros((0, 0), np.float32), Window(0, 0, -1, -1),
                 Window(0, 0, 15, 15))
    for method in ("auto", "analytic", "subsample:2"):
        out = C.comp([one, none, other], method=method)
        assert out.data_window == Window(5, 5, 6, 5)
        np.testing.assert_allclose(out.rgba[0], [[0.5, 0, 0, 0.5], [0, 0, 0.5, 0.5]])
        assert C.comp([none, none], method=method).rgba.shape == (0, 0, 4)


def test_method_parsing():
    assert C.parse_method("auto") == (0, 4)
    assert C.parse_method("analytic:6") == (1, 6)
    for bad in ("subsample:0", "fast", "subsample:x"):
        with pytest.raises(UsageError):
            C.parse_method(bad)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31), st.sampled_from(["auto", "analytic", "subsample:3"]))
def test_random_depth_fields(seed, method):
    rng = np.random.default_rng(seed)
    layers = []
    for _ in range(2):
        z = np.exp(rng.normal(1.0, 1.0, (6, 7)))
        rgba = np.zeros((6, 7, 4))
        rgba[..., 3] = rng.random((6, 7))
        rgba[..., :3] = rng.random((6, 7, 3)) * rgba[..., 3:4]
        layers.append(mk(rgba, z))
    out, cov = C.comp(layers, method=method, with_coverage=True)
    assert np.all(np.isfinite(out.rgba)) and np.all((cov.beta >= 0) & (cov.beta <= 1))
    assert np.all(out.rgba[..., 3] <= 1 + 1e-6)
    # the result lies between the two pure orders, channel by channel
    fb = C.over(layers).rgba
    bf = C.over(layers[::-1]).rgba
    lo, hi = np.minimum(fb, bf) - 1e-6, np.maximum(fb, bf) + 1e-6
    if method != "subsample:3":
        assert np.all((out.rgba >= lo) & (out.rgba <= hi))


def general_comp(layers, method, z_filter):
    """comp through the N-layer kernel comp_rows whatever the layers (no disjoint shortcut): the
    reference for the two-layer kernels, which must give the same bytes."""
    from rgbaz.kernels.coverage import comp_rows, reciprocal_depth_rows

    mode, k = C.parse_method(method)
    grid = C._grid(layers)
    h, w = grid.window.shape
    n = len(layers)
    ws = []
    for px, z in zip(grid.rgbas, grid.zs, strict=True):
        wl = np.empty(z.shape, np.float32)
        reciprocal_depth_rows(px, z, C._lut(), wl, np.empty((z.shape[0], 2)))
        ws.append(wl)
    rgba, view = grid.out_rgba()
    z = np.empty((h, w), np.float32)
    beta = np.zeros((h, w), np.float32)
    flags = np.zeros((h, w), np.uint8)
    comp_rows(grid.rgbas, grid.zs, tuple(ws), grid.offs, C._lut(), z_filter == "closest", mode, k, view, z,
              True, beta, flags, np.zeros((h, n), np.int64), np.zeros((h, n)), np.zeros((h, n)),
              np.zeros((h, n)), np.zeros((h, n), np.int64), np.zeros((h, n, 3)), np.zeros((h, 4)), 0, h)
    return rgba, z, beta, flags


@pytest.mark.slow
@pytest.mark.parametrize("dtype", [np.float16, np.float32])
@pytest.mark.parametrize("method", ["auto", "analytic"])
@pytest.mark.parametrize("z_filter", ["closest", "center"])
def test_two_layer_kernels_equal_general_kernel(dtype, method, z_filter):
    """Same window: the streaming two-layer comp (over in depth order + candidate list + analytic
    kernel on the candidates) gives comp_rows' bytes, coverage included, on hard inputs."""
    from test_over import hard_pair, same_bytes

    for seed in range(3):
        rng = np.random.default_rng(300 + seed)
        layers = scene(rng, dtype=np.float64, noise=0.01 * seed)
        extra = hard_pair(rng, H, W, np.float64)
        for layer, e in zip(layers, extra, strict=True):  # sprinkle special values over the crossing planes
            m = rng.random((H, W)) < 0.15
            layer.rgba[m] = e.rgba[m]
            layer.z[m] = e.z[m]
        with np.errstate(over="ignore"):
            layers = [mk(layer.rgba, layer.z, dtype=dtype) for layer in layers]
        out, cov = C.comp(layers, method=method, z_filter=z_filter, with_coverage=True)
        rgba, z, beta, flags = general_comp(layers, method, z_filter)
        same_bytes(out.rgba, rgba)
        same_bytes(out.z, z)
        same_bytes(cov.beta, beta)
        np.testing.assert_array_equal(cov.examined, (flags & 1) != 0)
        np.testing.assert_array_equal(cov.confused, (flags & 2) != 0)
        assert cov.examined.any() and not cov.examined.all()
        plain = C.comp(layers, method=method, z_filter=z_filter)
        same_bytes(plain.rgba, rgba)


def test_two_layer_comp_thread_count_does_not_change_bytes():
    import numba

    from test_over import same_bytes

    layers = [plane_layer(*PF, RED, h=70, w=37, dtype=np.float16), plane_layer(*PB, BLUE, h=70, w=37,
                                                                                dtype=np.float16)]
    try:
        numba.set_num_threads(1)
        one = C.comp(layers)
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    many = C.comp(layers)
    same_bytes(one.rgba, many.rgba)
    same_bytes(one.z, many.z)


def crossing_plane(rng, h, w, dtype=np.float64):
    """A translucent tilted plane near w = 0.5 with holes: N of them overlap in depth everywhere."""
    layer = plane_layer(0.5 + 0.01 * rng.standard_normal(), 0.02 * rng.standard_normal(),
                    0.02 * rng.standard_normal(), rng.random(3), h=h, w=w, alpha=0.3 + 0.6 * rng.random(),
                    dtype=dtype)
    hole = rng.random((h, w)) < 0.1
    layer.rgba[hole] = 0.0
    layer.z[hole] = np.inf
    return layer


@pytest.mark.parametrize("n", [3, 5, 9])
def test_n_layers_match_naive_padding_and_thread_count(n):
    """N overlapping sprites through the stacked N-layer kernel (one compiled signature for every
    N): subsample matches the naive N-layer reference; every method gives the same bytes with the
    layers padded to the union window and on one thread."""
    import numba
    from rgbaz.ops.align import pad_layer
    from test_over import same_bytes, sprites

    rng = np.random.default_rng(600 + n)
    layers = sprites(rng, n, np.float32, make=crossing_plane)
    layers[1] = mk(layers[1].rgba, 2.0 + rng.random(layers[1].rgba.shape[:2]), x0=layers[1].data_window.x0,
                   y0=layers[1].data_window.y0)  # comp needs Z everywhere
    out = C.comp(layers, method="subsample:3")
    grid, win = on_grid(layers)
    assert out.data_window == win
    np.testing.assert_allclose(out.rgba, naive_subsample(grid, 3), atol=TOL)
    for dtype in (np.float32, np.float16):
        typed = [mk(layer.rgba, layer.z, x0=layer.data_window.x0, y0=layer.data_window.y0, dtype=dtype)
                 for layer in layers]
        padded = [pad_layer(layer, win) for layer in typed]
        for method in ("auto", "analytic", "subsample:3"):
            got, cov = C.comp(typed, method=method, with_coverage=True)
            want, want_cov = C.comp(padded, method=method, with_coverage=True)
            assert cov.examined.any()
            for a, b in ((got.rgba, want.rgba), (got.z, want.z), (cov.beta, want_cov.beta),
                         (cov.examined, want_cov.examined), (cov.confused, want_cov.confused)):
                same_bytes(a, b)
            try:
                numba.set_num_threads(1)
                one = C.comp(typed, method=method)
            finally:
                numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
            same_bytes(got.rgba, one.rgba)
            same_bytes(got.z, one.z)
