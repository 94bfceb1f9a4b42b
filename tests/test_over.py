"""over: kernel against the naive reference, properties, hard cases, mattes and offsets."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from conftest import TOL
from naive_flat import naive_over, on_grid
from rgbaz.core.errors import UsageError
from rgbaz.core.model import Layer, Window
from rgbaz.ops import composite as C

HALF_TOL = 2e-3  # half output: one rounding of values up to ~2


def mk(rgba, z=None, x0=0, y0=0, display=None, dtype=np.float32):
    rgba = np.asarray(rgba, dtype)
    h, w = rgba.shape[:2]
    win = Window(x0, y0, x0 + w - 1, y0 + h - 1)
    z = None if z is None else np.asarray(z, np.float32)
    return Layer(rgba, z, win, display or Window(0, 0, 15, 15))


def random_layer(rng, h, w, dtype=np.float32, x0=0, y0=0, opaque_share=0.2, empty_share=0.2):
    a = rng.random((h, w))
    a[rng.random((h, w)) < opaque_share] = 1.0
    rgba = np.empty((h, w, 4))
    rgba[..., :3] = rng.random((h, w, 3)) * a[..., None]
    rgba[..., 3] = a
    rgba[rng.random((h, w)) < empty_share] = 0.0
    z = rng.random((h, w)) * 10 + 0.1
    return mk(rgba, z, x0, y0, dtype=dtype)


def check_against_naive(layers, tol):
    out = C.over(layers)
    grid, win = on_grid(layers)
    ref_rgba, ref_z = naive_over(grid)
    assert out.data_window == win
    np.testing.assert_allclose(out.rgba.astype(np.float64), ref_rgba, rtol=tol, atol=tol)
    if out.z is not None:
        np.testing.assert_array_equal(out.z, ref_z.astype(np.float32))  # NaN == NaN here
    return out


@pytest.mark.parametrize("dtype,tol", [(np.float32, TOL), (np.float16, HALF_TOL)])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_over_matches_naive(dtype, tol, n):
    rng = np.random.default_rng(n)
    layers = [random_layer(rng, 7, 9, dtype, x0=k, y0=-k) for k in range(n)]  # sprite-like offsets
    check_against_naive(layers, tol)


def test_half_encoding_matches_numpy():
    from rgbaz.kernels.flat import encode_half_rows

    h = np.arange(65536, dtype=np.uint16).view(np.float16).astype(np.float64)
    fin = np.sort(h[np.isfinite(h)])
    mids = (fin[1:] + fin[:-1]) / 2
    vals = np.concatenate([h, mids, np.nextafter(mids, np.inf), np.nextafter(mids, -np.inf),
                           [np.inf, -np.inf, 65519.99, 65520.0, 1e300, 5e-324, -0.0, 2.0 ** -25]])
    out = np.empty((1, vals.size), np.uint16)
    encode_half_rows(vals[None], out)
    with np.errstate(over="ignore"):
        ref = vals.astype(np.float16)
    nan = np.isnan(vals)
    np.testing.assert_array_equal(out[0][~nan], ref.view(np.uint16)[~nan])
    assert np.all(np.isnan(out[0][nan].view(np.float16)))


def test_half_decoding_matches_table_and_encoder_round_trips():
    """Both half decoders (bit arithmetic; F16C where the CPU has it) equal HALF_TO_FLOAT for all 65536
    patterns; half_bits inverts them."""
    import numba

    from rgbaz.kernels import half as H

    HALF_TO_FLOAT, half_bits = H.HALF_TO_FLOAT, H.half_bits
    decoders = [H.half_to_f64_arith] + ([H.half_to_f64_f16c] if H.target_has_f16c() else [])
    def round_trip(decode):
        @numba.njit
        def decode_encode(bits, values, back):
            for i in range(bits.size):
                values[i] = decode(bits[i])
                back[i] = half_bits(values[i])
        return decode_encode

    for decode in decoders:
        decode_encode = round_trip(decode)
        bits = np.arange(65536, dtype=np.uint64)
        values = np.empty(bits.size)
        back = np.empty(bits.size, np.uint16)
        decode_encode(bits, values, back)
        check_decoded(HALF_TO_FLOAT, half_bits, bits, values, back)


def check_decoded(HALF_TO_FLOAT, half_bits, bits, values, back):
    with np.errstate(invalid="ignore"):  # signalling NaN patterns
        table = HALF_TO_FLOAT.astype(np.float64)
    nan = np.isnan(values)
    np.testing.assert_array_equal(nan, np.isnan(table))
    np.testing.assert_array_equal(values[~nan].view(np.uint64), table[~nan].view(np.uint64))  # -0.0 too
    np.testing.assert_array_equal(back[~nan], bits[~nan].astype(np.uint16))
    assert np.all(np.isnan(back[nan].view(np.float16)))
    assert int(half_bits(65519.99)) == 0x7BFF and int(half_bits(-1e300)) == 0xFC00


def test_glow_survives():
    glow = mk([[[0.3, 0.2, 0.1, 0.0]]], [[1.0]])
    back = mk([[[0.1, 0.1, 0.1, 1.0]]], [[2.0]])
    out = C.over([glow, back])
    np.testing.assert_allclose(out.rgba[0, 0], [0.4, 0.3, 0.2, 1.0], atol=TOL)
    assert out.z[0, 0] == 1.0  # glow is not empty: its Z is the front-most


def test_nothing_behind_opaque_is_read():
    front = mk([[[0.5, 0.5, 0.5, 1.0]]], [[1.0]])
    bad = mk([[[np.nan, np.inf, 1.0, 1.0]]], [[2.0]])
    out = C.over([front, bad])
    assert np.all(np.isfinite(out.rgba))
    np.testing.assert_array_equal(out.rgba[0, 0], [0.5, 0.5, 0.5, 1.0])


def test_alpha_one_minus_ulp_lets_a_little_through():
    a = np.nextafter(np.float32(1), np.float32(0))
    front = mk([[[0.0, 0.0, 0.0, a]]])
    back = mk([[[1.0, 1.0, 1.0, 1.0]]])
    out = C.over([front, back])
    assert 0 < out.rgba[0, 0, 0] < 1e-6 and out.rgba[0, 0, 3] == 1.0


def test_nan_colour_only_from_input():
    rng = np.random.default_rng(3)
    layers = [random_layer(rng, 6, 6), random_layer(rng, 6, 6)]
    out = C.over(layers)
    assert np.all(np.isfinite(out.rgba))
    layers[1].rgba[2, 2] = [np.nan, 0, 0, 0.5]
    layers[0].rgba[2, 2] = [0, 0, 0, 0.5]
    out = C.over(layers)
    assert np.isnan(out.rgba[2, 2, 0]) and np.isfinite(out.rgba[2, 2, 1:]).all()


def test_z_front_most_non_empty_and_nan_skipped():
    e = mk([[[0, 0, 0, 0]]], [[0.5]])
    nanz = mk([[[0.1, 0, 0, 0.1]]], [[np.nan]])
    b = mk([[[0.2, 0, 0, 0.5]]], [[3.0]])
    assert C.over([e, nanz, b]).z[0, 0] == 3.0
    assert C.over([e]).z[0, 0] == np.inf
    assert np.isnan(C.over([e, nanz]).z[0, 0])


def test_no_z_no_z_channel():
    out = C.over([mk([[[0.5, 0, 0, 0.5]]]), mk([[[0, 0, 0.5, 0.5]]])])
    assert out.z is None


def test_one_by_one_and_empty_windows():
    one = mk([[[0.25, 0.5, 0.75, 1.0]]], [[2.0]], x0=3, y0=4)
    none = Layer(np.zeros((0, 0, 4), np.float32), np.zeros((0, 0), np.float32), Window(0, 0, -1, -1),
                 Window(0, 0, 15, 15))
    out = C.over([none, one])
    assert out.data_window == Window(3, 4, 3, 4)
    np.testing.assert_array_equal(out.rgba[0, 0], [0.25, 0.5, 0.75, 1.0])
    out = C.over([none, none])
    assert out.data_window.is_empty and out.rgba.shape == (0, 0, 4)


def test_mismatched_display_windows_warn_and_keep_first():
    msgs = []
    a = mk([[[0.5, 0, 0, 0.5]]], display=Window(0, 0, 9, 9))
    b = mk([[[0, 0, 0.5, 0.5]]], display=Window(0, 0, 19, 19))
    out = C.over([a, b], warn=msgs.append)
    assert out.display_window == Window(0, 0, 9, 9) and msgs and "display" in msgs[0]


def test_thread_count_does_not_change_bytes():
    import numba

    rng = np.random.default_rng(5)
    layers = [random_layer(rng, 64, 33, np.float16), random_layer(rng, 64, 33, np.float16, 2, 3)]
    numba.set_num_threads(1)
    one = C.over(layers).rgba.view(np.uint16).copy()
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    many = C.over(layers).rgba.view(np.uint16)
    np.testing.assert_array_equal(one, many)


def hard_pair(rng, h, w, dtype, with_z=True):
    """Two layers on one window with every special case: empty, -0, opaque, 1 - ulp, glow, NaN/inf colour,
    NaN/inf/0/huge Z (the two-layer kernels' inputs)."""
    layers = []
    for _ in range(2):
        layer = random_layer(rng, h, w, dtype=np.float64)
        rgba, z = layer.rgba, layer.z
        rgba[rng.random((h, w)) < 0.05] = -0.0
        rgba[rng.random((h, w)) < 0.05, 3] = np.nextafter(1.0, 0)
        rgba[rng.random((h, w)) < 0.05, 3] = 0.0  # glow
        bad = rng.random((h, w)) < 0.03
        rgba[bad, rng.integers(0, 3)] = rng.choice([np.nan, np.inf, -np.inf, 70000.0, 1e-6], bad.sum())
        odd = rng.random((h, w)) < 0.1
        z[odd] = rng.choice([np.nan, np.inf, 0.0, 1e10, 65504.0, -1.0], odd.sum())
        z[rng.random((h, w)) < 0.05] = z[0, 0]  # ties
        with np.errstate(over="ignore"):  # 70000 is inf in half
            layers.append(mk(rgba, z if with_z else None, dtype=dtype))
    return layers


def general_kernel(op, layers):
    """``op`` ("over" or "zmin") through the N-layer kernel, whatever the layers (the reference for
    the two-layer kernels: the same bytes)."""
    from rgbaz.kernels import flat

    grid = C._grid(layers)
    rgba, view = grid.out_rgba()
    z = np.empty(grid.window.shape, np.float32)
    if op == "over":
        with_z = bool(grid.has_z.any())
        flat.over_rows(grid.rgbas, grid.zs, grid.has_z, grid.offs, C._lut(), view, z, with_z, 0, view.shape[0])
        return rgba, (z if with_z else None)
    flat.zmin_rows(grid.rgbas, grid.zs, grid.offs, view, z, 0, view.shape[0])
    return rgba, z


def same_bytes(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    np.testing.assert_array_equal(a.view(np.uint8), b.view(np.uint8))


@pytest.mark.parametrize("dtype", [np.float16, np.float32])
@pytest.mark.parametrize("with_z", [True, False])
@pytest.mark.parametrize("seed", range(3))
def test_two_layer_kernel_equals_general_kernel_and_naive(dtype, with_z, seed):
    rng = np.random.default_rng(100 + seed)
    layers = hard_pair(rng, 9 + seed, 13, dtype, with_z)
    with np.errstate(invalid="ignore", over="ignore"):
        out = C.over(layers)
        ref_rgba, ref_z = general_kernel("over", layers)
        same_bytes(out.rgba, ref_rgba)
        if with_z:
            same_bytes(out.z, ref_z)
        else:
            assert out.z is None
        grid, _ = on_grid(layers)
        naive_rgba, naive_z = naive_over(grid)
        tol = HALF_TOL if dtype == np.float16 else TOL
        np.testing.assert_allclose(out.rgba.astype(np.float64), naive_rgba, rtol=tol, atol=tol)
        if with_z:
            np.testing.assert_array_equal(out.z, naive_z.astype(np.float32))


def test_two_layers_one_without_z_use_the_general_kernel():
    rng = np.random.default_rng(8)
    a, b = hard_pair(rng, 5, 6, np.float16)
    b = mk(b.rgba, None, dtype=np.float16)
    out = C.over([a, b])
    rgba, z = general_kernel("over", [a, b])
    same_bytes(out.rgba, rgba)
    same_bytes(out.z, z)


def test_two_layer_thread_count_does_not_change_bytes():
    import numba

    rng = np.random.default_rng(9)
    layers = hard_pair(rng, 67, 35, np.float16)
    try:
        numba.set_num_threads(1)
        one = C.over(layers), C.zmin(layers)
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    many = C.over(layers), C.zmin(layers)
    for x, y in zip(one, many, strict=True):
        same_bytes(x.rgba, y.rgba)
        same_bytes(x.z, y.z)


def test_mixed_precision_is_float():
    a = mk([[[0.5, 0, 0, 0.5]]], dtype=np.float16)
    b = mk([[[0, 0, 0.5, 0.5]]], dtype=np.float32)
    out = C.over([a, b])
    assert out.rgba.dtype == np.float32 and out.channel_types["R"] == "float"
    assert C.over([a, a]).rgba.dtype == np.float16


# --------------------------------------------------------------------------- properties

pixel = st.tuples(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1), st.floats(0, 1)).map(
    lambda t: (t[0] * t[3], t[1] * t[3], t[2] * t[3], t[3]))


def one(px):
    return mk([[px]], [[1.0]])


@settings(max_examples=60, deadline=None)
@given(pixel, pixel, pixel)
def test_over_properties(a, b, c):
    A, B, Cc = one(a), one(b), one(c)
    opaque = one((a[0], a[1], a[2], 1.0))
    np.testing.assert_array_equal(C.over([opaque, B]).rgba, opaque.rgba)
    transparent = one((0.0, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(C.over([transparent, B]).rgba, B.rgba, atol=0)
    left = C.over([C.over([A, B]), Cc]).rgba
    right = C.over([A, C.over([B, Cc])]).rgba
    flat = C.over([A, B, Cc]).rgba
    np.testing.assert_allclose(left, flat, atol=TOL)
    np.testing.assert_allclose(right, flat, atol=TOL)
    assert np.all(flat[..., 3] <= 1.0 + TOL)


# --------------------------------------------------------------------------- mattes and offsets

def write_exr(path, channels, x0=0, y0=0, display=(0, 0, 15, 15)):
    import OpenEXR

    h, w = next(iter(channels.values())).shape
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
           "dataWindow": (np.array([x0, y0], np.int32), np.array([x0 + w - 1, y0 + h - 1], np.int32)),
           "displayWindow": (np.array(display[:2], np.int32), np.array(display[2:], np.int32))}
    OpenEXR.File(hdr, {k: np.ascontiguousarray(v) for k, v in channels.items()}).write(str(path))


def rgba_channels(rgba, z=None, dtype=np.float16):
    ch = {c: rgba[..., k].astype(dtype) for k, c in enumerate("RGBA")}
    if z is not None:
        ch["Z"] = np.asarray(z, np.float32)
    return ch


def test_matte_and_offset_attach_to_inputs(tmp_path):
    fg = np.zeros((2, 3, 4))
    fg[...] = [0.5, 0.5, 0.5, 1.0]
    bg = np.zeros((4, 4, 4))
    bg[...] = [0.0, 0.0, 1.0, 1.0]
    write_exr(tmp_path / "fg.exr", rgba_channels(fg))
    write_exr(tmp_path / "bg.exr", rgba_channels(bg))
    key = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 1.0]], np.float32)
    write_exr(tmp_path / "key.exr", {"R": key.astype(np.float16)})
    out = C.over_files([str(tmp_path / "fg.exr"), str(tmp_path / "bg.exr")],
                       mattes=[f"0={tmp_path / 'key.exr'}"], offsets=["1,1"])
    assert out.data_window == Window(0, 0, 3, 3)
    # fg (matted) now covers x 1..3, y 1..2
    np.testing.assert_allclose(out.rgba[1, 1], [0.5, 0.5, 0.5, 1.0])      # key 1
    np.testing.assert_allclose(out.rgba[1, 2], [0.0, 0.0, 1.0, 1.0])      # key 0: bg shows
    np.testing.assert_allclose(out.rgba[1, 3], [0.25, 0.25, 0.75, 1.0])   # key 0.5
    np.testing.assert_allclose(out.rgba[0, 0], [0.0, 0.0, 1.0, 1.0])


def test_matte_channel_choice_and_errors(tmp_path):
    write_exr(tmp_path / "m.exr", {"A": np.ones((2, 2), np.float16), "R": np.zeros((2, 2), np.float16)})
    m, win = C.read_matte(str(tmp_path / "m.exr"))
    assert m.min() == 1.0  # A is the default
    m, _ = C.read_matte(f"{tmp_path / 'm.exr'}:R")
    assert m.max() == 0.0
    from rgbaz.core.errors import InputError
    with pytest.raises(InputError):
        C.read_matte(f"{tmp_path / 'm.exr'}:Q")
    with pytest.raises(UsageError):
        C.parse_attachment("5=x.exr", "--matte", 2)
    with pytest.raises(UsageError):
        C.parse_offset("1.5,2")
    assert C.parse_offset("-3, 4") == (-3, 4)


def test_unpremultiplied_inputs_premultiplied_once(tmp_path):
    rgba = np.array([[[1.0, 0.5, 0.0, 0.5]]])
    write_exr(tmp_path / "u.exr", rgba_channels(rgba))
    out = C.over_files([str(tmp_path / "u.exr")], read_options={"unpremultiplied": True})
    np.testing.assert_allclose(out.rgba[0, 0].astype(np.float64), [0.5, 0.25, 0.0, 0.5])


def sprites(rng, n, dtype, make=None):
    """n layers of different sizes and data windows (sprite offsets), layer 1 without Z."""
    layers = []
    for k in range(n):
        h, w = 7 + k % 3, 9 - k % 4
        layer = (make or random_layer)(rng, h, w, np.float64)
        z = None if k == 1 else layer.z
        layers.append(mk(layer.rgba, z, x0=k % 4 - 1, y0=-(k % 3), dtype=dtype))
    return layers


@pytest.mark.parametrize("dtype,tol", [(np.float16, HALF_TOL), (np.float32, TOL)])
@pytest.mark.parametrize("n", [3, 5, 9])
def test_n_layers_match_naive_padding_and_thread_count(dtype, tol, n):
    """N layers go through one stacked kernel (one compiled signature for every N): the naive
    reference; the same bytes with every layer padded to the union window and on one thread."""
    import numba
    from rgbaz.ops.align import pad_layer

    rng = np.random.default_rng(400 + n)
    layers = sprites(rng, n, dtype)
    out = check_against_naive(layers, tol)
    padded = C.over([pad_layer(layer, out.data_window) for layer in layers])
    same_bytes(out.rgba, padded.rgba)
    same_bytes(out.z, padded.z)
    try:
        numba.set_num_threads(1)
        one = C.over(layers)
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    same_bytes(out.rgba, one.rgba)
    same_bytes(out.z, one.z)
