"""over, zmin and comp against the supersampled ground truth in sample_layers/.

Run as a script to print the accuracy table (RMSE of comp, zmin and
depth-ordered over on the confused pixels of each scene and overall):

    .venv/bin/python tests/test_flat_truth.py

and with ``--speed`` a quick kernel timing (not a test: 1920x1080 half RGBA
+ float Z, two layers; over/zmin against a copy of the input bytes, comp
against zmin with about 1% of the pixels examined).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from conftest import SAMPLES  # noqa: E402

CROSSING = ["crossing_planes", "sphere_plane", "translucent", "near_coplanar", "wide_depth"]
ALL = CROSSING + ["silhouettes"]


def load_scene(name):
    from rgbaz.io import read_layer
    from rgbaz.ops.align import pad_layer

    d = SAMPLES / name
    if not (d / "scene.json").exists() or not (d / "truth.exr").exists():
        pytest.skip(f"{d} not generated (make samples)")
    meta = json.loads((d / "scene.json").read_text())
    layers = [read_layer(str(d / n), require_z=True) for n in meta["layers"]]
    truth = read_layer(str(d / meta.get("truth", "truth.exr")))
    mask = None
    mname = meta.get("masks", {}).get("confused")
    if mname and (d / mname).exists():
        m = pad_layer(read_layer(str(d / mname)), truth.data_window)
        mask = m.rgba[..., 0].astype(np.float32) > 0.5
    return meta, layers, truth, mask


def on_truth(layer, truth):
    from rgbaz.ops.align import pad_layer

    inter = layer.data_window.union(truth.data_window)
    assert inter == truth.data_window, "result reaches outside the truth's data window"
    return pad_layer(layer, truth.data_window).rgba.astype(np.float64)


def rmse(a, b, mask=None):
    d = (a - b) ** 2
    if mask is not None:
        d = d[mask]
    return float(np.sqrt(d.mean())) if d.size else float("nan")


def depth_ordered_over(layers):
    """``over`` in the order of each layer's median depth (what a compositor without comp does)."""
    from rgbaz.ops.composite import over

    med = [float(np.median(layer.z[np.isfinite(layer.z)])) if np.isfinite(layer.z).any() else np.inf
           for layer in layers]
    return over([layers[k] for k in np.argsort(med, kind="stable")])


def errors(name):
    from rgbaz.ops.composite import comp, zmin

    meta, layers, truth, mask = load_scene(name)
    t = truth.rgba.astype(np.float64)
    res = {}
    for key, fn in (("comp", lambda: comp(layers)),
                    ("comp-center", lambda: comp(layers, z_filter="center")),
                    ("subsample:4", lambda: comp(layers, method="subsample:4")),
                    ("zmin", lambda: zmin(layers)),
                    ("over", lambda: depth_ordered_over(layers))):
        out = on_truth(fn(), truth)
        res[key] = (rmse(out, t, mask), rmse(out, t))
    return res, mask


@pytest.mark.parametrize("name", CROSSING)
def test_comp_beats_zmin_on_confused_pixels(name):
    res, mask = errors(name)
    assert mask is not None and mask.any()
    comp_c, comp_all = res["comp"]
    zmin_c, zmin_all = res["zmin"]
    over_c, _ = res["over"]
    assert comp_c < zmin_c / 2.5, res
    assert comp_c < over_c / 2.0, res
    assert comp_all < zmin_all and comp_all < res["over"][1], res


def test_closest_filter_correction_helps_on_sloped_planes():
    res, _ = errors("crossing_planes")
    assert res["comp"][0] < res["comp-center"][0]


def test_disjoint_scene_equals_over_in_depth_order():
    from rgbaz.ops.composite import comp, over

    meta, layers, truth, _ = load_scene("silhouettes")
    assert meta.get("layer_order") == "front-to-back"
    msgs = []
    c = comp(layers, log=msgs.append)
    o = over(layers)
    np.testing.assert_array_equal(c.rgba, o.rgba)
    assert any("disjoint" in m for m in msgs)
    np.testing.assert_array_equal(comp(layers[::-1]).rgba, o.rgba)  # the order is found, not given
    assert rmse(on_truth(o, truth), truth.rgba.astype(np.float64)) < 5e-3


def test_comp_equals_over_where_layers_do_not_cross():
    """Away from confused pixels (and their neighbours) comp is over in per-pixel depth order."""
    from rgbaz.ops.composite import comp, over
    from rgbaz.ops.align import pad_layer

    meta, layers, truth, mask = load_scene("sphere_plane")
    c, cov = comp(layers, with_coverage=True)
    win = c.data_window
    grid = [pad_layer(layer, win) for layer in layers]
    zf, zb = grid[0].z, grid[1].z
    fb, bf = over(grid).rgba, over(grid[::-1]).rgba
    want = np.where((zf <= zb)[..., None], fb, bf)
    quiet = ~cov.examined
    np.testing.assert_array_equal(c.rgba[quiet], want[quiet])


def main():
    rows = []
    tot = {}
    for name in ALL:
        try:
            res, mask = errors(name)
        except pytest.skip.Exception as e:
            print(f"{name}: skipped ({e})")
            continue
        n = int(mask.sum()) if mask is not None else 0
        rows.append((name, n, res))
        for k, v in res.items():
            tot.setdefault(k, []).append(v)
    keys = ["comp", "subsample:4", "comp-center", "zmin", "over"]
    print(f"{'scene':16} {'confused':>8}  " + "  ".join(f"{k + ' conf/all':>22}" for k in keys)
          + "  zmin/comp(conf)")
    for name, n, res in rows:
        ratio = res["zmin"][0] / res["comp"][0] if n else float("nan")
        print(f"{name:16} {n:8d}  " + "  ".join(f"{res[k][0]:10.5f} /{res[k][1]:9.5f}" for k in keys)
              + f"  {ratio:8.1f}x")


def speed():
    import time

    from rgbaz.core.model import Layer, Window
    from rgbaz.ops import composite as C

    h, w = 1080, 1920
    win = Window(0, 0, w - 1, h - 1)
    rng = np.random.default_rng(0)

    def layer(opaque, z):
        a = np.ones((h, w), np.float32) if opaque else rng.random((h, w)).astype(np.float32)
        rgba = np.empty((h, w, 4), np.float32)
        rgba[..., :3] = rng.random((h, w, 3)) * a[..., None]
        rgba[..., 3] = a
        return Layer(rgba.astype(np.float16), z.astype(np.float32), win, win)

    def best(fn, n=7):
        fn()
        ts = []
        for _ in range(n):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        return min(ts)

    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    zf = 10.0 + 0.001 * xx
    zb = zf + 0.05 * np.sin(2 * np.pi * xx / 192.0) + 0.0001 * yy   # ~20 crossing curves
    f, b = layer(False, zf), layer(False, zb)
    fo, bo = layer(True, zf), layer(True, zb)
    src = (f.rgba, f.z, b.rgba, b.z)
    dst = [np.empty_like(a) for a in src]

    def copy():
        for d, s_ in zip(dst, src, strict=True):
            np.copyto(d, s_)

    t_copy = best(copy)
    t_zmin = best(lambda: C.zmin([f, b]))
    print(f"copy of the input bytes (50 MB): {t_copy * 1e3:.1f} ms")
    for name, fn in (("over translucent", lambda: C.over([f, b])), ("over opaque", lambda: C.over([fo, bo])),
                     ("zmin", lambda: C.zmin([f, b]))):
        t = best(fn)
        print(f"{name:18} {t * 1e3:7.1f} ms = {t / t_copy:5.2f} x copy")
    _, cov = C.comp([f, b], with_coverage=True)
    print(f"comp: {cov.examined.mean() * 100:.2f}% examined, {cov.confused.mean() * 100:.2f}% confused")
    for m in ("auto", "analytic", "subsample:4"):
        t = best(lambda m=m: C.comp([f, b], method=m), n=3)
        print(f"comp {m:13} {t * 1e3:7.1f} ms = {t / t_zmin:5.2f} x zmin")


if __name__ == "__main__":
    speed() if "--speed" in sys.argv else main()
