"""Deep tidy / merge / flatten kernels against the slow reference in naive_deep.py."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import naive_deep as nd
from conftest import TOL
from rgbaz.core.errors import InputError, UsageError
from rgbaz.kernels import deep as kd
from rgbaz.core.model import DeepLayer, Layer, Window
from rgbaz.ops import deep as od

ONE_MINUS_ULP = float(np.nextafter(np.float32(1), np.float32(0)))


ONE_PIXEL = Window(0, 0, 0, 0)


def make_deep(pixels, window=ONE_PIXEL, zback=True, extra=None, types=None):
    """DeepLayer from per-pixel lists of (z, zb, (r, g, b), a)."""
    counts = [len(p) for p in pixels]
    assert len(counts) == window.width * window.height
    offsets = np.zeros(len(counts) + 1, np.int64)
    offsets[1:] = np.cumsum(counts)
    flat = [s for p in pixels for s in p]
    rgba = np.array([list(s[2]) + [s[3]] for s in flat], np.float32).reshape(-1, 4)
    z = np.array([s[0] for s in flat], np.float32)
    zb = np.array([s[1] for s in flat], np.float32)
    return DeepLayer(offsets=offsets, rgba=rgba, z=z, zback=zb, data_window=window, display_window=window,
                     has_zback=zback, extra=extra or {},
                     channel_types=types or {c: "float" for c in "RGBA"})


def check_against_naive(out: DeepLayer, inputs, window):
    ref = nd.merge_images(inputs, window)
    counts, z, zb, rgba = nd.as_arrays(ref)
    assert np.array_equal(np.diff(out.offsets), counts)
    assert np.array_equal(out.z.astype(np.float64), z)
    assert np.array_equal(out.zback.astype(np.float64), zb)
    np.testing.assert_allclose(out.rgba, rgba, atol=TOL, rtol=1e-5)
    assert out.tidy
    return ref


# --------------------------------------------------------------------------- formulas

ALPHAS = [0.0, 1e-45, 1e-40, 1e-30, 1e-12, 1e-7, 0.001, 0.25, 0.5, 0.9, 0.999, ONE_MINUS_ULP, 1.0]


@pytest.mark.parametrize("a", ALPHAS)
@pytest.mark.parametrize("x", [0.0, 1e-6, 0.1, 0.5, 0.9, 1.0])
def test_split_fraction_matches_openexr_split(a, x):
    # kernel: one fraction x; reference: OpenEXR's splitVolumeSample on [0, 1] at x
    c = 0.6 * a if a > 0 else 0.3  # premultiplied colour; glow when a == 0
    af, cf, ab, cb = nd.split_volume(a, c, 0.0, 1.0, x)
    pa, pc = kd.split_fraction(a, c, x)
    assert pa == pytest.approx(af, rel=1e-12, abs=1e-300)
    assert pc == pytest.approx(cf, rel=1e-12, abs=1e-300)
    qa, qc = kd.split_fraction(a, c, 1.0 - x)
    assert qa == pytest.approx(ab, rel=1e-9, abs=1e-300)
    assert qc == pytest.approx(cb, rel=1e-9, abs=1e-300)
    # the two parts composite back to the whole sample (front over back)
    if a < 1.0:
        assert pa + (1 - pa) * qa == pytest.approx(a, rel=1e-9, abs=1e-300)
        assert pc + (1 - pa) * qc == pytest.approx(c, rel=1e-9, abs=1e-300)


def test_split_tiny_alpha_keeps_precision():
    # 1 - (1-a)**x evaluated naively is 0 for a below float epsilon; the log1p/expm1 form is not
    a, x = 1e-12, 0.25
    pa, pc = kd.split_fraction(a, 0.5e-12, x)
    assert pa == pytest.approx(a * x, rel=1e-9, abs=0)
    assert pc == pytest.approx(0.5e-12 * x, rel=1e-9, abs=0)
    naive = 1 - (1 - a) ** x
    assert abs(naive - a * x) > 1e-6 * a * x  # why the stable form is needed


@pytest.mark.parametrize("a1", ALPHAS)
@pytest.mark.parametrize("a2", [0.0, 1e-40, 0.3, ONE_MINUS_ULP, 1.0])
def test_merge_colour_matches_openexr(a1, a2):
    c1, c2 = 0.7 * a1 + 0.01, 0.2 * a2 + 0.02
    am, cm = nd.merge_pair(a1, c1, a2, c2)
    got = kd.merge_colour(a1, c1, a2, c2)
    assert got == pytest.approx(cm, rel=1e-12, abs=1e-300)
    assert math.isfinite(got)


def test_merge_of_two_halves_restores_the_whole():
    # splitting a volume into two coincident halves (same depth range) and merging them is the whole
    a, c = 0.6, 0.3
    ah, ch = kd.split_fraction(a, c, 0.5)
    am, cm = nd.merge_pair(ah, ch, ah, ch)
    assert am == pytest.approx(a, rel=1e-12)
    assert cm == pytest.approx(c, rel=1e-12)
    assert kd.merge_colour(ah, ch, ah, ch) == pytest.approx(c, rel=1e-12)


# --------------------------------------------------------------------------- tidy vs naive

Z_CHOICES = [0.0, 0.5, 1.0, 2.0, 3.0, 7.25]


@st.composite
def samples(draw):
    z = draw(st.one_of(st.sampled_from(Z_CHOICES), st.floats(0, 8, width=32)))
    kind = draw(st.sampled_from(["point", "zero", "thin", "thick", "inf"]))
    if kind == "point":
        zb = z
    elif kind == "zero":
        zb = z  # a zero-thickness volume is a point
    elif kind == "thin":
        zb = z + draw(st.sampled_from([0.25, 0.5, 1.0, 2.0]))
    elif kind == "thick":
        zb = z + draw(st.floats(0.0625, 6, width=32))
    else:
        zb = math.inf
    a = draw(st.one_of(st.sampled_from(ALPHAS), st.floats(0, 1, width=32)))
    k = draw(st.floats(0, 1, width=32))
    glow = draw(st.booleans()) and a == 0.0
    rgb = (k * a + (0.1 if glow else 0.0), 0.5 * a, (1 - k) * a)
    return (float(np.float32(z)), float(np.float32(zb)), rgb, float(np.float32(a)))


pixel_lists = st.lists(samples(), min_size=0, max_size=6)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(pixel_lists, min_size=6, max_size=6), st.lists(pixel_lists, min_size=6, max_size=6))
def test_merge_matches_naive_random(a_pixels, b_pixels):
    w = Window(0, 0, 2, 1)
    a, b = make_deep(a_pixels, w), make_deep(b_pixels, w)
    out = od.merge([a, b])
    check_against_naive(out, [a, b], w)


@settings(max_examples=80, deadline=None)
@given(st.lists(pixel_lists, min_size=4, max_size=4), st.sampled_from(od.Z_RULES))
def test_flatten_matches_naive_random(pixels, z_rule):
    w = Window(0, 0, 1, 1)
    d = make_deep(pixels, w)
    flat = od.flatten(d, z_rule=z_rule)
    for p, ref in enumerate(nd.merge_images([d], w)):
        # the tidy deep image in between holds float32 samples, like a DeepLayer
        ref = [(z, zb, [float(np.float32(c)) for c in cols], float(np.float32(a))) for z, zb, cols, a in ref]
        cols, A, z = nd.flatten_pixel(ref, z_rule)
        y, x = divmod(p, 2)
        np.testing.assert_allclose(flat.rgba[y, x, :3], cols[:3], atol=TOL, rtol=1e-5)
        assert flat.rgba[y, x, 3] == pytest.approx(A, abs=TOL, rel=1e-5)
        assert flat.z[y, x] == pytest.approx(np.float32(z), rel=1e-6) or (math.isinf(z) and math.isinf(flat.z[y, x]))


HARD_PIXELS = {
    "alpha 0 glow volume split by a point": [(0, 4, (0.2, 0.1, 0.0), 0.0), (1, 1, (0.5, 0.5, 0.5), 0.5)],
    "opaque volume hides the point inside it": [(0, 4, (0.3, 0.2, 0.1), 1.0), (2, 2, (1, 1, 1), 1.0)],
    "alpha just below 1": [(0, 2, (0.5, 0.5, 0.5), ONE_MINUS_ULP), (1, 3, (0.2, 0.2, 0.2), ONE_MINUS_ULP)],
    "tiny alpha": [(0, 2, (1e-40, 1e-40, 0), 1e-40), (1, 1, (0, 1e-30, 0), 1e-30)],
    "zero-thickness volume is a point": [(1, 1, (0.1, 0.1, 0.1), 0.5), (1, 1, (0.2, 0.2, 0.2), 0.5)],
    "unsorted overlapping volumes": [(3, 6, (0.1, 0, 0), 0.4), (0, 4, (0, 0.2, 0), 0.3), (2, 5, (0, 0, 0.3), 0.6)],
    "identical Z ties": [(2, 2, (1, 0, 0), 1.0), (2, 2, (0, 1, 0), 1.0), (2, 2, (0, 0, 1), 1.0)],
    "point at a volume's front and back": [(1, 1, (0.1, 0, 0), 0.2), (1, 3, (0, 0.3, 0), 0.5),
                                           (3, 3, (0, 0, 0.4), 0.6)],
    "infinitely deep volume": [(1, math.inf, (0.3, 0.3, 0.3), 0.6), (2, 2, (0.5, 0, 0), 0.5)],
    "nested volumes": [(0, 10, (0.1, 0.1, 0.1), 0.5), (2, 3, (0.2, 0, 0), 0.5), (2.5, 2.5, (0, 0.3, 0), 0.7)],
}


@pytest.mark.parametrize("name", list(HARD_PIXELS))
def test_tidy_hard_cases(name):
    d = make_deep([HARD_PIXELS[name]])
    out = od.tidy(d)
    check_against_naive(out, [d], d.data_window)
    assert np.all(np.isfinite(out.rgba))
    again = od.tidy(out)  # tidying is idempotent
    assert np.array_equal(again.offsets, out.offsets) and np.array_equal(again.z, out.z)
    np.testing.assert_allclose(again.rgba, out.rgba, atol=TOL)


def test_identical_z_ties_merge_in_input_order():
    # three opaque samples at one depth: OpenEXR's pairwise rule averages pairwise, so order shows
    w = Window(0, 0, 0, 0)
    ins = [make_deep([[(2, 2, c, 1.0)]]) for c in ((1, 0, 0), (0, 1, 0), (0, 0, 1))]
    out = od.merge(ins)
    assert out.total_samples == 1
    np.testing.assert_allclose(out.rgba[0], [0.25, 0.25, 0.5, 1.0])  # ((r + g) / 2 + b) / 2
    out2 = od.merge(ins[::-1])
    np.testing.assert_allclose(out2.rgba[0], [0.5, 0.25, 0.25, 1.0])
    assert out.data_window == w


def test_thick_volume_opaque_in_half_hides_everything_behind_its_front():
    # a 60-unit fog layer is stored with alpha 1 in half: alpha(z) = 1 just behind Z
    a = float(np.float16(1 - 0.5 ** 60))
    assert a == 1.0
    fog = make_deep([[(10, 70, (0.4, 0.4, 0.4), a)]], types={c: "half" for c in "RGBA"})
    plane = make_deep([[(11, 11, (1, 0, 0), 1.0)]])
    flat = od.merge_flatten([fog, plane])
    np.testing.assert_allclose(flat.rgba[0, 0].astype(np.float32), [0.4, 0.4, 0.4, 1.0], atol=1e-3)
    assert flat.z[0, 0] == 10


# --------------------------------------------------------------------------- analytic

@pytest.mark.parametrize("alpha", [0.05, 0.5, 0.9, 0.999])
@pytest.mark.parametrize("zp", [12.0, 15.5, 19.75])
def test_fog_slab_crossed_by_opaque_plane(alpha, zp):
    # fog slab from z0 to z1 (alpha, colour k per unit alpha), opaque plane at zp inside it:
    # the fog in front of the plane has alpha 1 - (1 - alpha)**x, x = (zp - z0) / (z1 - z0),
    # and colour k * that alpha; the plane shows through the rest
    z0, z1, k = 10.0, 20.0, np.array([0.8, 0.6, 0.4])
    plane_rgb = np.array([0.1, 0.7, 0.2])
    fog = make_deep([[(z0, z1, tuple(k * alpha), alpha)]])
    plane = make_deep([[(zp, zp, tuple(plane_rgb), 1.0)]], zback=False)
    flat = od.merge_flatten([fog, plane])
    # the analytic answer from the inputs as stored (float32), in float64
    a32 = float(np.float32(alpha))
    c32 = (k * alpha).astype(np.float32).astype(np.float64)
    p32 = plane_rgb.astype(np.float32).astype(np.float64)
    x = (zp - z0) / (z1 - z0)
    af = 1 - (1 - a32) ** x
    want = c32 * (af / a32) + (1 - af) * p32
    # float32 precision: the split samples and the result are each rounded to float32 once
    np.testing.assert_allclose(flat.rgba[0, 0, :3], want, rtol=3 * 2.0 ** -24, atol=2.0 ** -26)
    assert flat.rgba[0, 0, 3] == pytest.approx(1.0, abs=1e-7)
    assert flat.z[0, 0] == z0  # front rule: the fog's front
    assert od.flatten(od.merge([fog, plane]), z_rule="opaque").z[0, 0] == zp
    # the merged deep image holds the fog split at the plane
    m = od.merge([fog, plane])
    assert m.z.tolist() == [z0, zp, zp] and m.zback.tolist() == [zp, zp, z1]


def test_fog_slab_behind_and_in_front_of_semi_transparent_plane():
    fog = make_deep([[(0.0, 8.0, (0.25, 0.25, 0.25), 0.5)]])
    plane = make_deep([[(2.0, 2.0, (0.3, 0.0, 0.0), 0.5)]], zback=False)
    flat = od.merge_flatten([plane, fog])
    a1 = 1 - 0.5 ** 0.25  # fog in front of the plane
    a2 = 1 - 0.5 ** 0.75  # fog behind it
    A = a1 + (1 - a1) * 0.5
    R = 0.5 * a1 + (1 - a1) * np.float32(0.3) + (1 - A) * 0.5 * a2
    G = 0.5 * a1 + (1 - A) * 0.5 * a2
    alpha = A + (1 - A) * a2
    np.testing.assert_allclose(flat.rgba[0, 0], [R, G, G, alpha], rtol=4 * 2.0 ** -24, atol=2.0 ** -26)


# --------------------------------------------------------------------------- windows, channels, flat inputs

def test_from_flat_and_windows_union():
    flat = Layer(rgba=np.array([[[0.5, 0, 0, 0.5], [0, 0, 0, 0]]], np.float32),
                 z=np.array([[3.0, 1.0]], np.float32), data_window=Window(1, 0, 2, 0),
                 display_window=Window(0, 0, 3, 1), name="flat")
    d = od.from_flat(flat)
    assert d.offsets.tolist() == [0, 1, 1]  # the empty pixel has no sample
    deep = make_deep([[(2, 2, (0, 0.5, 0), 0.5)], [], [(1, 4, (0, 0, 0.2), 0.4)]], Window(0, 1, 2, 1))
    out = od.merge([deep, flat])
    assert out.data_window == Window(0, 0, 2, 1)
    assert out.display_window == deep.display_window
    ref = check_against_naive(out, [deep, od.from_flat(flat)], out.data_window)
    assert len(ref) == 6
    assert np.diff(out.offsets).tolist() == [0, 1, 0, 1, 0, 1]


def test_flat_without_z_is_an_input_error():
    flat = Layer(rgba=np.ones((1, 1, 4), np.float32), z=None, data_window=Window(0, 0, 0, 0),
                 display_window=Window(0, 0, 0, 0), name="noz.exr")
    with pytest.raises(InputError, match="no Z"):
        od.merge([flat])


def test_different_channel_sets_merge():
    a = make_deep([[(1, 1, (0.2, 0.2, 0.2), 0.5)]], zback=False, extra={"id": np.array([7.0], np.float32)})
    b = make_deep([[(0.5, 2, (0.1, 0.0, 0.0), 0.4)]], zback=True)
    out = od.merge([a, b])
    assert out.has_zback and list(out.extra) == ["id"]
    assert out.total_samples == 3  # b split at a's point
    ids = out.extra["id"][np.argsort(out.z, kind="stable")]
    assert ids.tolist() == [0.0, 7.0, 0.0]  # b has no 'id': 0
    flat = od.flatten(out)
    assert flat.extra["id"].shape == (1, 1)


def test_merge_keeps_half_only_when_all_inputs_are_half():
    half = {c: "half" for c in "RGBA"}
    a = make_deep([[(1, 1, (0.5, 0, 0), 0.5)]], types=half)
    b = make_deep([[(2, 2, (0, 0.5, 0), 0.5)]], types={c: "float" for c in "RGBA"})
    assert od.merge([a, a]).channel_types["R"] == "half"
    assert od.merge([a, b]).channel_types["R"] == "float"
    assert od.flatten(a).rgba.dtype == np.float16
    assert od.flatten(b).rgba.dtype == np.float32


def test_nan_and_inf_depths_never_make_nan():
    d = make_deep([[(math.nan, math.nan, (0.2, 0, 0), 0.5), (math.inf, math.inf, (0, 0.2, 0), 0.5),
                    (1, math.inf, (0, 0, 0.2), 0.5), (0, math.nan, (0.1, 0.1, 0.1), 0.1)]])
    out = od.tidy(d)
    assert np.all(np.isfinite(out.rgba)) and not np.isnan(out.z).any()
    flat = od.flatten(d, z_rule="alpha-weighted")
    assert np.all(np.isfinite(flat.rgba.astype(np.float32)))
    assert not np.isnan(flat.z).any()


def test_empty_pixels_and_empty_images():
    w = Window(0, 0, 1, 0)
    d = make_deep([[], [(1, 1, (0, 0, 0), 0.0)]], w)
    flat = od.flatten(d)
    assert np.all(flat.rgba == 0) and np.all(np.isinf(flat.z))
    e = make_deep([[]])
    assert od.merge([e, e]).total_samples == 0


def test_cull_drops_samples_behind_opacity():
    px = [(1, 1, (0.5, 0, 0), 0.5), (2, 2, (0, 0.9, 0), 0.9), (3, 3, (0, 0, 1), 1.0), (4, 4, (1, 1, 1), 1.0)]
    d = make_deep([px])
    assert od.merge([d]).total_samples == 4
    culled = od.merge([d], cull=0.9)
    assert culled.z.tolist() == [1, 2]  # 0.5 then 0.95 >= 0.9: the rest is hidden
    assert od.merge([d], cull=1.0).z.tolist() == [1, 2, 3]
    full = od.flatten(od.merge([d]))
    np.testing.assert_allclose(od.flatten(od.merge([d], cull=1.0)).rgba, full.rgba, atol=1e-7)
    with pytest.raises(UsageError):
        od.merge([d], cull=0.0)


def test_z_rules():
    d = make_deep([[(1, 1, (0, 0, 0), 0.0), (2, 4, (0.25, 0, 0), 0.5), (5, 5, (0.5, 0, 0), 1.0)]])
    assert od.flatten(d, z_rule="front").z[0, 0] == 2  # the alpha-0, colour-0 sample does not count
    assert od.flatten(d, z_rule="opaque").z[0, 0] == 5
    w1, w2 = 0.5, 0.5
    assert od.flatten(d, z_rule="alpha-weighted").z[0, 0] == pytest.approx((w1 * 3 + w2 * 5) / (w1 + w2))
    with pytest.raises(UsageError):
        od.flatten(d, z_rule="middle")


def test_merge_flatten_equals_flatten_of_merge():
    rng = np.random.default_rng(3)
    w = Window(0, 0, 7, 5)
    pixels = []
    for _ in range(w.width * w.height):
        n = rng.integers(0, 5)
        s = []
        for _ in range(n):
            z = float(rng.choice([1, 2, 3, rng.uniform(0, 5)]))
            s.append((z, z + float(rng.choice([0, 0, 1.5])), tuple(rng.uniform(0, 0.5, 3)), float(rng.uniform(0, 1))))
        pixels.append(s)
    a = make_deep(pixels, w)
    b = make_deep(pixels[::-1], w)
    mf = od.merge_flatten([a, b])
    fm = od.flatten(od.merge([a, b]))
    np.testing.assert_array_equal(mf.rgba, fm.rgba)
    np.testing.assert_array_equal(mf.z, fm.z)
