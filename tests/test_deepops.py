"""holdout, frontier holdout, deepen and recolor: kernels against naive_deepops.py, the identities of
docs/deep.md on random and real pixels, and oiiotool's --deepholdout / --deepen on the same inputs."""
from __future__ import annotations

import subprocess

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import naive_deep as nd
import naive_deepops as nh
from conftest import exr_images, oiiotool_path, run_rgbaz
from rgbaz.core.model import Layer, Window, pad_array
from rgbaz.ops import deep as od
from rgbaz.ops import deepops as ho
from test_deep_ops import make_deep, pixel_lists

W6 = Window(0, 0, 2, 1)
HALF_TOL = 2.0 ** -10  # half precision near 1


def _padded(layer: Layer, window: Window) -> np.ndarray:
    return pad_array(np.asarray(layer.rgba, np.float64), layer.data_window, window, 0.0)


def _check_samples(out, ref_pixels, atol=2e-6):
    counts, z, zb, rgba = nh.as_arrays(ref_pixels)
    assert np.array_equal(np.diff(out.offsets), counts)
    assert np.array_equal(out.z.astype(np.float64), z)
    assert np.array_equal(out.zback.astype(np.float64), zb)
    np.testing.assert_allclose(out.rgba, rgba, atol=atol, rtol=1e-5)


# --------------------------------------------------------------------------- holdout

@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(pixel_lists, min_size=6, max_size=6), st.lists(pixel_lists, min_size=6, max_size=6))
def test_holdout_matches_naive(a_pixels, b_pixels):
    a, b = make_deep(a_pixels, W6), make_deep(b_pixels, W6)
    out = ho.holdout(a, [b])
    ref = [nh.holdout_pixel(nd.pixel_samples(a, p), nd.pixel_samples(b, p)) for p in range(6)]
    _check_samples(out, ref)
    assert out.tidy


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(pixel_lists, min_size=6, max_size=6), st.lists(pixel_lists, min_size=6, max_size=6))
def test_holdouts_add_up_to_the_merge(a_pixels, b_pixels):
    """flatten(holdout(A, B)) + flatten(holdout(B, A)) = flatten(merge(A, B)), and each flattened
    holdout is A's contribution to the merge."""
    a, b = make_deep(a_pixels, W6), make_deep(b_pixels, W6)
    ha, hb = ho.holdout(a, [b], flat=True), ho.holdout(b, [a], flat=True)
    merged = od.flatten(od.merge([a, b]))
    np.testing.assert_allclose(_padded(ha, W6) + _padded(hb, W6), _padded(merged, W6), atol=1e-5, rtol=1e-5)
    for p in range(6):
        cols, alpha = nh.contribution(nd.pixel_samples(a, p), nd.pixel_samples(b, p))
        y, x = divmod(p, 3)
        np.testing.assert_allclose(ha.rgba[y, x], cols[:3] + [alpha], atol=1e-5, rtol=1e-5)


def test_holdout_by_nothing_in_front_is_the_identity():
    a = make_deep([[(1, 1, (0.25, 0.25, 0.25), 0.5), (3, 3, (0.5, 0, 0), 0.5)]])
    b = make_deep([[(5, 5, (0, 0, 0), 1.0)]])
    out = ho.holdout(a, [b])
    np.testing.assert_array_equal(out.rgba, a.rgba)


def test_holdout_by_opaque_in_front_removes_everything():
    a = make_deep([[(2, 2, (0.25, 0.25, 0.25), 0.5)]])
    b = make_deep([[(1, 1, (0.3, 0.3, 0.3), 1.0)]])
    assert ho.holdout(a, [b], flat=True).rgba[0, 0].tolist() == [0, 0, 0, 0]


def test_holdout_splits_a_fog_slab_at_the_holdout():
    # fog 0..4 alpha 0.75 held out by a half-transparent plane at 2: the back half is halved
    a = make_deep([[(0, 4, (0.75, 0.75, 0.75), 0.75)]])
    b = make_deep([[(2, 2, (0, 0, 0), 0.5)]])
    out = ho.holdout(a, [b])
    assert out.z.tolist() == [0, 2] and out.zback.tolist() == [2, 4]
    flat = ho.holdout(a, [b], flat=True)
    assert flat.rgba[0, 0, 3] == pytest.approx(0.5 + 0.5 * 0.5 * 0.5)  # front half 0.5, back 0.5 behind 0.5


def test_holdout_by_a_flat_layer_with_z():
    a = make_deep([[(1, 1, (0.5, 0.5, 0.5), 0.5), (4, 4, (1, 1, 1), 1.0)]])
    b = Layer.from_arrays(np.array([[[0, 0, 0, 1.0]]], np.float32), z=np.array([[2.0]]))
    assert ho.holdout(a, [b], flat=True).rgba[0, 0].tolist() == [0.5, 0.5, 0.5, 0.5]


def test_several_holdouts_and_windows():
    a = make_deep([[(2, 2, (0.5, 0.5, 0.5), 0.5)]] * 2, Window(0, 0, 1, 0))
    b = make_deep([[(1, 1, (0, 0, 0), 0.5)]], Window(1, 0, 1, 0))
    c = make_deep([[(1.5, 1.5, (0, 0, 0), 0.5)]], Window(1, 0, 2, 0) if False else Window(1, 0, 1, 0))
    out = ho.holdout(a, [b, c], flat=True)
    assert out.data_window == Window(0, 0, 1, 0)
    assert out.rgba[0, 0, 3] == pytest.approx(0.5)
    assert out.rgba[0, 1, 3] == pytest.approx(0.5 * 0.25)


# --------------------------------------------------------------------------- frontier

@settings(max_examples=60, deadline=None)
@given(st.lists(pixel_lists, min_size=6, max_size=6), st.lists(pixel_lists, min_size=6, max_size=6))
def test_frontier_matches_naive(a_pixels, b_pixels):
    a, b = make_deep(a_pixels, W6), make_deep(b_pixels, W6)
    out = ho.holdout_frontier(a, [b])
    ref = [nh.frontier_pixel(nd.pixel_samples(a, p), float(np.float32(nh.opaque_z(nd.pixel_samples(b, p)))))
           for p in range(6)]
    _check_samples(out, ref)


def test_frontier_keeps_a_sample_at_the_frontier_and_splits_a_straddler():
    a = make_deep([[(1, 1, (0.1, 0.1, 0.1), 0.2), (2, 2, (0.1, 0.1, 0.1), 0.2), (3, 3, (1, 1, 1), 1.0)]])
    b = make_deep([[(2, 2, (0, 0, 0), 1.0)]])
    assert ho.holdout_frontier(a, [b]).z.tolist() == [1, 2]
    fog = make_deep([[(0, 4, (0.75, 0.75, 0.75), 0.75)]])
    out = ho.holdout_frontier(fog, [b])
    assert out.zback.tolist() == [2] and out.rgba[0, 3] == pytest.approx(0.5)


# --------------------------------------------------------------------------- deepen

@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0.0, 0.5, 1.0, np.nan]), st.sampled_from([0.0, 0.25, 1.0]),
                          st.sampled_from([0.0, -3.0, 2.0, 1e30, 1e38, np.inf, np.nan])), min_size=6, max_size=6),
       st.booleans())
def test_deepen_matches_naive(px, with_z):
    rgba = np.array([[c, 0, c, a] for c, a, _ in px], np.float32).reshape(2, 3, 4)
    z = np.array([zz for _, _, zz in px], np.float32).reshape(2, 3) if with_z else None
    layer = Layer.from_arrays(rgba, z=z)
    out = ho.deepen(layer, z=7.0)
    ref = [nh.deepen_pixel(rgba.reshape(6, 4)[p].tolist(), None if z is None else float(z.reshape(6)[p]), 7.0)
           for p in range(6)]
    assert np.diff(out.offsets).tolist() == [int(r is not None) for r in ref]
    kept = [r for r in ref if r is not None]
    np.testing.assert_array_equal(out.z, np.array([r[0] for r in kept], np.float32))
    np.testing.assert_array_equal(out.rgba, np.array([r[1] for r in kept], np.float32).reshape(-1, 4))


def test_deepen_thickness_makes_volumes():
    layer = Layer.from_arrays(np.full((1, 2, 4), 0.5, np.float32), z=np.array([[1.0, 2.0]]))
    out = ho.deepen(layer, thickness=0.25)
    assert out.has_zback and out.zback.tolist() == [1.25, 2.25]
    # a volume of the flat pixel's alpha flattens back to the flat pixel
    np.testing.assert_allclose(od.flatten(out).rgba, layer.rgba)


def _oiiotool(*args):
    exe = oiiotool_path()
    if not exe:
        pytest.skip("oiiotool not available")
    proc = subprocess.run([exe, *map(str, args)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_deepen_equals_oiiotool_on_its_testsuite_pattern(tmp_path):
    """OpenImageIO's testsuite (oiiotool-deep): a 4x4 A,Z gradient with a 2x1 box of A = 0, Z = 1e38."""
    from rgbaz.io import read_deep

    az = tmp_path / "az.exr"
    _oiiotool("-pattern", "fill:topleft=0,14:topright=0.5,15:bottomleft=0.5,14:bottomright=1,15", "4x4", "2",
              "-chnames", "A,Z", "-fill:color=0,1e38", "2x1+1+2", "-o", az)
    _oiiotool(az, "-deepen", "-o", tmp_path / "oiio.exr")
    ref = read_deep(str(tmp_path / "oiio.exr"))
    proc = run_rgbaz("deepen", str(az), "-o", str(tmp_path / "rgbaz.exr"))
    assert proc.returncode == 0, proc.stderr
    got = read_deep(str(tmp_path / "rgbaz.exr"))
    assert np.diff(got.offsets).tolist() == np.diff(ref.offsets).tolist()
    assert np.diff(got.offsets).reshape(4, 4)[2].tolist() == [1, 0, 0, 1]  # the box: no samples
    np.testing.assert_array_equal(got.z, ref.z)
    np.testing.assert_array_equal(got.rgba, ref.rgba)  # R, G, B absent in both: 0


# --------------------------------------------------------------------------- recolor

@settings(max_examples=100, deadline=None)
@given(st.lists(pixel_lists, min_size=4, max_size=4),
       st.lists(st.tuples(st.floats(0, 2, width=32), st.floats(0, 1, width=32)), min_size=4, max_size=4),
       st.booleans())
def test_recolor_matches_naive_and_flattens_to_the_flat_colour(pixels, flat_px, target):
    w = Window(0, 0, 1, 1)
    d = make_deep(pixels, w)
    flat = Layer.from_arrays(np.array([[c, c / 2, 0.25, a] for c, a in flat_px], np.float32).reshape(2, 2, 4))
    out = ho.recolor(d, flat, target_alpha=target)
    t = od.tidy(d)
    ref = [nh.recolor_pixel(nd.pixel_samples(t, p), flat.rgba.reshape(4, 4)[p].astype(np.float64).tolist(), target)
           for p in range(4)]
    _check_samples(out, ref, atol=1e-5)
    back = od.flatten(out)
    for p in range(4):
        y, x = divmod(p, 2)
        if not ref[p]:
            continue
        np.testing.assert_allclose(back.rgba[y, x, :3], flat.rgba[y, x, :3], atol=2e-5, rtol=1e-5)
        if target:
            assert back.rgba[y, x, 3] == pytest.approx(flat.rgba[y, x, 3], abs=2e-5)
        else:
            assert back.rgba[y, x, 3] == pytest.approx(od.flatten(d).rgba[y, x, 3], abs=2e-6)


def test_recolor_warns_of_colour_without_samples(tmp_path):
    from rgbaz.io import write_deep, write_layer

    d = make_deep([[(1, 1, (0, 0, 0), 0.5)], []], Window(0, 0, 1, 0))
    write_deep(d, str(tmp_path / "d.exr"))
    write_layer(Layer.from_arrays(np.full((1, 2, 4), 0.5, np.float32)), str(tmp_path / "f.exr"))
    said = []
    out = ho.recolor_files(str(tmp_path / "d.exr"), str(tmp_path / "f.exr"), warn=said.append)
    assert out.rgba[0].tolist() == [0.5, 0.5, 0.5, 0.5]
    assert said and "1 pixel" in said[0]


# --------------------------------------------------------------------------- the Weta files

WETA = ("Balls", "Leaves", "Trunks")


@pytest.fixture(scope="module")
def weta():
    from rgbaz.io import read_deep

    return {n: read_deep(str(exr_images("v2", "LowResLeftView", f"{n}.exr"))) for n in WETA}


@pytest.mark.slow
def test_holdout_identity_on_the_weta_files(weta):
    """flatten(holdout(X, others)) summed over X = flatten(merge(all)), to half precision."""
    layers = list(weta.values())
    merged = od.flatten(od.merge(layers))
    win = merged.data_window
    for pair in ((0, 1), (1, 2), (0, 2)):
        a, b = layers[pair[0]], layers[pair[1]]
        m = od.flatten(od.merge([a, b]))
        s = _padded(ho.holdout(a, [b], flat=True), m.data_window) + _padded(ho.holdout(b, [a], flat=True),
                                                                           m.data_window)
        np.testing.assert_allclose(s, _padded(m, m.data_window), atol=HALF_TOL, rtol=0)
    s = sum(_padded(ho.holdout(x, [y for y in layers if y is not x], flat=True), win) for x in layers)
    np.testing.assert_allclose(s, _padded(merged, win), atol=HALF_TOL, rtol=0)


@pytest.mark.slow
@pytest.mark.parametrize("a,b", [("Balls", "Leaves"), ("Leaves", "Trunks"), ("Trunks", "Balls")])
def test_frontier_equals_oiiotool_deepholdout(weta, tmp_path, a, b):
    from rgbaz.io import read_deep

    pa, pb = (exr_images("v2", "LowResLeftView", f"{n}.exr") for n in (a, b))
    _oiiotool(pa, pb, "--deepholdout", "-o", tmp_path / "oiio.exr")
    ref = read_deep(str(tmp_path / "oiio.exr"))
    proc = run_rgbaz("holdout", str(pa), str(pb), "--frontier", "-o", str(tmp_path / "rgbaz.exr"))
    assert proc.returncode == 0, proc.stderr
    got = read_deep(str(tmp_path / "rgbaz.exr"))
    assert got.data_window == ref.data_window
    assert np.array_equal(got.offsets, ref.offsets)
    np.testing.assert_array_equal(got.z, ref.z)
    np.testing.assert_array_equal(got.rgba, ref.rgba)
    assert 0 < got.total_samples < weta[a].total_samples


# --------------------------------------------------------------------------- command line and shots

@pytest.mark.slow
def test_cli_holdout_deepen_recolor_in_a_shot(tmp_path):
    """Frame patterns: each command runs per frame, with a static holdout read once."""
    from rgbaz.io import read, read_deep, write_deep, write_layer

    for f in (1, 2):
        write_layer(Layer.from_arrays(np.full((2, 2, 4), 0.25 * f, np.float32), z=np.full((2, 2), 3.0)),
                    str(tmp_path / f"flat.{f:04d}.exr"))
    write_deep(make_deep([[(1, 1, (0, 0, 0), 0.5)]] * 4, Window(0, 0, 1, 1)), str(tmp_path / "hold.exr"))
    steps = [("deepen", "flat.####.exr", "-o", "deep.####.exr"),
             ("holdout", "deep.####.exr", "hold.exr", "-o", "held.####.exr"),
             ("holdout", "deep.####.exr", "hold.exr", "--flatten", "-o", "heldflat.####.exr"),
             ("recolor", "held.####.exr", "flat.####.exr", "-o", "rc.####.exr")]
    for step in steps:
        proc = run_rgbaz(*step, cwd=tmp_path)
        assert proc.returncode == 0, (step, proc.stderr)
    for f in (1, 2):
        held = read_deep(str(tmp_path / f"held.{f:04d}.exr"))
        assert held.rgba[0].tolist() == pytest.approx([0.125 * f] * 4)
        flat = read(str(tmp_path / f"heldflat.{f:04d}.exr"))
        assert flat.rgba[0, 0].astype(float).tolist() == pytest.approx([0.125 * f] * 4)
        rc = od.flatten(read_deep(str(tmp_path / f"rc.{f:04d}.exr")))
        assert rc.rgba[0, 0, :3].astype(float).tolist() == pytest.approx([0.25 * f] * 3)


def test_cli_holdout_needs_a_holdout(tmp_path):
    proc = run_rgbaz("holdout", "a.exr", "-o", str(tmp_path / "o.exr"))
    assert proc.returncode == 2 and "at least one holdout" in proc.stderr


def test_the_library_facade(tmp_path):
    """rgbaz.holdout / deepen / recolor / diff take layers and file names, as the commands do."""
    import rgbaz
    from rgbaz.io import write_deep, write_layer

    a = make_deep([[(1, 1, (0.25, 0.25, 0.25), 0.5)]])
    b = make_deep([[(0.5, 0.5, (0, 0, 0), 0.5)]])
    write_deep(a, str(tmp_path / "a.exr"))
    write_deep(b, str(tmp_path / "b.exr"))
    for x, y in ((a, b), (str(tmp_path / "a.exr"), str(tmp_path / "b.exr"))):
        assert rgbaz.holdout(x, [y], flat=True).rgba[0, 0, 3] == pytest.approx(0.25)
        assert rgbaz.diff(x, y)["deep"]["matched"] == 1
    flat = Layer.from_arrays(np.full((1, 1, 4), 0.5, np.float32), z=np.array([[2.0]]))
    write_layer(flat, str(tmp_path / "f.exr"))
    assert rgbaz.deepen(str(tmp_path / "f.exr")).z.tolist() == [2.0]
    assert rgbaz.deepen(flat, thickness=1.0).zback.tolist() == [3.0]
    assert rgbaz.recolor(a, flat).rgba[0, :3].tolist() == [0.5, 0.5, 0.5]
