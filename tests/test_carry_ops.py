"""Every channel through blur, shadow and deep merge (docs/channels.md), against the references."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import naive_deep as nd
from rgbaz.core.model import DeepLayer, Window
from rgbaz.ops import deep as od
from test_deep_ops import make_deep, samples

BEACH = Path("/work/shared/exr-images/Beachball")
beach = pytest.mark.skipif(not (BEACH / "singlepart.0002.exr").exists(), reason="Beachball images absent")


# --------------------------------------------------------------------------- deep merge: data channels

def _with_channels(deep: DeepLayer, rng, names) -> DeepLayer:
    n = deep.total_samples
    extra, kinds = {}, {}
    for name in names:
        kind = "data" if name.startswith("N.") or name == "id" else "colour"
        v = rng.integers(1, 9, n).astype(np.float32)
        extra[name] = v if kind == "data" else (v * deep.rgba[:, 3]).astype(np.float32)
        kinds[name] = kind
    return replace(deep, extra=extra, kinds=kinds)


def _check_merge_channels(inputs, window, names):
    out = od.merge(inputs)
    data = {n for n in names if any(d.kinds.get(n) == "data" for d in inputs)}
    ref = nd.merge_images_data(inputs, window, names, data)
    counts = [len(p) for p in ref]
    assert np.diff(out.offsets).tolist() == counts
    flat = [s for p in ref for s in p]
    for j, n in enumerate(names):
        want = np.array([0.0 if s[2][3 + j] is None else s[2][3 + j] for s in flat], np.float64)
        if n in data:  # never blended: exactly one input sample's value
            np.testing.assert_array_equal(out.extra[n].astype(np.float64), want, err_msg=n)
        else:
            np.testing.assert_allclose(out.extra[n], want, rtol=1e-5, atol=1e-6, err_msg=n)
    return out


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.lists(samples(), max_size=5), min_size=4, max_size=4),
       st.lists(st.lists(samples(), max_size=5), min_size=4, max_size=4),
       st.integers(0, 2 ** 16))
def test_deep_merge_keeps_data_channels_of_the_front_sample(a_pixels, b_pixels, seed):
    rng = np.random.default_rng(seed)
    w = Window(0, 0, 1, 1)
    a = _with_channels(make_deep(a_pixels, w), rng, ["diffuse.R", "N.x", "id"])
    b = _with_channels(make_deep(b_pixels, w), rng, ["diffuse.R", "N.x"])  # b has no 'id'
    _check_merge_channels([a, b], w, ["diffuse.R", "N.x", "id"])


def test_split_and_merged_volumes_keep_their_data_values():
    # a fog slab [1, 3] (N 5) and a slab [2, 4] (N 7): the pieces [1, 2] and [2, 3] of a keep 5,
    # b's [3, 4] keeps 7, and the overlap [2, 3] merges a (first input) with b: a's 5
    a = make_deep([[(1.0, 3.0, (0.2, 0.2, 0.2), 0.5)]])
    b = make_deep([[(2.0, 4.0, (0.1, 0.1, 0.1), 0.4)]])
    a = replace(a, extra={"N.x": np.array([5.0], np.float32), "diffuse.R": np.array([.2], np.float32)},
                kinds={"N.x": "data", "diffuse.R": "colour"})
    b = replace(b, extra={"N.x": np.array([7.0], np.float32)}, kinds={"N.x": "data"})
    out = _check_merge_channels([a, b], ONE, ["N.x", "diffuse.R"])
    assert out.z.tolist() == [1.0, 2.0, 3.0]
    assert out.extra["N.x"].tolist() == [5.0, 5.0, 7.0]
    # an input without the data channel gives no value: b first, then a
    out = od.merge([replace(b, extra={}, kinds={}), a])
    assert out.extra["N.x"].tolist() == [5.0, 5.0, 0.0]


def test_a_coincident_sample_without_alpha_gives_way():
    a = make_deep([[(1.0, 1.0, (0.1, 0.0, 0.0), 0.0)]])  # glow, no alpha
    b = make_deep([[(1.0, 1.0, (0.1, 0.0, 0.0), 0.5)]])
    a = replace(a, extra={"id": np.array([3.0], np.float32)}, kinds={"id": "data"})
    b = replace(b, extra={"id": np.array([4.0], np.float32)}, kinds={"id": "data"})
    assert od.merge([a, b]).extra["id"].tolist() == [4.0]
    assert od.merge([b, a]).extra["id"].tolist() == [4.0]


def test_a_depth_like_data_channel_without_value_is_inf():
    views = dict(multiView=("right", "left"))
    a = make_deep([[(1.0, 1.0, (0.1, 0.0, 0.0), 0.5)]])
    b = make_deep([[(2.0, 2.0, (0.1, 0.0, 0.0), 0.5)]])
    a = replace(a, extra={"left.Z": np.array([3.0], np.float32)}, kinds={"left.Z": "data"}, attributes=views)
    out = od.merge([a, b])
    assert out.extra["left.Z"].tolist() == [3.0, math.inf]


ONE = Window(0, 0, 0, 0)


# --------------------------------------------------------------------------- shadow: casters and ground through

def _flat_extras(layer, rng, names):
    h, w = layer.shape
    a = layer.rgba[..., 3].astype(np.float32)
    extra, kinds = {}, {}
    for n in names:
        v = rng.integers(1, 9, (h, w)).astype(np.float32)
        kind = "data" if n.startswith("N.") else "colour"
        extra[n] = v if kind == "data" else v * a
        kinds[n] = kind
    return replace(layer, extra=extra, kinds=kinds, channel_types={**layer.channel_types})


@pytest.fixture(scope="module")
def shadow_scene():
    from naive_shadow import sphere_scene

    return sphere_scene(light=("directional", (-0.35, -1.0, -0.8)))


def test_shadow_onto_carries_the_casters_and_the_grounds_channels(shadow_scene):
    from naive_flat import naive_carry_over
    from rgbaz.ops.shadow import ShadowOptions, drop_shadow

    rng = np.random.default_rng(4)
    caster = _flat_extras(shadow_scene.caster, rng, ["diffuse.R", "N.x"])
    ground = _flat_extras(shadow_scene.ground, rng, ["diffuse.R", "N.x", "spec.R"])
    opts = ShadowOptions(light_dir=(-0.35, -1.0, -0.8))
    shadow = drop_shadow([caster], opts)
    assert not shadow.extra  # the shadow layer itself: beauty and Z only
    comp = drop_shadow([caster], opts, onto=ground)
    assert list(comp.extra) == ["diffuse.R", "N.x", "spec.R"]
    assert comp.kinds["N.x"] == "data" and comp.kinds["spec.R"] == "colour"
    assert caster.data_window == ground.data_window == shadow.data_window
    grid = [(L.rgba.astype(np.float64), L.z) for L in (caster, shadow, ground)]
    alphas = [g[0][..., 3] for g in grid]
    for n in comp.extra:
        chans = [None if n not in L.extra else L.extra[n].astype(np.float64) for L in (caster, shadow, ground)]
        ref = naive_carry_over(grid, chans, alphas, comp.kinds[n])
        np.testing.assert_allclose(comp.extra[n], ref, rtol=1e-5, atol=1e-5, err_msg=n)
    # in the shadow, away from the caster, the ground's light AOVs darken as its RGB does; N is the ground's
    dark = (shadow.rgba[..., 3] > 0.5) & (caster.rgba[..., 3] == 0)
    assert dark.sum() > 20
    s = shadow.rgba[..., 3][dark].astype(np.float64)
    np.testing.assert_allclose(comp.extra["spec.R"][dark], (1 - s) * ground.extra["spec.R"][dark], rtol=1e-5)
    np.testing.assert_array_equal(comp.extra["N.x"][dark], ground.extra["N.x"][dark])


def test_cli_shadow_onto_writes_every_channel(tmp_path, shadow_scene):
    from conftest import run_rgbaz
    from rgbaz.core.channels import ChannelRules
    from rgbaz.io.exr import read_layer, write_layer

    rng = np.random.default_rng(8)
    caster = _flat_extras(shadow_scene.caster, rng, ["diffuse.R", "N.x"])
    ground = _flat_extras(shadow_scene.ground, rng, ["spec.R", "N.x"])
    cp, gp = tmp_path / "caster.exr", tmp_path / "ground.exr"
    write_layer(caster, str(cp))
    write_layer(ground, str(gp))
    light = ["--light-dir", "-0.35,-1,-0.8"]
    p = run_rgbaz("shadow", cp, *light, "--onto", gp, "--receiver", gp, "-o", tmp_path / "comp.exr")
    assert p.returncode == 0, p.stderr
    comp = read_layer(str(tmp_path / "comp.exr"), channels=ChannelRules())
    assert sorted(comp.extra) == ["N.x", "diffuse.R", "spec.R"]
    p = run_rgbaz("shadow", cp, *light, "--onto", gp, "--channels", "none", "-o", tmp_path / "bare.exr")
    assert p.returncode == 0, p.stderr
    assert not read_layer(str(tmp_path / "bare.exr"), channels=ChannelRules()).extra
    p = run_rgbaz("shadow", cp, *light, "--receiver", gp, "-o", tmp_path / "shadow.exr")
    assert p.returncode == 0, p.stderr
    assert not read_layer(str(tmp_path / "shadow.exr"), channels=ChannelRules()).extra


@beach
@pytest.mark.slow
def test_shadow_onto_beachball_keeps_all_20_channels(tmp_path):
    from conftest import run_rgbaz
    from rgbaz.core.channels import ChannelRules
    from rgbaz.io.exr import read_layer

    a, b = (str(BEACH / f"singlepart.000{i}.exr") for i in (1, 2))
    out = tmp_path / "comp.exr"
    p = run_rgbaz("shadow", a, "--camera-fov", "40", "--camera-matrix", "1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1",
                  "--plane", "0,1,0,0.5", "--light-dir", "0.3,-1,0.2", "--onto", b, "-o", out, timeout=600)
    assert p.returncode == 0, p.stderr
    got = read_layer(str(out), channels=ChannelRules())
    src = read_layer(b, channels=ChannelRules())
    assert set(got.extra) == set(src.extra) and len(got.extra) + 5 == 20
    # where the ground is alone (no caster, no shadow) every channel is the ground's
    from rgbaz.core.model import pad_array

    caster = read_layer(a, channels=ChannelRules())
    fa = pad_array(caster.rgba[..., 3].astype(np.float32), caster.data_window, got.data_window, 0.0)
    # the left view: the caster is elsewhere in it (its own left.A)
    fa = np.maximum(fa, pad_array(caster.extra["left.A"], caster.data_window, got.data_window, 0.0))
    ga = pad_array(src.rgba[..., 3].astype(np.float32), src.data_window, got.data_window, 0.0)
    grgb = pad_array(src.rgba[..., :3].astype(np.float32), src.data_window, got.data_window, 0.0)
    unshadowed = np.all(got.rgba[..., :3].astype(np.float32) == grgb, axis=-1) & (grgb.sum(axis=-1) > 0)
    alone = (fa == 0) & (ga > 0) & unshadowed
    assert alone.sum() > 1000
    for n in ("forward.right.u", "left.R", "disparityL.x"):
        ref = pad_array(src.extra[n], src.data_window, got.data_window, 0.0)
        if got.kinds[n] == "data":
            np.testing.assert_array_equal(got.extra[n][alone], ref[alone], err_msg=n)
        else:  # a shadow too faint to change the half RGB may still darken a channel by an ulp
            np.testing.assert_allclose(got.extra[n][alone], ref[alone], atol=1e-3, err_msg=n)


# --------------------------------------------------------------------------- blur: sub-frame accumulation

def _blur_extras(layer, rng, own_alpha=False, drop=()):
    """Channels on a sub-frame: diffuse.R (colour, premultiplied by the beauty A or its own
    diffuse.A), copy.R (= R), N.x and id (data)."""
    h, w = layer.shape
    a = layer.rgba[..., 3].astype(np.float32)
    extra = {"copy.R": layer.rgba[..., 0].astype(np.float32),
             "N.x": rng.integers(1, 99, (h, w)).astype(np.float32),
             "id": rng.integers(1, 99, (h, w)).astype(np.uint32)}
    if own_alpha:
        extra["diffuse.A"] = (a * rng.random((h, w))).astype(np.float32)
        extra["diffuse.R"] = (extra["diffuse.A"] * rng.random((h, w))).astype(np.float32)
    else:
        extra["diffuse.R"] = (a * rng.random((h, w))).astype(np.float32)
    for n in drop:
        extra.pop(n)
    types = {**{c: "float" for c in "RGBA"}, "Z": "float", "id": "uint",
             **{n: "float" for n in extra if n != "id"}}
    return replace(layer, extra=extra, channel_types=types)


def _subframe_case(tmp_path, seed, n=5, static=False, own_alpha=False):
    from test_blur import random_layer, random_windows
    from rgbaz.io.exr import write_layer

    rng = np.random.default_rng(seed)
    layers = [_blur_extras(random_layer(rng, w), rng, own_alpha=own_alpha, drop=("N.x",) if k == 1 else ())
              for k, w in enumerate(random_windows(rng, n))]
    files = []
    for k, L in enumerate(layers):
        files.append(str(tmp_path / f"sub.{k + 1:04d}.exr"))
        write_layer(L, files[-1])
    sfile = None
    if static:
        s = random_layer(rng, Window(-3, -2, 31, 23))
        s = _blur_extras(s, rng, own_alpha=own_alpha, drop=("id",))
        s.extra["spec.R"] = (s.rgba[..., 3] * 0.5).astype(np.float32)  # only the static layer has it
        s.channel_types["spec.R"] = "float"
        sfile = str(tmp_path / "static.exr")
        write_layer(s, sfile)
    return files, sfile


@pytest.mark.parametrize("shape", ["box", "tent"])
@pytest.mark.parametrize("static_op", [None, "over", "under", "zmin"])
def test_subframe_channels_against_naive(tmp_path, shape, static_op):
    import naive_blur as nb
    from rgbaz.core.channels import ChannelRules
    from rgbaz.io.exr import read_layer
    from rgbaz.ops.blur import Shutter, blur_subframes

    files, sfile = _subframe_case(tmp_path, 3 + len(shape), static=static_op is not None,
                                  own_alpha=static_op in (None, "over"))
    rules = dict(channels=ChannelRules())
    shutter = Shutter(-0.5, 0.5, shape)
    times = shutter.slice_times(len(files))
    weights = shutter.weights(times)
    res = blur_subframes(files, shutter=shutter, static=sfile, static_op=static_op or "auto",
                         read_options=rules, analyse=False)
    out = res.layer
    layers = [read_layer(f, **rules) for f in files]
    static = read_layer(sfile, **rules) if sfile else None
    names = {"copy.R", "diffuse.R", "N.x", "id"} | ({"spec.R"} if static else set()) | \
        ({"diffuse.A"} if "diffuse.A" in layers[0].extra else set())
    assert set(out.extra) == names
    assert out.kinds["N.x"] == out.kinds["id"] == "data" and out.kinds["diffuse.R"] == "colour"
    assert out.channel_types["id"] == "uint" and out.extra["id"].dtype == np.uint32
    for n in names:
        alpha = "diffuse.A" if n.startswith("diffuse.") and "diffuse.A" in names else None
        want, win = nb.accumulate_channel(layers, weights, times, shutter.centre, n, out.kinds[n], alpha=alpha,
                                          static=static, static_op=static_op or "over")
        assert out.data_window == win
        if out.kinds[n] == "data":
            np.testing.assert_array_equal(out.extra[n].astype(np.float64), want, err_msg=n)
        else:
            np.testing.assert_allclose(out.extra[n], want, rtol=1e-5, atol=1e-6, err_msg=n)
    # a copy of R blurs as R (the same weights, the same static layer, the same NaN rule)
    np.testing.assert_allclose(out.extra["copy.R"], out.rgba[..., 0], rtol=1e-5, atol=1e-6)


def test_subframe_nan_colour_is_left_out_of_the_channels_too(tmp_path):
    from test_blur import random_layer
    from rgbaz.core.channels import ChannelRules
    from rgbaz.io.exr import write_layer
    from rgbaz.ops.blur import blur_subframes

    rng = np.random.default_rng(9)
    w = Window(0, 0, 7, 5)
    layers = [_blur_extras(random_layer(rng, w, nan=6 if k == 2 else 0), rng) for k in range(4)]
    files = []
    for k, L in enumerate(layers):
        files.append(str(tmp_path / f"n.{k}.exr"))
        write_layer(L, files[-1])
    out = blur_subframes(files, read_options=dict(channels=ChannelRules()), analyse=False).layer
    np.testing.assert_allclose(out.extra["copy.R"], out.rgba[..., 0], rtol=1e-5, atol=1e-6)
    # the centre of a 4-sub-frame box shutter is between sub-frames 1 and 2: 1 first, then 2
    a = [L.rgba[..., 3] for L in layers]
    bad2 = np.isnan(layers[2].rgba).any(axis=-1)
    want = np.where(a[1] != 0, layers[1].extra["N.x"],
                    np.where((a[2] != 0) & ~bad2, layers[2].extra["N.x"],
                             np.where(a[0] != 0, layers[0].extra["N.x"],
                                      np.where(a[3] != 0, layers[3].extra["N.x"], 0))))
    np.testing.assert_array_equal(out.extra["N.x"], want)


@beach
@pytest.mark.slow
def test_cli_blur_beachball_keeps_all_20_channels(tmp_path):
    from conftest import run_rgbaz
    from rgbaz.core.channels import ChannelRules
    from rgbaz.core.model import pad_array
    from rgbaz.io.exr import read_layer

    files = [str(BEACH / f"singlepart.000{i}.exr") for i in (1, 2, 3, 4)]
    out = tmp_path / "blur.exr"
    p = run_rgbaz("blur", *files, "--no-strobe-check", "-o", out, timeout=600)
    assert p.returncode == 0, p.stderr
    got = read_layer(str(out), channels=ChannelRules())
    subs = [read_layer(f, channels=ChannelRules()) for f in files]
    assert set(got.extra) == set(subs[0].extra) and len(got.extra) + 5 == 20
    win = got.data_window

    def on(layer, n):
        return pad_array(layer.extra[n].astype(np.float64), layer.data_window, win, 0.0)

    # colour-like (the left view, with left.A): the mean, as RGB with a box shutter
    want = sum(on(s, "left.R") for s in subs) / 4
    np.testing.assert_allclose(got.extra["left.R"], want, atol=2e-3)
    # data: never averaged; the centre of 4 sub-frames lies between the second and third: the second
    a1 = pad_array(subs[1].rgba[..., 3].astype(np.float32), subs[1].data_window, win, 0.0)
    seen = a1 != 0
    assert seen.sum() > 1000
    np.testing.assert_array_equal(got.extra["forward.right.u"][seen], on(subs[1], "forward.right.u")[seen])
    p = run_rgbaz("blur", *files, "--no-strobe-check", "--channels", "none", "-o", tmp_path / "bare.exr")
    assert p.returncode == 0, p.stderr
    assert not read_layer(str(tmp_path / "bare.exr"), channels=ChannelRules()).extra


# --------------------------------------------------------------------------- blur: vector blur

def _vector_case(seed, static_mode=0, own_alpha=False):
    from rgbaz.core.model import Layer

    rng = np.random.default_rng(seed)
    win = Window(int(rng.integers(0, 5)), int(rng.integers(0, 5)), 0, 0)
    win = Window(win.x0, win.y0, win.x0 + int(rng.integers(2, 9)), win.y0 + int(rng.integers(2, 7)))
    h, w = win.shape
    a = rng.choice([0.0, 0.5, 1.0], size=(h, w))
    rgba = np.concatenate([rng.random((h, w, 3)) * a[..., None], a[..., None]], -1).astype(np.float32)
    z = rng.choice([1.0, 2.0, 3.0], size=(h, w)).astype(np.float32)  # ties exercise the stable order
    u = (rng.random((h, w)) * 8 - 4).astype(np.float32)
    v = (rng.random((h, w)) * 6 - 3).astype(np.float32)
    extra = {"copy.R": rgba[..., 0].copy(), "copy.A": rgba[..., 3].copy(),
             "N.x": rng.integers(1, 99, (h, w)).astype(np.float32)}
    kinds = {"copy.R": "colour", "copy.A": "colour", "N.x": "data"}
    if own_alpha:
        extra["diffuse.A"] = (a * rng.random((h, w))).astype(np.float32)
        extra["diffuse.R"] = (extra["diffuse.A"] * rng.random((h, w))).astype(np.float32)
        kinds.update({"diffuse.A": "colour", "diffuse.R": "colour"})
    display = Window(0, 0, 31, 23)
    layer = Layer(rgba=rgba, z=z, data_window=win, display_window=display, extra=extra, kinds=kinds)
    static = None
    if static_mode:
        sw = Window(0, 0, 12, 10)
        sa = rng.random(sw.shape).astype(np.float32)
        srgba = np.concatenate([0.5 * sa[..., None].repeat(3, -1), sa[..., None]], -1).astype(np.float32)
        static = Layer(rgba=srgba, z=rng.choice([1.5, 2.5], size=sw.shape).astype(np.float32),
                       data_window=sw, display_window=display,
                       extra={"copy.R": srgba[..., 0].copy(), "copy.A": srgba[..., 3].copy(),
                              "N.x": rng.integers(100, 199, sw.shape).astype(np.float32)},
                       kinds={"copy.R": "colour", "copy.A": "colour", "N.x": "data"})
    return layer, u, v, static


def _vector_run(layer, u, v, static, static_op, samples, fill=True, edges=True):
    from rgbaz.ops.blur import Shutter, _vector_blur, front_footprints
    from rgbaz.ops.carry_blur import vector_carry

    shutter = Shutter(-0.5, 0.5, "tent")
    bare = replace(layer, extra={})

    def run(proxies):
        return _vector_blur(bare, u, v, shutter=shutter, samples=samples, static=static, static_op=static_op,
                            fill_holes=fill, edges=edges, proxies=proxies)

    def fronts(live, out_w):
        return front_footprints(bare, u, v, live, out_w, shutter=shutter, samples=samples, edges=edges)

    times = shutter.slice_times(samples)
    out, _ = vector_carry(layer, run, fronts, static=static)
    return out, times, shutter.weights(times)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2 ** 31), samples=st.integers(1, 6), static_mode=st.sampled_from([0, 1, 2]),
       fill=st.booleans())
def test_vector_blur_channels_against_naive(seed, samples, static_mode, fill):
    import naive_blur as nb

    layer, u, v, static = _vector_case(seed, static_mode, own_alpha=static_mode == 0)
    op = "zmin" if static_mode == 2 else "over"
    out, times, weights = _vector_run(layer, u, v, static, op, samples, fill=fill)
    # colour-like: a copy of R and of A are smeared exactly as R and A (the same kernel, the same weights)
    np.testing.assert_array_equal(out.extra["copy.R"], out.rgba[..., 0].astype(np.float32))
    np.testing.assert_array_equal(out.extra["copy.A"], out.rgba[..., 3].astype(np.float32))
    # data: the front-most footprint's value, never a blend
    want = nb.vector_front_value(layer, u, v, times, weights, "N.x", out.data_window, static=static, static_op=op,
                                 spacing=1.0 / samples)
    np.testing.assert_array_equal(out.extra["N.x"], want.astype(np.float32))
    if static_mode == 0:
        # a channel with its own alpha smears as RGB would with that alpha (and the same footprints: the
        # beauty's edges decide them, so compare box footprints)
        from rgbaz.core.model import Layer

        out, _, _ = _vector_run(layer, u, v, None, op, samples, fill=fill, edges=False)
        from rgbaz.ops.blur import Shutter, vector_blur

        own = layer.extra["diffuse.A"]
        ne = np.any(layer.rgba != 0, axis=-1)
        proxy = np.stack([layer.extra["diffuse.R"], np.zeros_like(own), ne.astype(np.float32), own], -1)
        proxy[~ne] = 0
        proxy[..., 2] = ne
        ref, _ = vector_blur(Layer(rgba=proxy, z=layer.z, data_window=layer.data_window,
                                   display_window=layer.display_window), u, v,
                             shutter=Shutter(-0.5, 0.5, "tent"), samples=samples, fill_holes=fill, edges=False)
        np.testing.assert_array_equal(out.extra["diffuse.R"], ref.rgba[..., 0])
        np.testing.assert_array_equal(out.extra["diffuse.A"], ref.rgba[..., 3])


def test_zero_vectors_leave_every_channel_unchanged():
    layer, u, v, _ = _vector_case(5)
    out, _, _ = _vector_run(layer, 0 * u, 0 * v, None, "over", 4)
    assert out.data_window == layer.data_window
    for n in layer.extra:
        want = layer.extra[n]
        if out.kinds[n] == "data":  # where nothing covers the pixel there is no value
            want = np.where(layer.rgba[..., 3] != 0, want, 0)
        np.testing.assert_allclose(out.extra[n], want, atol=1e-6, err_msg=n)


@beach
@pytest.mark.slow
def test_cli_vector_blur_beachball_keeps_all_20_channels(tmp_path):
    from conftest import run_rgbaz
    from rgbaz.core.channels import ChannelRules
    from rgbaz.io.exr import read_layer

    src = str(BEACH / "singlepart.0001.exr")
    out = tmp_path / "vb.exr"
    p = run_rgbaz("blur", "--vectors", "forward.right", "--samples", "4", src, "-o", out, timeout=600)
    assert p.returncode == 0, p.stderr
    got = read_layer(str(out), channels=ChannelRules())
    s = read_layer(src, channels=ChannelRules())
    assert set(got.extra) == set(s.extra) and len(got.extra) + 5 == 20
    for n in ("disparityL.x", "forward.right.u", "left.Z"):  # data: values of the frame, never blends
        vals = set(np.unique(got.extra[n]).tolist())
        assert vals <= set(np.unique(s.extra[n]).tolist()) | {0.0, math.inf}, n
    p = run_rgbaz("blur", "--vectors", "forward.right", "--samples", "4", src, "--channels", "none",
                  "-o", tmp_path / "bare.exr", timeout=600)
    assert p.returncode == 0, p.stderr
    assert not read_layer(str(tmp_path / "bare.exr"), channels=ChannelRules()).extra


def test_cli_deep_merge_keeps_data_channels_unblended(tmp_path):
    from conftest import run_rgbaz
    from rgbaz.core.channels import ChannelRules
    from rgbaz.io import read_deep, write_deep

    # two fog slabs overlapping in [2, 3] on one pixel, each with a normal and a light AOV
    a = make_deep([[(1.0, 3.0, (0.2, 0.2, 0.2), 0.5)], [(1.0, 1.0, (0.1, 0.1, 0.1), 0.5)]], Window(0, 0, 1, 0))
    b = make_deep([[(2.0, 4.0, (0.1, 0.1, 0.1), 0.4)], [(1.0, 1.0, (0.3, 0.0, 0.0), 0.5)]], Window(0, 0, 1, 0))
    a = replace(a, extra={"N.x": np.array([5.0, 1.0], np.float32), "diffuse.R": np.array([.2, .1], np.float32)},
                channel_types={**a.channel_types, "N.x": "float", "diffuse.R": "float"})
    b = replace(b, extra={"N.x": np.array([7.0, 2.0], np.float32), "diffuse.R": np.array([.1, .3], np.float32)},
                channel_types={**b.channel_types, "N.x": "float", "diffuse.R": "float"})
    pa, pb, out = tmp_path / "a.exr", tmp_path / "b.exr", tmp_path / "m.exr"
    write_deep(a, str(pa))
    write_deep(b, str(pb))
    p = run_rgbaz("merge", pa, pb, "-o", out)
    assert p.returncode == 0, p.stderr
    m = read_deep(str(out), channels=ChannelRules())
    assert m.kinds["N.x"] == "data"
    # pixel 0: a's [1, 2], the merged [2, 3] (a first: a's normal), b's [3, 4]; pixel 1: coincident
    # points, a first
    assert m.extra["N.x"].tolist() == [5.0, 5.0, 7.0, 1.0]
    ref = od.merge([read_deep(str(pa), channels=ChannelRules()), read_deep(str(pb), channels=ChannelRules())])
    np.testing.assert_allclose(m.extra["diffuse.R"], ref.extra["diffuse.R"], rtol=1e-6)
    assert 0.1 < m.extra["diffuse.R"][1] < 0.2 + 0.1  # colour-like: merged by the deep rules


def test_flattened_data_channel_skips_an_input_without_it():
    from rgbaz.core.model import Layer

    deep = make_deep([[(2.0, 2.0, (0.1, 0.0, 0.0), 0.5)], [(2.0, 2.0, (0.1, 0.0, 0.0), 0.5)]], Window(0, 0, 1, 0))
    deep = replace(deep, extra={"N.x": np.array([7.0, 8.0], np.float32)}, kinds={"N.x": "data"})
    # a flat layer in front (Z 1) on pixel 0, without N: the deep sample behind it gives N there
    flat = Layer.from_arrays(np.array([[[.5, 0, 0, .5], [0, 0, 0, 0]]], np.float32), z=np.array([[1.0, 1.0]]))
    out = od.merge_flatten([flat, deep])
    assert out.extra["N.x"][0].tolist() == [7.0, 8.0]
    merged = od.merge([flat, deep])
    # per sample: the flat layer's own sample has no N (0), the deep ones keep theirs
    assert merged.extra["N.x"].tolist() == [0.0, 7.0, 8.0]


@beach
@pytest.mark.slow
def test_cli_blur_of_a_multipart_stereo_file_equals_the_single_part_route(tmp_path):
    """A multi-part multi-view sub-frame is read whole (every part, on the union of their windows):
    the accumulator's window comes from every part's header, so the blur equals the single-part one."""
    from conftest import run_rgbaz
    from rgbaz.core.channels import ChannelRules
    from rgbaz.io.exr import read_layer

    mp, sp = tmp_path / "mp.exr", tmp_path / "sp.exr"
    p = run_rgbaz("blur", BEACH / "multipart.0001.exr", BEACH / "singlepart.0002.exr", "--no-strobe-check",
                  "-o", mp, timeout=600)
    assert p.returncode == 0 and not p.stderr, p.stderr
    p = run_rgbaz("blur", BEACH / "singlepart.0001.exr", BEACH / "singlepart.0002.exr", "--no-strobe-check",
                  "-o", sp, timeout=600)
    assert p.returncode == 0, p.stderr
    a, b = read_layer(str(mp), channels=ChannelRules()), read_layer(str(sp), channels=ChannelRules())
    assert a.data_window == b.data_window and set(a.extra) == set(b.extra) and len(a.extra) == 15
    np.testing.assert_array_equal(a.rgba, b.rgba)
    np.testing.assert_array_equal(a.z, b.z)
    for n in a.extra:
        np.testing.assert_array_equal(a.extra[n], b.extra[n], err_msg=n)
