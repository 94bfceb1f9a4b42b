"""Sub-frame accumulation: shutter weights, box mean, static layers, NaN, streaming, frame patterns, CLI."""
from __future__ import annotations

import json
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import naive_blur as naive
from conftest import TOL, run_rgbaz
from rgbaz.core.errors import InputError, UsageError
from rgbaz.io.exr import read_layer, write_layer
from rgbaz.core.model import Layer, Window
from rgbaz.apps.bench import evenly_chosen
from rgbaz.ops.blur import Shutter, blur_subframes, make_shutter, parse_times
from rgbaz.core.sequence import expand_inputs, expand_pattern, parse_frames

DISPLAY = Window(0, 0, 31, 23)


def random_layer(rng, window, *, half=False, z=True, nan=0, display=DISPLAY):
    h, w = window.shape
    a = rng.choice([0.0, 0.3, 1.0], size=(h, w)) * rng.random((h, w)) ** 0.2
    rgba = np.concatenate([rng.random((h, w, 3)) * a[..., None], a[..., None]], axis=-1)
    rgba = rgba.astype(np.float16 if half else np.float32)
    zz = (rng.random((h, w)) * 10 + 1).astype(np.float32) if z else None
    if nan:
        idx = rng.choice(h * w, size=nan, replace=False)
        rgba.reshape(-1, 4)[idx, 1] = np.nan
    return Layer(rgba=rgba, z=zz, data_window=window, display_window=display)


def write_all(tmp_path, layers, stem="sub"):
    files = []
    for k, layer in enumerate(layers):
        f = str(tmp_path / f"{stem}.{k + 1:04d}.exr")
        write_layer(layer, f)
        files.append(f)
    return files


def random_windows(rng, n):
    out = []
    for _ in range(n):
        x0, y0 = rng.integers(-3, 20), rng.integers(-2, 14)
        out.append(Window(int(x0), int(y0), int(x0 + rng.integers(1, 12)), int(y0 + rng.integers(1, 10))))
    return out


def reread(files):
    return [read_layer(f) for f in files]


# --------------------------------------------------------------------------- shutter

def test_shutter_angles_and_offsets():
    assert make_shutter() == Shutter(-0.5, 0.5, "box")
    assert make_shutter(angle=180, offset="start") == Shutter(0.0, 0.5, "box")
    assert make_shutter(angle=180, offset="centre") == Shutter(-0.25, 0.25, "box")
    assert make_shutter(angle=90, offset="end") == Shutter(-0.25, 0.0, "box")
    assert make_shutter("tent", open=0.0, close=1.0) == Shutter(0.0, 1.0, "tent")
    for bad in (dict(open=0.0), dict(open=1.0, close=0.5), dict(angle=180, open=0, close=1), dict(angle=0),
                dict(offset="middle")):
        with pytest.raises(UsageError):
            make_shutter(**bad)
    np.testing.assert_allclose(make_shutter(angle=360).slice_times(4), [-0.375, -0.125, 0.125, 0.375])
    np.testing.assert_allclose(parse_times("0:1", 2), [0.25, 0.75])
    np.testing.assert_allclose(parse_times("0.1, 0.2,0.4", 3), [0.1, 0.2, 0.4])
    with pytest.raises(UsageError):
        parse_times("0.1,0.2", 3)
    with pytest.raises(UsageError):
        parse_times("a:b", 3)


@pytest.mark.parametrize("shape", ["box", "tent", "gaussian"])
@given(t0=st.floats(-2, 1), length=st.floats(0.05, 3), n=st.integers(1, 40))
@settings(max_examples=30, deadline=None)
def test_shutter_weights_against_formula(shape, t0, length, n):
    s = Shutter(t0, t0 + length, shape)
    times = s.slice_times(n)
    want = naive.normalised([naive.shutter_weight(shape, s.open, s.close, float(t)) for t in times])
    np.testing.assert_allclose(s.weights(times), want, rtol=1e-12, atol=1e-15)
    assert abs(s.weights(times).sum() - 1) < 1e-12


def test_weights_outside_shutter_are_zero_and_none_inside_is_an_error():
    s = Shutter(0.0, 0.5)
    np.testing.assert_allclose(s.weights([0.1, 0.4, 0.6, 0.9]), [0.5, 0.5, 0, 0])
    with pytest.raises(UsageError):
        s.weights([0.7, 0.9])


def test_evenly_chosen():
    assert evenly_chosen(64, 64) == list(range(64))
    assert evenly_chosen(64, 8) == [4, 12, 20, 28, 36, 44, 52, 60]
    assert len(evenly_chosen(64, 32)) == 32


# --------------------------------------------------------------------------- frame patterns

def test_frame_patterns():
    assert parse_frames("1-4") == [1, 2, 3, 4]
    assert parse_frames("1-9x4,20") == [1, 5, 9, 20]
    assert parse_frames("3-1") == [3, 2, 1]
    assert parse_frames("-2-1") == [-2, -1, 0, 1]
    assert expand_pattern("a/sub.####.exr", [9, 10]) == ["a/sub.0009.exr", "a/sub.0010.exr"]
    assert expand_pattern("sub.%04d.exr", [12]) == ["sub.0012.exr"]
    assert expand_pattern("sub.%d.exr", [12]) == ["sub.12.exr"]
    assert expand_pattern("sub.@@.exr", [-3]) == ["sub.-03.exr"]
    assert expand_inputs(["x.exr", "s.#.exr"], "1-2") == ["x.exr", "s.1.exr", "s.2.exr"]
    for args in ((["s.####.exr"], None), (["x.exr"], "1-3"), (["s.####.exr"], "1-x")):
        with pytest.raises(UsageError):
            expand_inputs(*args)


# --------------------------------------------------------------------------- accumulation

@pytest.mark.parametrize("n", [1, 2, 64])
def test_box_accumulation_is_the_mean(tmp_path, n):
    rng = np.random.default_rng(n)
    win = Window(2, 3, 17, 14)
    layers = [random_layer(rng, win) for _ in range(n)]
    files = write_all(tmp_path, layers)
    res = blur_subframes(files, analyse=False)
    mean = np.mean([layer.rgba.astype(np.float64) for layer in layers], axis=0)
    assert res.layer.data_window == win and res.layer.rgba.dtype == np.float32
    # float32 rounding of the exact mean
    np.testing.assert_array_equal(res.layer.rgba, mean.astype(np.float32))
    zmin = np.min([np.where(np.all(layer.rgba == 0, -1), np.inf, layer.z) for layer in layers], axis=0)
    np.testing.assert_array_equal(res.layer.z, zmin)


@pytest.mark.parametrize("shape", ["box", "tent", "gaussian"])
def test_weighted_accumulation_with_windows_and_half(tmp_path, shape):
    rng = np.random.default_rng(7)
    wins = random_windows(rng, 6)
    layers = [random_layer(rng, w, half=(k % 2 == 0)) for k, w in enumerate(wins)]
    files = write_all(tmp_path, layers)
    shutter = make_shutter(shape, angle=270, offset="start")
    res = blur_subframes(files, shutter=shutter, analyse=False)
    ws = naive.normalised([naive.shutter_weight(shape, shutter.open, shutter.close, float(t))
                           for t in shutter.slice_times(len(files))])
    want, zwant, win = naive.accumulate(reread(files), ws)
    assert res.layer.data_window == win
    np.testing.assert_allclose(res.layer.rgba, want, rtol=0, atol=TOL)
    np.testing.assert_array_equal(res.layer.z, zwant.astype(np.float32))


def test_all_half_inputs_give_half_output(tmp_path):
    rng = np.random.default_rng(3)
    layers = [random_layer(rng, Window(0, 0, 7, 5), half=True) for _ in range(3)]
    res = blur_subframes(write_all(tmp_path, layers), analyse=False)
    assert res.layer.rgba.dtype == np.float16
    want = np.mean([layer.rgba.astype(np.float64) for layer in layers], axis=0)
    np.testing.assert_array_equal(res.layer.rgba, want.astype(np.float16))


def test_premultiplied_consistency(tmp_path):
    # one colour c at varying coverage: the result must be c * alpha, never above alpha
    rng = np.random.default_rng(5)
    c = np.array([0.8, 0.4, 0.1])
    layers = []
    for k in range(5):
        a = rng.random((6, 9)) * (rng.random((6, 9)) > 0.3)
        rgba = np.concatenate([c * a[..., None], a[..., None]], axis=-1).astype(np.float32)
        layers.append(Layer(rgba=rgba, z=None, data_window=Window(k, 0, k + 8, 5), display_window=DISPLAY))
    res = blur_subframes(write_all(tmp_path, layers), shutter=Shutter(0, 1, "tent"), analyse=False)
    out = res.layer.rgba.astype(np.float64)
    np.testing.assert_allclose(out[..., :3], c * out[..., 3:4], atol=TOL)
    assert np.all(out[..., :3] <= out[..., 3:4] + TOL) and np.all(out[..., 3] <= 1 + TOL)
    assert res.layer.z is None


def test_nan_is_reported_not_spread(tmp_path):
    rng = np.random.default_rng(11)
    win = Window(0, 0, 9, 7)
    layers = [random_layer(rng, win, nan=(3 if k == 2 else 0)) for k in range(4)]
    files = write_all(tmp_path, layers)
    res = blur_subframes(files, analyse=False)
    nan_warn = [w for w in res.warnings if "NaN" in w]
    assert len(nan_warn) == 1 and files[2] in nan_warn[0] and " 3 pixel" in nan_warn[0]
    assert np.isfinite(res.layer.rgba).all()
    want, _, _ = naive.accumulate(reread(files), [0.25] * 4)
    np.testing.assert_allclose(res.layer.rgba, want, atol=TOL)
    bad = np.isnan(layers[2].rgba).any(-1)
    others = np.mean([layers[k].rgba.astype(np.float64) for k in (0, 1, 3)], axis=0)
    np.testing.assert_allclose(res.layer.rgba[bad], others[bad], atol=TOL)


def test_static_over_is_exact_and_equals_per_subframe_over(tmp_path):
    rng = np.random.default_rng(2)
    static = random_layer(rng, Window(-3, -2, 31, 23))  # covers every random window
    static.rgba[..., 3] = np.maximum(static.rgba[..., 3], 0.5)
    moving = [random_layer(rng, w) for w in random_windows(rng, 5)]
    sfile = str(tmp_path / "static.exr")
    write_layer(static, sfile)
    files = write_all(tmp_path, moving)
    res = blur_subframes(files, static=sfile, static_op="over", analyse=False)
    assert res.info["static_op"] == "over"
    # the same thing done the expensive way: every sub-frame composited over the static layer first
    pre = []
    for m in moving:
        mp, _ = naive.pad(m, static.data_window)
        sp = static.rgba.astype(np.float64)
        pre.append(Layer(rgba=(mp + (1 - mp[..., 3:4]) * sp).astype(np.float32), z=None,
                         data_window=static.data_window, display_window=DISPLAY))
    expensive = blur_subframes(write_all(tmp_path, pre, "pre"), analyse=False)
    np.testing.assert_allclose(res.layer.rgba, expensive.layer.rgba, atol=TOL)
    want, _, _ = naive.accumulate(reread(files), [0.2] * 5, static=read_layer(sfile), static_op="over")
    np.testing.assert_allclose(res.layer.rgba, want, atol=TOL)
    under = blur_subframes(files, static=sfile, static_op="under", analyse=False)
    want, _, _ = naive.accumulate(reread(files), [0.2] * 5, static=read_layer(sfile), static_op="under")
    np.testing.assert_allclose(under.layer.rgba, want, atol=TOL)


def test_static_in_front_by_depth(tmp_path):
    rng = np.random.default_rng(4)
    static = random_layer(rng, Window(-2, 0, 25, 20))  # random Z 1..11: in front of moving parts somewhere
    moving = [random_layer(rng, w) for w in random_windows(rng, 6)]
    sfile = str(tmp_path / "static.exr")
    write_layer(static, sfile)
    files = write_all(tmp_path, moving)
    res = blur_subframes(files, static=sfile, analyse=False)  # auto: everything has Z -> zmin
    assert res.info["static_op"] == "zmin"
    want, zwant, win = naive.accumulate(reread(files), [1 / 6] * 6, static=read_layer(sfile), static_op="zmin")
    assert res.layer.data_window == win
    np.testing.assert_allclose(res.layer.rgba, want, atol=TOL)
    np.testing.assert_array_equal(res.layer.z, zwant.astype(np.float32))
    # and it differs from the linear shortcut, which would be wrong here
    over = blur_subframes(files, static=sfile, static_op="over", analyse=False)
    assert np.abs(over.layer.rgba - res.layer.rgba).max() > 0.01


def test_subframes_outside_the_shutter_are_not_read(tmp_path):
    rng = np.random.default_rng(8)
    layers = [random_layer(rng, Window(0, 0, 5, 5)) for _ in range(2)]
    files = write_all(tmp_path, layers)
    broken = tmp_path / "broken.exr"
    broken.write_bytes(b"not an exr")
    res = blur_subframes(files + [str(broken)], shutter=Shutter(0, 1), times=[0.2, 0.6, 1.5], analyse=False)
    assert res.info["read"] == 2 and res.info["skipped"] == 1
    want = np.mean([layer.rgba.astype(np.float64) for layer in layers], axis=0)
    np.testing.assert_allclose(res.layer.rgba, want, atol=TOL)


def test_bad_inputs(tmp_path):
    rng = np.random.default_rng(9)
    files = write_all(tmp_path, [random_layer(rng, Window(0, 0, 3, 3)) for _ in range(2)])
    with pytest.raises(InputError) as e:
        blur_subframes(files + [str(tmp_path / "nope.exr")])
    assert e.value.path.endswith("nope.exr")
    with pytest.raises(UsageError):
        blur_subframes(files, times=[0.3, 0.1])
    with pytest.raises(UsageError):
        blur_subframes(files, times=[0.1])
    with pytest.raises(UsageError):
        blur_subframes([])
    noz = write_all(tmp_path, [random_layer(rng, Window(0, 0, 3, 3), z=False)], "noz")
    with pytest.raises(InputError):
        blur_subframes(files, static=noz[0], static_op="zmin")


def test_streaming_memory_does_not_grow_with_subframes(tmp_path):
    rng = np.random.default_rng(12)
    win = Window(0, 0, 95, 63)
    frame_bytes = win.width * win.height * 4 * 8  # one float64 RGBA frame
    layers = [random_layer(rng, win, display=win) for _ in range(40)]
    files = write_all(tmp_path, layers)
    blur_subframes(files[:2])  # compile and warm the readers outside the measurement

    def peak(fs):
        tracemalloc.start()
        blur_subframes(fs)
        p = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return p

    few, many = peak(files[:4]), peak(files)
    # accumulator + result + one sub-frame: a few frames' worth, whatever the number of sub-frames
    assert many < 4 * frame_bytes, (many, frame_bytes)
    assert many < few * 1.25 + 64 * 1024, (few, many)


# --------------------------------------------------------------------------- sample scene and CLI

def test_cli_pattern_json_and_errors(tmp_path):
    rng = np.random.default_rng(13)
    layers = [random_layer(rng, Window(0, 0, 7, 7)) for _ in range(3)]
    write_all(tmp_path, layers)
    out = tmp_path / "out.exr"
    p = run_rgbaz("blur", tmp_path / "sub.####.exr", "--frames", "1-3", "--json", "-o", out)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["analysis"]["subframes"] == 3 and doc["info"]["read"] == 3
    want = np.mean([layer.rgba.astype(np.float64) for layer in layers], axis=0)
    np.testing.assert_allclose(read_layer(str(out)).rgba, want, atol=TOL)
    p = run_rgbaz("blur", tmp_path / "sub.%04d.exr", "--frames", "1-4", "-o", out)
    assert p.returncode == 2 and "sub.0004.exr: no such file" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    p = run_rgbaz("blur", tmp_path / "sub.0001.exr", "--json", "-o", "-")
    assert p.returncode == 2 and "rgbaz: error:" in p.stderr
    p = run_rgbaz("blur", "--help")
    assert p.returncode == 0 and "nearest Z" in p.stdout


def test_cli_shutter_offset(tmp_path):
    rng = np.random.default_rng(14)
    write_all(tmp_path, [random_layer(rng, Window(0, 0, 5, 5)) for _ in range(2)])
    out = tmp_path / "out.exr"
    for where, (t0, t1) in (("start", (0.0, 0.5)), ("center", (-0.25, 0.25)), ("end", (-0.5, 0.0))):
        p = run_rgbaz("blur", tmp_path / "sub.####.exr", "--frames", "1-2", "--shutter-angle", "180",
                      "--shutter-offset", where, "--json", "-o", out)
        assert p.returncode == 0, p.stderr
        shutter = json.loads(p.stdout)["info"]["shutter"]
        assert (shutter["open"], shutter["close"]) == (t0, t1)
    # --offset is the sprite offset of over, zmin and comp; blur does not take it
    p = run_rgbaz("blur", tmp_path / "sub.####.exr", "--frames", "1-2", "--offset", "start", "-o", out)
    assert p.returncode == 2 and "--offset" in p.stderr
    assert "--shutter-offset [start|centre|center|end]" in run_rgbaz("blur", "--help").stdout
