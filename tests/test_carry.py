"""Every channel through over, zmin and comp: classification, the carrying rules against the naive
references, views and oiiotool on the Beachball files (docs/channels.md)."""
from __future__ import annotations

import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import TOL
from naive_carry import proxy_comp_channels
from naive_flat import naive_carry_nearest, naive_carry_over, on_grid
from rgbaz.core.channels import ChannelRules, alpha_channel, view_of
from rgbaz.core.errors import UsageError
from rgbaz.core.model import Layer, empty_pixels, pad_array
from rgbaz.io.exr import read_layer, write_layer
from rgbaz.ops import composite as C
from test_over import random_layer

BEACH = Path(__file__).resolve().parents[2] / "shared" / "exr-images" / "Beachball"
if not BEACH.is_dir():
    BEACH = Path("/work/shared/exr-images/Beachball")


# --------------------------------------------------------------------------- classification

@pytest.mark.parametrize("name,kind", [
    ("diffuse.R", "colour"), ("specular.G", "colour"), ("emission.B", "colour"), ("sss.R", "colour"),
    ("whitebarmask.left.mask", "colour"), ("left.R", "colour"), ("mask", "colour"),
    ("N.x", "data"), ("P.X", "data"), ("Pref.z", "data"), ("uv.u", "data"), ("forward.u", "data"),
    ("forward.left.v", "data"), ("backward.u", "data"), ("motion.x", "data"), ("velocity.y", "data"),
    ("disparityL.x", "data"), ("depth.Z", "data"), ("P.Z", "data"), ("XYZ.Z", "colour"),
    ("objectId", "data"), ("crypto00.R", "data"),
    ("cryptomatte_material00.A", "data"), ("object_id.R", "data"), ("N", "data"),
])
def test_classification_by_name(name, kind):
    assert ChannelRules().kind(name) == kind


def test_classification_type_attributes_and_overrides():
    rules = ChannelRules()
    assert rules.kind("matte.R", "uint") == "data"  # uint is data, whatever the name
    assert rules.kind("left.Z", "half", {"multiView": ("right", "left")}) == "data"  # another view's depth
    assert rules.kind("foo.x", "half", {"fooType": "vector"}) == "data"
    assert rules.kind("N.x", "half", {"NType": "color"}) == "colour"
    r = ChannelRules.parse("all", data="spec*", colour="N.*")
    assert r.kind("specular.R") == "data" and r.kind("N.x") == "colour"
    with pytest.raises(UsageError, match="both"):
        ChannelRules.parse(data="N.*", colour="N.x").kind("N.x")
    assert ChannelRules.parse("none").carries("diffuse.R") is False
    assert ChannelRules.parse("diffuse.*").carries("diffuse.R")
    assert not ChannelRules.parse("diffuse.*").carries("N.x")


def test_alpha_and_view_of_a_channel():
    views = ("right", "left")
    assert view_of("R", views) == "right" and view_of("forward.left.u", views) == "left"
    assert view_of("disparityL.x", views) is None
    assert alpha_channel("diffuse.G", {"diffuse.A"}) == "diffuse.A"
    assert alpha_channel("whitebarmask.left.mask", {"left.A"}, views) == "left.A"
    assert alpha_channel("whitebarmask.right.mask", {"left.A"}, views) is None  # the beauty A


# --------------------------------------------------------------------------- against the references

def _with_extras(rng, layer, names, kinds, own_alpha=False):
    h, w = layer.shape
    a = layer.rgba[..., 3].astype(np.float32)
    extra, kd = {}, {}
    for n, k in zip(names, kinds, strict=True):
        v = rng.random((h, w)).astype(np.float32)
        extra[n] = v * a if k == "colour" else v  # colour-like is premultiplied
        kd[n] = k
    if own_alpha:
        extra["diffuse.A"] = (a * rng.random((h, w))).astype(np.float32)
        kd["diffuse.A"] = "colour"
    return replace(layer, extra=extra, kinds=kd, channel_types={**layer.channel_types})


def _grid_channel(layers, name, win, fill=0.0):
    return [None if name not in L.extra else pad_array(L.extra[name], L.data_window, win, fill).astype(np.float64)
            for L in layers]


@pytest.mark.parametrize("n,shift", [(2, 1), (2, 0), (3, 1)])  # shift 0: the two-input kernels
def test_over_carries_against_naive(n, shift):
    rng = np.random.default_rng(5 + n)
    layers = [random_layer(rng, 6, 7, np.float32, x0=k * shift, y0=k % 2 * shift) for k in range(n)]
    layers = [_with_extras(rng, L, ["diffuse.R", "N.x", "P.x"], ["colour", "data", "data"], own_alpha=(k == 0))
              for k, L in enumerate(layers)]
    layers[1].extra.pop("N.x")  # missing in one input: no value there
    out = C.over(layers)
    grid, win = on_grid(layers)
    assert set(out.extra) == {"diffuse.R", "N.x", "P.x", "diffuse.A"}
    for name in ("diffuse.R", "N.x", "P.x", "diffuse.A"):
        alphas = []
        for k in range(len(layers)):
            own = _grid_channel(layers, "diffuse.A", win)[k] if name.startswith("diffuse") else None
            alphas.append(own if own is not None else grid[k][0][..., 3])
        ref = naive_carry_over(grid, _grid_channel(layers, name, win), alphas, out.kinds[name])
        np.testing.assert_allclose(out.extra[name], ref, rtol=1e-5, atol=1e-6, err_msg=name)


@pytest.mark.parametrize("n,shift", [(2, 1), (2, 0), (3, 0)])  # two inputs on one window: the kernels
@pytest.mark.parametrize("op", ["zmin", "comp"])
def test_nearest_rule_against_naive(op, n, shift):
    rng = np.random.default_rng(11)
    layers = [random_layer(rng, 6, 7, np.float32, x0=k * shift, y0=0) for k in range(n)]
    layers[0].z[0, :3] = [np.nan, np.inf, np.nan]  # NaN loses to every depth, +inf to every finite one
    layers[-1].z[0, :3] = [np.inf, np.nan, 2.0]
    layers = [_with_extras(rng, L, ["N.x", "id"], ["data", "data"]) for L in layers]
    for L in layers:
        L.extra["id"] = (L.extra["id"] * 1000).astype(np.uint32)  # object ids: uint, copied exactly
        L.channel_types["id"] = "uint"
    out = getattr(C, op)(layers)
    grid, win = on_grid(layers)
    for name in ("N.x", "id"):
        ref = naive_carry_nearest(grid, _grid_channel(layers, name, win))
        np.testing.assert_array_equal(out.extra[name], ref.astype(out.extra[name].dtype), err_msg=name)


def _comp_scene(rng, n, h, w, dtype, shift, disjoint):
    """``n`` layers crossing in depth (coverage computed where they cross), or disjoint in depth."""
    layers = []
    xx = np.arange(w)[None, :] + np.zeros((h, 1))
    for k in range(n):
        L = random_layer(rng, h, w, dtype, x0=k * shift, y0=0)
        z = (10.0 * k + 1.0 + 0.01 * xx) if disjoint else (5.0 + 0.3 * np.sin(xx / 2.0 + k) + 0.05 * k)
        L = replace(L, z=np.where(empty_pixels(L.rgba), np.inf, z).astype(np.float32))
        layers.append(L)
    return layers


@pytest.mark.parametrize("n,shift,disjoint", [(2, 0, False), (2, 1, False), (2, 0, True), (3, 0, False),
                                              (3, 1, True)])
@pytest.mark.parametrize("dtype", [np.float32, np.float16])
@pytest.mark.parametrize("method", ["auto", "analytic", "subsample:2"])
def test_comp_weights_against_the_comp_per_channel(n, shift, disjoint, dtype, method):
    """comp's colour channels as weighted sums (the weights once) equal the comp itself run per two
    channels on proxies (the previous way, tests/naive_carry.py): bit for bit in half, to float32
    rounding otherwise (another order of the same float64 sum); data channels are the winner's."""
    rng = np.random.default_rng(n * 7 + shift)
    h, w = 9, 14
    layers = _comp_scene(rng, n, h, w, dtype, shift, disjoint)
    names = ["diffuse.R", "diffuse.G", "specular.R", "N.x"]
    layers = [_with_extras(rng, L, names, ["colour", "colour", "colour", "data"], own_alpha=(k == 1))
              for k, L in enumerate(layers)]
    stored = "half" if dtype == np.float16 else "float"
    for L in layers:
        for name in L.extra:
            L.extra[name] = L.extra[name].astype(np.float16).astype(np.float32)  # values as read from a file
            L.channel_types[name] = stored
    layers[0].extra.pop("specular.R")  # missing in one input: 0 there
    out = C.comp(layers, method=method)
    ref = proxy_comp_channels(layers, out.data_window, method=method)
    assert set(ref) == {"diffuse.R", "diffuse.G", "specular.R", "diffuse.A"}
    for name, r in ref.items():
        if dtype == np.float16:
            np.testing.assert_array_equal(out.extra[name], r, err_msg=name)
        else:
            np.testing.assert_allclose(out.extra[name], r, rtol=TOL, atol=1e-7, err_msg=name)


@pytest.mark.parametrize("op", ["over", "zmin", "comp"])
@pytest.mark.parametrize("dtype", [np.float32, np.float16])
def test_a_copy_of_the_beauty_composites_as_the_beauty(op, dtype):
    """A colour-like channel equal to R (same alpha) comes out equal to R: the same operator and
    coverage; for comp the same kernel, so the same bits."""
    rng = np.random.default_rng(3)
    layers = [random_layer(rng, 9, 8, dtype, x0=k, y0=k) for k in range(2)]
    layers = [replace(L, extra={"copy.R": L.rgba[..., 0].astype(np.float32)}, kinds={"copy.R": "colour"},
                      channel_types={**L.channel_types, "copy.R": "half" if dtype == np.float16 else "float"})
              for L in layers]
    out = getattr(C, op)(layers)
    r = out.rgba[..., 0].astype(np.float32)
    if op == "over" and dtype == np.float16:  # computed in float32 and rounded once, as the kernel does
        np.testing.assert_allclose(out.extra["copy.R"].astype(np.float16).astype(np.float32), r, rtol=1e-3, atol=1e-3)
    else:
        np.testing.assert_allclose(out.extra["copy.R"], r, rtol=1e-6, atol=1e-7)
    assert out.channel_types["copy.R"] == ("half" if dtype == np.float16 else "float")


def test_written_in_the_stored_types(tmp_path):
    rng = np.random.default_rng(1)
    a = random_layer(rng, 4, 5, np.float16)
    a = replace(a, extra={"N.x": np.ones((4, 5), np.float32), "id": np.arange(20, dtype=np.uint32).reshape(4, 5)},
                kinds={"N.x": "data", "id": "data"}, channel_types={**a.channel_types, "N.x": "half", "id": "uint"})
    out = C.over([a, a])
    p = str(tmp_path / "o.exr")
    write_layer(out, p)
    back = read_layer(p, channels=ChannelRules())
    assert back.channel_types["N.x"] == "half" and back.channel_types["id"] == "uint"
    seen = a.rgba[..., 3] != 0  # where no input has alpha the id has no value (0)
    np.testing.assert_array_equal(back.extra["id"], np.where(seen, a.extra["id"], 0))


# --------------------------------------------------------------------------- views, real files

beach = pytest.mark.skipif(not (BEACH / "singlepart.0002.exr").exists(), reason="Beachball images absent")


@beach
@pytest.mark.parametrize("op", ["over", "zmin", "comp"])
def test_singlepart_views_composite_with_their_own_alpha_and_z(op):
    files = [str(BEACH / f"singlepart.000{i}.exr") for i in (1, 2)]
    rules = ChannelRules()
    whole = getattr(C, op)([read_layer(f, channels=rules) for f in files])
    left = getattr(C, op)([read_layer(f + ":left") for f in files])
    assert len(whole.extra) == 15  # 20 channels: every one carried
    assert whole.attributes["multiView"] == ("right", "left")
    win = whole.data_window
    for k, c in enumerate("RGBA"):
        got = whole.extra[f"left.{c}"].astype(np.float16).astype(np.float32)
        ref = pad_array(left.rgba[..., k].astype(np.float32), left.data_window, win, 0)
        if op == "over":  # float32 sums rounded once against the kernel's rounding: one half ulp
            np.testing.assert_allclose(got, ref, rtol=2e-3, atol=1e-3, err_msg=c)
        else:
            np.testing.assert_array_equal(got, ref, err_msg=c)


@beach
@pytest.mark.slow
def test_over_agrees_with_oiiotool_where_the_rules_coincide(tmp_path):
    oiiotool = shutil.which("oiiotool") or str(Path(__import__("sys").executable).parent / "oiiotool")
    if not Path(oiiotool).exists():
        pytest.skip("no oiiotool")
    from rgbaz.cli.main import main  # noqa: F401 - the console script is what runs
    files = [str(BEACH / f"singlepart.000{i}.exr") for i in (1, 2)]
    ours, theirs = str(tmp_path / "r.exr"), str(tmp_path / "o.exr")
    rgbaz = str(Path(__import__("sys").executable).parent / "rgbaz")
    subprocess.run([rgbaz, "over", *files, "-o", ours], check=True)
    subprocess.run([oiiotool, *files, "--over", "-o", theirs], check=True)
    a = read_layer(ours, channels=ChannelRules())
    b = read_layer(theirs, channels=ChannelRules())
    assert set(a.extra) == set(b.extra)
    np.testing.assert_array_equal(a.rgba, b.rgba)  # the beauty
    # a colour AOV of the default view (beauty alpha): the same rule, the same values
    np.testing.assert_array_equal(a.extra["whitebarmask.right.mask"], b.extra["whitebarmask.right.mask"])
    # the other view's colour (left.A, not A) and the data channels (front-most, not blended) differ
    for name in ("left.R", "forward.left.u", "disparityR.x"):
        assert not np.array_equal(a.extra[name], b.extra[name]), name


# --------------------------------------------------------------------------- deep: merge + flatten

def test_flatten_takes_data_from_the_front_most_sample():
    from naive_deep import naive_front_value
    from rgbaz.core.model import DeepLayer, Window
    from rgbaz.ops.deep import flatten, merge_flatten

    w = Window(0, 0, 2, 0)
    # pixel 0: two samples (the back one first in the file), pixel 1: one with alpha 0, pixel 2: none
    offsets = np.array([0, 2, 3, 3])
    rgba = np.array([[.2, 0, 0, .5], [.1, 0, 0, .25], [0, 0, 0, 0]], np.float32)
    z = np.array([5.0, 2.0, 1.0], np.float32)
    nx = np.array([7.0, 3.0, 9.0], np.float32)
    diffuse = np.array([.4, .2, 0], np.float32)
    deep = DeepLayer(offsets, rgba, z, z.copy(), w, w, extra={"N.x": nx, "diffuse.R": diffuse},
                     kinds={"N.x": "data", "diffuse.R": "colour"})
    out = flatten(deep)
    ref = naive_front_value([[(5.0, .5, 7.0), (2.0, .25, 3.0)], [(1.0, 0.0, 9.0)], []])
    np.testing.assert_array_equal(out.extra["N.x"][0], np.float32(ref))
    # colour-like: front-to-back over as R (front sample .2 at z 2 is the 0.1/.25 one)
    np.testing.assert_allclose(out.extra["diffuse.R"][0, 0], 0.2 + 0.75 * 0.4, rtol=1e-6)
    # a flat layer in front of it: its N wins where it has alpha
    flat = Layer.from_arrays(np.array([[[0, 0, 0, 0], [.5, 0, 0, .5], [0, 0, 0, 0]]], np.float32),
                             z=np.array([[1.0, 0.5, 1.0]]))
    flat = replace(flat, extra={"N.x": np.array([[1.0, 2.0, 4.0]], np.float32)}, kinds={"N.x": "data"})
    both = merge_flatten([flat, deep])
    np.testing.assert_array_equal(both.extra["N.x"][0], np.float32([3.0, 2.0, 0.0]))


def test_a_colour_channel_named_z_is_not_a_depth():
    """XYZ.Z is colour (a light AOV in XYZ): outside an input's window it is 0, not a depth's +inf."""
    rng = np.random.default_rng(2)
    a, b = random_layer(rng, 4, 4, np.float32), random_layer(rng, 6, 6, np.float32)
    a = replace(a, extra={"XYZ.Z": np.ones((4, 4), np.float32)}, kinds={"XYZ.Z": "colour"})
    out = C.over([a, b])
    assert np.isfinite(out.extra["XYZ.Z"]).all() and ChannelRules().kind("XYZ.Z") == "colour"


@beach
def test_selecting_a_view_carries_only_that_view():
    right = read_layer(str(BEACH / "singlepart.0001.exr") + ":right", channels=ChannelRules())
    assert not any("left" in n for n in right.extra) and "forward.right.u" in right.extra
    assert "disparityL.x" in right.extra  # a channel of no view is every view's
    assert right.attributes["multiView"] == ("right",)
