"""``rgbaz diff`` against a slow, obviously correct pixel-by-pixel reference.

The reference walks every pixel of the union window in Python floats,
looks each image's value up by absolute coordinates (empty outside its data
window: rgba 0, Z +inf), and applies the rules of :mod:`rgbaz.ops.metrics`:
NaN = NaN and equal infinities are equal, a finite/non-finite pair is a
non-finite mismatch left out of RMSE.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import TOL, exr_images, run_rgbaz

OpenEXR = pytest.importorskip("OpenEXR")

from rgbaz.core.errors import InputError  # noqa: E402
from rgbaz.ops.metrics import (DiffLimits, compare_channel, diff_files, diff_layers, judge,  # noqa: E402
                               json_ready)
from rgbaz.core.model import Layer, Window  # noqa: E402


# --------------------------------------------------------------------------- the reference

def naive_value(layer: Layer, channel: str, x: int, y: int) -> float:
    w = layer.data_window
    if not (w.x0 <= x <= w.x1 and w.y0 <= y <= w.y1):
        return math.inf if channel in ("Z", "ZBack") else 0.0
    r, c = y - w.y0, x - w.x0
    if channel in "RGBA":
        return float(layer.rgba[r, c, "RGBA".index(channel)])
    if channel == "Z":
        return float(layer.z[r, c])
    return float(layer.extra[channel][r, c])


def naive_diff(a: Layer, b: Layer, channels, selected=None, tolerance=0.0, peak=1.0) -> dict:
    """selected: a function (x, y) -> bool, or None for the whole union window."""
    win = a.data_window.union(b.data_window)
    out = {}
    for ch in channels:
        sq, mx, n, differing, mismatch = 0.0, 0.0, 0, 0, 0
        for y in range(win.y0, win.y1 + 1):
            for x in range(win.x0, win.x1 + 1):
                if selected is not None and not selected(x, y):
                    continue
                va, vb = naive_value(a, ch, x, y), naive_value(b, ch, x, y)
                if math.isfinite(va) and math.isfinite(vb):
                    e = abs(va - vb)
                    sq += e * e
                    mx = max(mx, e)
                    n += 1
                    differing += e > tolerance
                elif (math.isnan(va) and math.isnan(vb)) or va == vb:
                    n += 1
                else:
                    mismatch += 1
                    differing += 1
        rmse = math.sqrt(sq / n) if n else 0.0
        psnr = None if ch in ("Z", "ZBack") or rmse == 0 else 20 * math.log10(peak / rmse)
        out[ch] = dict(rmse=rmse, max_abs=mx, compared=n, differing=differing, nonfinite_mismatch=mismatch,
                       psnr=psnr)
    return out


def assert_matches(got: dict, want: dict):
    for ch, w in want.items():
        g = got["channels"][ch]
        for k in ("compared", "differing", "nonfinite_mismatch"):
            assert g[k] == w[k], (ch, k, g[k], w[k])
        assert g["rmse"] == pytest.approx(w["rmse"], rel=1e-12, abs=1e-300), ch
        assert g["max_abs"] == pytest.approx(w["max_abs"], rel=1e-12, abs=1e-300), ch
        if w["psnr"] is None:
            assert g["psnr"] is None
        else:
            assert g["psnr"] == pytest.approx(w["psnr"], rel=1e-9)


# --------------------------------------------------------------------------- building inputs

SPECIAL = [0.0, 1.0, -1.0, math.inf, -math.inf, math.nan, 65504.0, 1e-8]


def make_layer(rng, window: Window, dtype=np.float32, special_fraction=0.1, with_z=True) -> Layer:
    h, w = window.shape
    rgba = rng.uniform(0, 1, (h, w, 4)).astype(dtype)
    z = rng.uniform(0.5, 100, (h, w)).astype(np.float32)
    for arr in (rgba, z):
        flat = arr.reshape(-1)
        k = int(flat.size * special_fraction)
        if k:
            idx = rng.choice(flat.size, size=k, replace=False)
            flat[idx] = rng.choice(SPECIAL, size=k)
    empty = np.all(rgba == 0, axis=-1)
    z[empty] = np.inf
    return Layer(rgba=rgba, z=z if with_z else None, data_window=window, display_window=Window(0, 0, 9, 9),
                 name="mem")


windows = st.builds(lambda x, y, w, h: Window(x, y, x + w - 1, y + h - 1),
                    st.integers(-4, 4), st.integers(-4, 4), st.integers(1, 6), st.integers(1, 6))


@settings(max_examples=60, deadline=None)
@given(wa=windows, wb=windows, seed=st.integers(0, 2**32 - 1), half=st.booleans(),
       frac=st.sampled_from([0.0, 0.1, 0.4]), tol=st.sampled_from([0.0, 0.01, 0.5]))
def test_diff_layers_matches_reference(wa, wb, seed, half, frac, tol):
    rng = np.random.default_rng(seed)
    a = make_layer(rng, wa, np.float16 if half else np.float32, frac)
    b = make_layer(rng, wb, np.float32, frac)
    if rng.random() < 0.3:  # identical inputs in part of the examples
        b = Layer(rgba=a.rgba.astype(np.float32), z=a.z.copy(), data_window=wa, display_window=a.display_window)
    got = diff_layers(a, b, tolerance=tol)
    assert list(got["channels"]) == ["R", "G", "B", "A", "Z"]
    assert_matches(got, naive_diff(a, b, "RGBAZ", tolerance=tol))
    json.dumps(json_ready(got), allow_nan=False)


@settings(max_examples=30, deadline=None)
@given(wa=windows, wb=windows, wm=windows, seed=st.integers(0, 2**32 - 1))
def test_mask_matches_reference(wa, wb, wm, seed):
    rng = np.random.default_rng(seed)
    a, b = make_layer(rng, wa), make_layer(rng, wb)
    mask = rng.uniform(0, 1, wm.shape).astype(np.float32)
    mask.reshape(-1)[:1] = 0.5  # exactly 0.5 is not selected

    def selected(x, y):
        return wm.x0 <= x <= wm.x1 and wm.y0 <= y <= wm.y1 and mask[y - wm.y0, x - wm.x0] > 0.5

    got = diff_layers(a, b, ["R", "A", "Z"], mask=mask, mask_window=wm)
    # pixels outside A and B but inside the mask are compared too (both empty, so equal)
    union = a.data_window.union(b.data_window).union(wm)
    want = naive_diff_window(a, b, ["R", "A", "Z"], union, selected)
    assert_matches(got, want)
    assert got["pixels"] == int((mask > 0.5).sum())


def naive_diff_window(a, b, channels, window, selected):
    """naive_diff over an explicit window (the union with the mask's)."""
    # A padded onto the larger window by the reference's own lookup
    big = Layer(rgba=np.zeros(window.shape + (4,), np.float64), z=np.full(window.shape, np.inf),
                data_window=window, display_window=a.display_window)
    for y in range(window.y0, window.y1 + 1):
        for x in range(window.x0, window.x1 + 1):
            for k, c in enumerate("RGBA"):
                big.rgba[y - window.y0, x - window.x0, k] = naive_value(a, c, x, y)
            big.z[y - window.y0, x - window.x0] = naive_value(a, "Z", x, y)
    return naive_diff(big, b, channels, selected)


def test_compare_channel_hard_cases():
    inf, nan = math.inf, math.nan
    a = np.array([0.0, inf, nan, inf, 1.0, nan, -inf, 2.0])
    b = np.array([0.0, inf, nan, -inf, inf, 3.0, -inf, 2.5])
    d = compare_channel(a, b)
    # equal: 0/0, inf/inf, nan/nan, -inf/-inf; mismatches: inf/-inf, 1/inf, nan/3; finite error 0.5
    assert d["compared"] == 5 and d["nonfinite_mismatch"] == 3 and d["differing"] == 4
    assert d["max_abs"] == 0.5 and d["rmse"] == pytest.approx(math.sqrt(0.25 / 5))
    assert (d["a_nan"], d["a_posinf"], d["a_neginf"]) == (2, 2, 1)
    assert (d["b_nan"], d["b_posinf"], d["b_neginf"]) == (1, 2, 2)
    same = compare_channel(a, a)
    assert same["rmse"] == 0 and same["psnr"] is None and same["differing"] == 0
    half = compare_channel(np.array([1.0], np.float16), np.array([1.0009765625]))
    assert half["max_abs"] == pytest.approx(2.0 ** -10, abs=TOL * 1e-3)  # half converted exactly
    def report(c, **limits):
        return dict(limits=DiffLimits(**limits).as_dict(), pixels=8, pixels_over_fail=0, pixels_over_warn=0,
                    display_windows_differ=False, channels={"R": c})

    assert judge(report(d, fail_rmse=1.0)) == ("FAILURE", "channel R: 3 pixels finite in one image only "
                                                          "(infinite error)")
    assert judge(report(same, fail_rmse=0.0)) == ("PASS", None)
    assert judge(report(d, hard_warn=0.1))[0] == "WARNING"  # the mismatches are infinite differences


# --------------------------------------------------------------------------- files and the CLI

def _box(w: Window):
    return (np.array([w.x0, w.y0], np.int32), np.array([w.x1, w.y1], np.int32))


def write(path, layer: Layer, *, extra=None, deep=False):
    ch = {c: layer.rgba[..., k].copy() for k, c in enumerate("RGBA")}
    if layer.z is not None:
        ch["Z"] = layer.z.astype(np.float32)
    ch.update(extra or {})
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                  "dataWindow": _box(layer.data_window), "displayWindow": _box(layer.display_window)},
                 ch).write(str(path))
    return str(path)


@pytest.fixture
def pair(tmp_path):
    rng = np.random.default_rng(21)
    a = make_layer(rng, Window(0, 0, 7, 5), np.float16, 0.1)
    b = make_layer(rng, Window(3, 2, 11, 9), np.float32, 0.1)
    return a, b, write(tmp_path / "a.exr", a), write(tmp_path / "b.exr", b)


def test_files_with_different_windows_and_half(pair):
    a, b, pa, pb = pair
    got = diff_files(pa, pb)
    assert got["window"] == [0, 0, 11, 9]
    # the reference sees the layers as read (Z = inf at empty pixels, as read_layer gives it)
    from rgbaz.io import read_layer
    assert_matches(got, naive_diff(read_layer(pa), read_layer(pb), "RGBAZ"))


def test_cli_json_fail_and_channels(pair, tmp_path):
    a, b, pa, pb = pair
    proc = run_rgbaz("diff", pa, pb, "--json")
    # by default as idiff: any pixel over 1e-6 is a FAILURE, exit 1, one error line; the report is printed
    assert proc.returncode == 1, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["failed"] is True and doc["status"] == "FAILURE" and set(doc["channels"]) == set("RGBAZ")
    assert doc["limits"]["fail"] == 1e-6 and doc["pixels_over_fail"] > 0
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]
    assert proc.stderr.startswith(f"rgbaz: error: {pb}: FAILURE: ")
    rmse_r = doc["channels"]["R"]["rmse"]
    only = run_rgbaz("diff", pa, pb, "--channels", "R,G", "--json")
    assert set(json.loads(only.stdout)["channels"]) == {"R", "G"}
    # --fail-rmse (the RMSE limit): exit 1 when exceeded (here NaN/inf mismatches already fail)
    failed = run_rgbaz("diff", pa, pb, "--fail", "inf", "--fail-rmse", "1e9")
    assert failed.returncode == 1
    assert failed.stderr.strip().splitlines() == [failed.stderr.strip()]
    assert failed.stderr.startswith(f"rgbaz: error: {pb}: FAILURE: channel ")
    # identical files pass any limit
    same = run_rgbaz("diff", pa, pa, "--fail", "0", "--warn", "0", "--fail-rmse", "0")
    assert same.returncode == 0, same.stderr
    assert "pixels differing in any channel: 0" in same.stdout and same.stdout.rstrip().endswith("\nPASS")
    assert rmse_r > 0


def test_cli_fail_threshold_on_finite_images(tmp_path):
    rng = np.random.default_rng(5)
    a = make_layer(rng, Window(0, 0, 9, 9), special_fraction=0.0)
    b = Layer(rgba=(a.rgba + 0.01).astype(np.float32), z=a.z.copy(), data_window=a.data_window,
              display_window=a.display_window)
    pa, pb = write(tmp_path / "a.exr", a), write(tmp_path / "b.exr", b)
    rmse = diff_files(pa, pb)["channels"]["R"]["rmse"]
    assert rmse == pytest.approx(0.01, rel=1e-4)
    assert run_rgbaz("diff", pa, pb, "--fail", "inf", "--fail-rmse", str(rmse * 1.01)).returncode == 0
    low = run_rgbaz("diff", pa, pb, "--fail", "inf", "--fail-rmse", str(rmse * 0.99))
    assert low.returncode == 1 and "RMSE" in low.stderr and "--fail-rmse" in low.stderr


def test_cli_pass_warning_failure_as_idiff(tmp_path):
    """Every pixel differs by 0.01 in colour: the per-pixel limits, the percentages and the hard limits
    give PASS (exit 0), WARNING (exit 0, a warning line) or FAILURE (exit 1), in the text and the JSON."""
    rng = np.random.default_rng(6)
    a = make_layer(rng, Window(0, 0, 9, 9), special_fraction=0.0)
    b = Layer(rgba=(a.rgba + 0.01).astype(np.float32), z=a.z.copy(), data_window=a.data_window,
              display_window=a.display_window)
    pa, pb = write(tmp_path / "a.exr", a), write(tmp_path / "b.exr", b)
    cases = [
        ((), 1, "FAILURE"),  # idiff's defaults: 1e-6
        (("--fail", "0.02"), 0, "WARNING"),  # over --warn 1e-6 only
        (("--fail", "0.02", "--warn", "0.02"), 0, "PASS"),
        (("--fail", "0.001", "--fail-percent", "100"), 0, "WARNING"),
        (("--fail", "0.001", "--fail-percent", "99"), 1, "FAILURE"),
        (("--fail", "0.02", "--warn", "0.02", "--hard-fail", "0.005"), 1, "FAILURE"),
        (("--fail", "0.02", "--warn", "0.02", "--hard-warn", "0.005"), 0, "WARNING"),
        (("--fail", "0.02", "--warn", "0.001", "--warn-percent", "100"), 0, "PASS"),
    ]
    for args, code, status in cases:
        text = run_rgbaz("diff", pa, pb, "--channels", "R,G,B", *args)
        assert text.returncode == code, (args, text.stderr)
        assert text.stdout.rstrip().splitlines()[-1].startswith(status), (args, text.stdout)
        assert ("WARNING" in text.stderr) == (status == "WARNING"), (args, text.stderr)
        doc = json.loads(run_rgbaz("diff", pa, pb, "--channels", "R,G,B", "--json", *args).stdout)
        assert doc["status"] == status and doc["failed"] == (status == "FAILURE"), args
    assert run_rgbaz("diff", pa, pb, "--fail-percent", "101").returncode == 2


def test_display_windows_that_differ_fail_as_in_idiff(tmp_path):
    rng = np.random.default_rng(7)
    a = make_layer(rng, Window(0, 0, 9, 9), special_fraction=0.0)
    b = Layer(rgba=a.rgba.copy(), z=a.z.copy(), data_window=a.data_window, display_window=Window(0, 0, 19, 19))
    got = diff_layers(a, b)
    assert got["differing_pixels"] == 0 and (got["status"], got["reason"]) == ("FAILURE", "display windows differ")
    assert judge(dict(got, display_windows_differ=False)) == ("PASS", None)


def test_shot_exits_with_the_worst_frame(tmp_path):
    """A shot of diffs: PASS, WARNING and FAILURE frames give exit 1 (a FAILURE is the worst); a missing
    frame (bad input) gives 2, as every shot does."""
    rng = np.random.default_rng(9)
    a = make_layer(rng, Window(0, 0, 5, 5), special_fraction=0.0)
    for f, delta in ((1, 0.0), (2, 0.01), (3, 0.5)):
        write(tmp_path / f"a.{f:04d}.exr", a)
        write(tmp_path / f"b.{f:04d}.exr", Layer(rgba=(a.rgba + delta).astype(np.float32), z=a.z.copy(),
                                                 data_window=a.data_window, display_window=a.display_window))
    pa, pb = tmp_path / "a.####.exr", tmp_path / "b.####.exr"
    assert run_rgbaz("diff", pa, pb, "--fail", "0.1", "--frames", "1-2").returncode == 0  # PASS, WARNING
    worst = run_rgbaz("diff", pa, pb, "--fail", "0.1", "--json")
    assert worst.returncode == 1 and "1 failed" in worst.stderr, worst.stderr
    assert [json.loads(line)["status"] for line in worst.stdout.splitlines()] == ["PASS", "WARNING", "FAILURE"]
    missing = run_rgbaz("diff", pa, pb, "--fail", "0.1", "--frames", "1-4")
    assert missing.returncode == 2, missing.stderr


def test_mask_file_and_mask_channel(pair, tmp_path):
    a, b, pa, pb = pair
    mw = Window(2, 1, 9, 8)
    rng = np.random.default_rng(8)
    m = rng.uniform(0, 1, mw.shape).astype(np.float32)
    mask_path = write(tmp_path / "mask.exr", Layer(rgba=np.stack([m] * 4, -1), z=None, data_window=mw,
                                                   display_window=mw), extra={"sel": m})
    from rgbaz.io import read_layer
    ra, rb = read_layer(pa), read_layer(pb)
    sel = lambda x, y: mw.x0 <= x <= mw.x1 and mw.y0 <= y <= mw.y1 and m[y - mw.y0, x - mw.x0] > 0.5  # noqa: E731
    want = naive_diff(ra, rb, "RGBAZ", sel)
    assert_matches(diff_files(pa, pb, mask=mask_path), want)
    assert_matches(diff_files(pa, pb, mask=mask_path, mask_channel="sel"), want)
    proc = run_rgbaz("diff", pa, pb, "--mask", mask_path, "--mask-channel", "nosuch")
    assert proc.returncode == 2 and "has no channel 'nosuch'" in proc.stderr


def test_errors_are_one_line_exit_2(pair, tmp_path):
    a, b, pa, pb = pair
    nz = write(tmp_path / "noz.exr", Layer(rgba=a.rgba, z=None, data_window=a.data_window,
                                           display_window=a.display_window))
    with pytest.raises(InputError):
        diff_files(pa, nz, ["Z"])
    default = diff_files(pa, nz)
    assert "Z" not in default["channels"] and any("Z only in A" in n for n in default["notes"])
    cases = [
        (("diff", pa, nz, "--channels", "Z"), "has no channel 'Z'"),
        (("diff", pa, tmp_path / "missing.exr"), "no such file"),
        (("diff", pa, pb, "--channels", "R,R"), "given twice"),
        (("diff", pa, pb, "--channels", "nosuch"), "has no channel 'nosuch'"),
        (("diff", pa, pb, "--tolerance", "-1"), "--tolerance"),
        (("diff", pa), "Missing argument"),
    ]
    for args, text in cases:
        proc = run_rgbaz(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rgbaz: error: ") and text in lines[0], (args, proc.stderr)


@pytest.mark.realfiles
def test_real_nan_inf_image():
    nan_inf = str(exr_images("TestImages", "BrightRingsNanInf.exr"))
    clean = str(exr_images("TestImages", "BrightRings.exr"))
    got = diff_files(nan_inf, clean, ["R", "G", "B"])
    import OpenImageIO as oiio
    px = {}
    for k, p in (("a", nan_inf), ("b", clean)):
        inp = oiio.ImageInput.open(p)
        px[k] = np.asarray(inp.read_image(0, 0, 0, 3, "float"), np.float64)
        inp.close()
    for i, c in enumerate("RGB"):
        ref = compare_channel(px["a"][..., i], px["b"][..., i])
        g = got["channels"][c]
        assert g["a_nan"] == int(np.isnan(px["a"][..., i]).sum()) and g["a_nan"] + g["a_posinf"] > 0
        counts = {k: g.pop(k) for k in ("over_fail", "over_warn")}  # the pixels over the default limits
        assert g == ref
        with np.errstate(invalid="ignore"):
            d = np.abs(px["a"][..., i] - px["b"][..., i])
        assert counts["over_fail"] == ref["nonfinite_mismatch"] + int(np.count_nonzero(np.isfinite(d) & (d > 1e-6)))
