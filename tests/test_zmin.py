"""zmin: kernel against the naive reference, properties and hard depth values."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from naive_flat import naive_zmin, on_grid
from rgbaz.core.errors import InputError
from rgbaz.ops import composite as C
from test_over import general_kernel, hard_pair, mk, random_layer, rgba_channels, same_bytes, write_exr


@pytest.mark.parametrize("dtype", [np.float32, np.float16])
@pytest.mark.parametrize("n", [2, 3])
def test_zmin_matches_naive(dtype, n):
    rng = np.random.default_rng(10 + n)
    layers = [random_layer(rng, 6, 8, dtype, x0=k, y0=k) for k in range(n)]
    layers[0].z[1, 1] = np.nan
    layers[1].z[0, 0] = layers[0].z[0, 0] if n else 0  # a tie
    out = C.zmin(layers)
    grid, win = on_grid(layers)
    ref_rgba, ref_z = naive_zmin(grid)
    # zmin copies an input pixel: exact
    np.testing.assert_array_equal(out.rgba.astype(np.float64), ref_rgba)
    np.testing.assert_array_equal(out.z, ref_z.astype(np.float32))


@pytest.mark.parametrize("dtype", [np.float16, np.float32])
@pytest.mark.parametrize("seed", range(3))
def test_two_layer_kernel_equals_general_kernel_and_naive(dtype, seed):
    rng = np.random.default_rng(200 + seed)
    layers = hard_pair(rng, 11, 8 + seed, dtype)
    out = C.zmin(layers)
    rgba, z = general_kernel("zmin", layers)
    same_bytes(out.rgba, rgba)
    same_bytes(out.z, z)
    grid, _ = on_grid(layers)
    ref_rgba, ref_z = naive_zmin(grid)
    np.testing.assert_array_equal(out.rgba.astype(np.float64), ref_rgba)
    np.testing.assert_array_equal(out.z, ref_z.astype(np.float32))


def px(rgba, z):
    return mk([[rgba]], [[z]])


def test_rules():
    red, blue = (1.0, 0, 0, 1.0), (0, 0, 1.0, 1.0)
    assert C.zmin([px(red, 2.0), px(blue, 1.0)]).rgba[0, 0, 2] == 1.0        # nearer wins
    assert C.zmin([px(red, 1.0), px(blue, 1.0)]).rgba[0, 0, 0] == 1.0        # tie: earlier
    assert C.zmin([px(red, np.nan), px(blue, 1e10)]).rgba[0, 0, 2] == 1.0    # NaN never wins
    assert C.zmin([px(red, np.nan), px((0, 0, 0, 0), 1.0)]).rgba[0, 0, 0] == 1.0  # ... but beats empty
    assert C.zmin([px((0, 0, 0, 0), 0.5), px(blue, np.inf)]).rgba[0, 0, 2] == 1.0  # empty never wins
    out = C.zmin([px(red, 65504.0), px(blue, np.inf)])
    assert out.rgba[0, 0, 0] == 1.0 and out.z[0, 0] == 65504.0
    out = C.zmin([px((0, 0, 0, 0), 1.0), px((0, 0, 0, 0), 2.0)])
    assert np.all(out.rgba == 0) and out.z[0, 0] == np.inf
    glow = (0.2, 0.2, 0.0, 0.0)
    assert C.zmin([px(glow, 1.0), px(blue, 2.0)]).rgba[0, 0, 0] == np.float32(0.2)


def test_zero_is_inf(tmp_path):
    a = np.array([[[1.0, 0, 0, 1.0]]])
    b = np.array([[[0, 0, 1.0, 1.0]]])
    write_exr(tmp_path / "a.exr", rgba_channels(a, [[0.0]]))
    write_exr(tmp_path / "b.exr", rgba_channels(b, [[5.0]]))
    files = [str(tmp_path / "a.exr"), str(tmp_path / "b.exr")]
    assert C.zmin_files(files).rgba[0, 0, 0] == 1.0           # Z = 0 is at the eye
    out = C.zmin_files(files, read_options={"zero_is_inf": True})
    assert out.rgba[0, 0, 2] == 1.0 and out.z[0, 0] == 5.0     # Z = 0 means infinitely far


def test_needs_z():
    with pytest.raises(InputError):
        C.zmin([mk([[[1, 0, 0, 1]]]), px((1, 0, 0, 1), 1.0)])


depth = st.one_of(st.floats(1e-2, 1e6), st.just(np.inf), st.just(np.nan), st.just(65504.0), st.just(1e10))
cell = st.tuples(st.floats(0, 1), depth, st.booleans())


def layer_of(cells):
    rgba = np.array([[[a, a * 0.5, 0.25 * a, a] if keep else [0, 0, 0, 0] for a, _, keep in cells]])
    z = np.array([[d for _, d, _ in cells]])
    return mk(rgba, z)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(cell, cell, cell), min_size=1, max_size=4))
def test_commutative_and_associative(cols):
    a = layer_of([c[0] for c in cols])
    b = layer_of([c[1] for c in cols])
    c = layer_of([c[2] for c in cols])

    def tied(layers):
        """Columns where the nearest of ``layers`` is an exact tie (either tied input may be kept)."""
        out = []
        for j in range(a.z.shape[1]):
            keys = []
            for layer in layers:
                if np.any(layer.rgba[0, j] != 0):
                    zz = float(layer.z[0, j])
                    keys.append((1, 0.0) if np.isnan(zz) else (0, zz))
            out.append(bool(keys) and keys.count(min(keys)) > 1)
        return np.array([out])

    def same(x, y, layers):
        np.testing.assert_array_equal(x.z, y.z)
        tie = tied(layers)
        np.testing.assert_array_equal(x.rgba[~tie], y.rgba[~tie])

    same(C.zmin([a, b]), C.zmin([b, a]), (a, b))
    same(C.zmin([C.zmin([a, b]), c]), C.zmin([a, C.zmin([b, c])]), (a, b, c))
    same(C.zmin([a, b, c]), C.zmin([c, b, a]), (a, b, c))


@pytest.mark.parametrize("dtype", [np.float16, np.float32])
@pytest.mark.parametrize("n", [3, 5, 9])
def test_n_layers_equal_naive_and_pairwise_fold(dtype, n):
    """zmin of N sprites (one stacked kernel for every N) is the naive reference exactly, and the
    same bytes as folding zmin over the inputs two at a time (zmin is associative; ties keep the
    earlier input either way)."""
    from test_over import sprites

    rng = np.random.default_rng(500 + n)
    layers = sprites(rng, n, dtype)
    layers[1] = mk(layers[1].rgba, np.full(layers[1].rgba.shape[:2], np.nan), x0=layers[1].data_window.x0,
                   y0=layers[1].data_window.y0, dtype=dtype)  # NaN depths: behind every real one
    layers[2].z[0, :2] = layers[0].z[1, 1:3]  # ties across layers
    out = C.zmin(layers)
    grid, win = on_grid(layers)
    ref_rgba, ref_z = naive_zmin(grid)
    assert out.data_window == win
    np.testing.assert_array_equal(out.rgba.astype(np.float64), ref_rgba)
    np.testing.assert_array_equal(out.z, ref_z.astype(np.float32))
    fold = layers[0]
    for layer in layers[1:]:
        fold = C.zmin([fold, layer])
    assert fold.data_window == win
    same_bytes(out.rgba, fold.rgba)
    same_bytes(out.z, fold.z)
