"""Cards against ray-traced truth (sample_layers/card_*): the accuracy targets of issue 15.

Run as a script to print the accuracy table of docs/cards.md:

    .venv/bin/python tests/test_card_truth.py

* ``card_oblique``: each card alone against the truth (RMSE over the pixels
  where either is non-empty, inside the card's pixel box), target <= 1e-3;
* ``card_tree``: the tree card against its own ray-traced layer, and
  ``comp`` / ``zmin`` / depth-ordered ``over`` of the ground and the card
  against the merged truth, on the confused (crossing) pixels and overall,
  reported like tests/test_flat_truth.py;
* ``card_pair``: the deep cards flattened against the truth where the truth
  has one card clearly in front (all four corners of the pixel agree on the
  order, both planes computed from the scene), on the confused pixels and
  overall, and the count of pixels whose deep samples are in the wrong order.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from conftest import SAMPLES  # noqa: E402

TARGET = 1e-3


def load(name):
    from rgbaz.io.exr import read_layer
    from rgbaz.ops import cards as C

    d = SAMPLES / name
    if not (d / "scene.json").exists():
        pytest.skip(f"{d} not generated (make samples)")
    meta = json.loads((d / "scene.json").read_text())
    specs = C.read_card_list(str(d / meta["card_list"]))
    ref = C.read_reference(str(d / meta["truth"]))
    truth = read_layer(str(d / meta["truth"]))
    return d, meta, specs, ref, truth


def grid(layer, window):
    """rgba (float64) and z of a flat layer over ``window``."""
    from rgbaz.ops.align import pad_layer

    p = pad_layer(layer, window)
    return p.rgba.astype(np.float64), (p.z.astype(np.float64) if p.z is not None else None)


def mask_of(d, meta, name, window):
    from rgbaz.io.exr import read_layer

    f = meta.get("masks", {}).get(name)
    return grid(read_layer(str(d / f)), window)[0][..., 3] > 0.5


def rmse(a, b, m=None):
    e = (a - b) ** 2
    if m is not None:
        e = e[m]
    return float(np.sqrt(e.mean())) if e.size else float("nan")


def single_card_errors(name):
    """{card label: (pixels, rmse, max)} of each card rendered alone against its truth."""
    from rgbaz.io.exr import read_layer
    from rgbaz.ops import cards as C

    d, meta, specs, ref, truth = load(name)
    win = truth.data_window
    t_all = grid(truth, win)[0]
    if meta.get("card_truth"):
        t_all = grid(read_layer(str(d / meta["card_truth"])), win)[0]
    out = {}
    for spec in specs:
        rgba = grid(C.render_cards([spec], ref), win)[0]
        t = t_all
        if "pixel_boxes" in meta:
            x0, y0, x1, y1 = meta["pixel_boxes"][spec.label]
            keep = np.zeros(win.shape, bool)
            keep[y0:y1 + 1, x0:x1 + 1] = True
            t, rgba = t * keep[..., None], rgba * keep[..., None]
        m = (t[..., 3] > 0) | (rgba[..., 3] > 0)
        out[spec.label] = (int(m.sum()), rmse(rgba, t, m), float(np.abs(rgba - t)[m].max()))
    return out


def tree_comp_errors():
    """{method: (rmse on confused pixels, rmse overall)} for ground + tree card against the truth."""
    from rgbaz.io.exr import read_layer
    from rgbaz.ops import cards as C
    from rgbaz.ops.composite import comp, over, zmin

    d, meta, specs, ref, truth = load("card_tree")
    win = truth.data_window
    t = grid(truth, win)[0]
    ground = read_layer(str(d / meta["layers"][0]))
    card = C.render_cards(specs, ref)
    conf = mask_of(d, meta, "confused", win)
    res = {}
    for key, fn in (("comp", lambda: comp([ground, card])), ("zmin", lambda: zmin([ground, card])),
                    ("over", lambda: over([card, ground]))):
        out = grid(fn(), win)[0]
        res[key] = (rmse(out, t, conf), rmse(out, t))
    return res, int(conf.sum())


def _plane_order(meta, cam, window):
    """Per pixel: +1 where card 0 is in front of card 1 at all four corners, -1 where card 1 is, 0 else
    (the planes of the scene's objects, unbounded)."""
    objs = meta["objects"]
    yy, xx = np.mgrid[window.y0:window.y1 + 1, window.x0:window.x1 + 1].astype(np.float64)
    c2w = cam.camera_to_world
    signs = []
    for dx in (0, 1):
        for dy in (0, 1):
            a, b = cam.sight_lines(xx + dx, yy + dy)
            o = a @ c2w[:3, :3] + c2w[3, :3]
            v = b @ c2w[:3, :3]
            zs = []
            for ob in objs[:2]:
                n = np.array(ob["normal"])
                with np.errstate(divide="ignore", invalid="ignore"):
                    zs.append(((np.array(ob["centre"]) - o) @ n) / (v @ n))
            signs.append(np.sign(zs[1] - zs[0]))
    s = np.stack(signs)
    return np.where(np.all(s > 0, axis=0), 1, np.where(np.all(s < 0, axis=0), -1, 0))


def pair_errors():
    """Deep cards flattened, flat cards and a deep merge of the two cards rendered apart, against truth."""
    from rgbaz.ops import cards as C
    from rgbaz.ops.composite import comp
    from rgbaz.ops.deep import flatten, merge

    d, meta, specs, ref, truth = load("card_pair")
    win = truth.data_window
    t = grid(truth, win)[0]
    deep = C.render_cards(specs, ref, deep=True)
    singles = [C.render_cards([s], ref, deep=True) for s in specs]
    flat_singles = [grid(C.render_cards([s], ref), win) for s in specs]
    covered = (flat_singles[0][0][..., 3] > 0) & (flat_singles[1][0][..., 3] > 0)
    order = _plane_order(meta, ref.camera, win) * covered
    clear = order != 0
    conf = mask_of(d, meta, "confused", win)
    # wrong order: the deep front sample is not the card the geometry puts in front
    wrong = 0
    dw = deep.data_window
    for y, x in zip(*np.nonzero(clear), strict=True):
        py, px = y + win.y0 - dw.y0, x + win.x0 - dw.x0
        if not (0 <= py < dw.height and 0 <= px < dw.width):
            continue
        i = py * dw.width + px
        s0, s1 = deep.offsets[i], deep.offsets[i + 1]
        if s1 - s0 != 2:
            continue
        front_z = deep.z[s0]
        want = 0 if order[y, x] > 0 else 1
        if not np.isclose(front_z, flat_singles[want][1][y, x], rtol=1e-6):
            wrong += 1
    res = {}
    layers = [C.render_cards([s], ref) for s in specs]
    for key, layer in (("deep", flatten(deep)), ("merge", flatten(merge(singles))),
                       ("flat", C.render_cards(specs, ref)), ("comp", comp(layers))):
        out = grid(layer, win)[0]
        res[key] = (rmse(out, t, clear), rmse(out, t, conf), rmse(out, t),
                    float(np.abs(out - t)[clear].max()))
    return res, int(clear.sum()), int(conf.sum()), wrong


# ---------------------------------------------------------------- the targets

def test_single_card_rmse_within_target():
    errs = single_card_errors("card_oblique")
    assert set(errs) == {"magnified", "minified"}
    for label, (n, e, mx) in errs.items():
        assert n > 300, label
        assert e <= TARGET, (label, e)
        assert mx < 0.02, (label, mx)
    (n, e, mx), = single_card_errors("card_tree").values()
    assert n > 1000 and e <= TARGET and mx < 0.02, (n, e, mx)


def test_tree_card_comp_beats_zmin_on_crossing_pixels():
    res, n = tree_comp_errors()
    assert n >= 10
    assert res["comp"][0] < res["zmin"][0] / 2, res
    assert res["comp"][1] < res["zmin"][1], res
    assert res["comp"][1] < 2e-3, res


def test_pair_deep_merge_has_no_order_errors():
    res, n_clear, n_conf, wrong = pair_errors()
    assert n_clear > 500 and n_conf > 20
    assert wrong == 0
    for key in ("deep", "merge"):
        clear_rmse, conf_rmse, all_rmse, clear_max = res[key]
        # the largest errors left are where both cards' edges cross one pixel (edge correlation: no
        # per-pixel operator can tell disjoint from overlapping partial coverage)
        assert clear_rmse < 1e-3 and clear_max < 0.05, (key, res[key])
    # the flat output orders each pixel by Z too: the same where the order is clear; comp of the cards
    # as separate flat layers resolves the crossing inside the pixels better than any point sample
    assert res["flat"][0] < 1e-3
    assert res["comp"][1] < res["deep"][1] / 2


def main():
    print("| scene | card / method | pixels | RMSE | max |")
    print("| --- | --- | --- | --- | --- |")
    for name in ("card_oblique", "card_tree"):
        for label, (n, e, mx) in single_card_errors(name).items():
            print(f"| {name} | {label}, card alone | {n} | {e:.2e} | {mx:.4f} |")
    res, n = tree_comp_errors()
    print()
    print(f"card_tree, ground + card against the merged truth ({n} confused pixels):")
    print()
    print("| method | RMSE confused | RMSE all |")
    print("| --- | --- | --- |")
    for k, (c, a) in res.items():
        print(f"| {k} | {c:.5f} | {a:.5f} |")
    print(f"\nzmin / comp on the confused pixels: {res['zmin'][0] / res['comp'][0]:.1f}x")
    res, n_clear, n_conf, wrong = pair_errors()
    print()
    print(f"card_pair ({n_clear} pixels covered by both cards with one clearly in front, {n_conf} confused; "
          f"deep samples in the wrong order: {wrong}):")
    print()
    print("deep: rgbaz cards --deep, flattened; merge: the two cards rendered deep apart, merged and flattened; "
          "flat: rgbaz cards (flat); comp: rgbaz comp of the two cards rendered flat apart")
    print()
    print("| output | RMSE clear-order | RMSE confused | RMSE all | max clear-order |")
    print("| --- | --- | --- | --- | --- |")
    for k, (cl, cf, al, mx) in res.items():
        print(f"| {k} | {cl:.5f} | {cf:.5f} | {al:.5f} | {mx:.4f} |")


if __name__ == "__main__":
    main()
