"""Checks of the committed sample layer stacks (sample_layers/) and their generator.

Everything here is independent of rgbaz: files are read with OpenImageIO and
the geometry is recomputed from scene.json with plain numpy.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

oiio = pytest.importorskip("OpenImageIO")

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "sample_layers"
W = H = 128

COMP_SCENES = ["crossing_planes", "sphere_plane", "translucent", "near_coplanar", "wide_depth"]
PLANAR_SCENES = ["crossing_planes", "near_coplanar", "wide_depth"]
SHADOW_SCENES = ["shadow_sphere", "shadow_sphere_frontlight"]
ALL_SCENES = COMP_SCENES + ["silhouettes", "moving_disc"] + SHADOW_SCENES


# ---------------------------------------------------------------- helpers

_cache: dict = {}


def read(path: Path):
    """(channels as full-display float64 arrays, spec).  Outside the data
    window colour/alpha are 0 and Z is +inf (empty)."""
    key = str(path)
    if key in _cache:
        return _cache[key]
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    data = inp.read_image(format="float")
    inp.close()
    out = {}
    for i, name in enumerate(spec.channelnames):
        full = np.full((spec.full_height, spec.full_width), np.inf if name == "Z" else 0.0)
        full[spec.y:spec.y + spec.height, spec.x:spec.x + spec.width] = data[..., i]
        out[name] = full
    _cache[key] = (out, spec)
    return out, spec


def rgba(ch):
    return np.stack([ch["R"], ch["G"], ch["B"], ch["A"]], axis=-1)


def over(f, b):
    return f + (1.0 - f[..., 3:4]) * b


def scene(name):
    return json.loads((SAMPLES / name / "scene.json").read_text())


def exr_files(name):
    return sorted((SAMPLES / name).glob("*.exr"))


def matrix(spec, attr):
    v = spec.getattribute(attr)
    assert v is not None, f"missing {attr}"
    return np.array(v, dtype=np.float64).reshape(4, 4)


def camera_from_json(cam):
    """worldToCamera, worldToNDC rebuilt from the camera description alone."""
    pos = np.array(cam["position"], float)
    f = np.array(cam["look_at"], float) - pos
    f /= np.linalg.norm(f)
    r = np.cross(np.array(cam["up"], float), f)
    r /= np.linalg.norm(r)
    u = np.cross(f, r)
    R = np.stack([r, u, f], axis=1)
    M = np.eye(4)
    M[:3, :3] = R
    M[3, :3] = -pos @ R
    w, h = cam["resolution"]
    if cam["type"] == "perspective":
        tx = math.tan(math.radians(cam["fov_x_deg"]) / 2)
        ty = tx * h / w
        P = np.array([[0.5 / tx, 0, 0, 0], [0, -0.5 / ty, 0, 0], [0.5, 0.5, 0, 1], [0, 0, 1, 0]])
    else:
        tx = cam["ortho_half_width"]
        ty = tx * h / w
        P = np.array([[0.5 / tx, 0, 0, 0], [0, -0.5 / ty, 0, 0], [0, 0, 1, 0], [0.5, 0.5, 0, 1]])
    return M, M @ P, R, pos, tx, ty


def project(M_ndc, p):
    q = np.append(np.asarray(p, float), 1.0) @ M_ndc
    return q[0] / q[3] * W, q[1] / q[3] * H


def pixel_rays(cam, px, py):
    """World rays (origin, direction with camera-z component 1) through pixel positions."""
    _, _, R, pos, tx, ty = camera_from_json(cam)
    sx = (2 * np.asarray(px, float) / W - 1) * tx
    sy = (1 - 2 * np.asarray(py, float) / H) * ty
    d = np.stack([sx, sy, np.ones_like(sx)], axis=-1) @ R.T
    return pos, d


def plane_depth(cam, plane, px, py):
    """Camera z where the rays through (px, py) meet the (unbounded) plane."""
    o, d = pixel_rays(cam, px, py)
    n = np.array(plane["normal"], float)
    p0 = np.array(plane["point"], float)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = ((p0 - o) @ n) / (d @ n)
    # no hit in front: infinitely far; t is camera z, since d has camera z 1
    return np.where(np.isfinite(z) & (z > 0), z, np.inf)


def nonempty(ch):
    m = np.isfinite(ch.get("Z", np.full((H, W), np.inf)))
    for c in ("R", "G", "B", "A"):
        if c in ch:
            m |= ch[c] != 0
    return m


def bbox_window(mask, margin=1):
    ys, xs = np.nonzero(mask)
    return (max(xs.min() - margin, 0), max(ys.min() - margin, 0),
            min(xs.max() + margin, W - 1), min(ys.max() + margin, H - 1))


# ---------------------------------------------------------------- structure

@pytest.mark.parametrize("name", ALL_SCENES)
def test_scene_folder_complete(name):
    d = SAMPLES / name
    js = scene(name)
    assert js["operator"] in ("over", "comp", "blur", "shadow")
    assert (d / js["truth"]).is_file()
    for f in js["layers"]:
        assert (d / f).is_file(), f
    for f in js.get("masks", {}).values():
        assert (d / f).is_file(), f
    if name in COMP_SCENES:
        assert js["operator"] == "comp" and "confused" in js["masks"]
    if name == "silhouettes":
        assert js["operator"] == "over" and js["layer_order"] == "front-to-back"
    if name == "moving_disc":
        assert len(js["subframes"]) == 64
        for k, s in enumerate(js["subframes"]):
            assert s["file"] == f"sub.{k + 1:04d}.exr" and (d / s["file"]).is_file()
            assert s["time"] == pytest.approx((k + 0.5) / 64)
        assert sum(s["weight"] for s in js["subframes"]) == pytest.approx(1.0)
        for f in (js["static"], js["frame"], js["truth_moving_only"]):
            assert (d / f).is_file()
    if name in SHADOW_SCENES:
        for f in (js["caster"], js["receiver"], js["light_view"], js["shadow_truth"]):
            assert (d / f).is_file()


def test_total_size_small():
    total = sum(p.stat().st_size for p in SAMPLES.rglob("*.exr"))
    assert total < 2_250_000, total


@pytest.mark.parametrize("name", ALL_SCENES)
def test_channels_types_windows(name):
    js = scene(name)
    for path in exr_files(name):
        ch, spec = read(path)
        assert (spec.full_x, spec.full_y, spec.full_width, spec.full_height) == (0, 0, W, H), path
        assert spec.getattribute("compression") == "zip", path
        names = list(spec.channelnames)
        types = [str(t) for t in spec.channelformats] or [str(spec.format)] * len(names)
        formats = dict(zip(names, types, strict=True))
        for c in ("R", "G", "B", "A"):
            assert formats[c] == "half", (path, c)
        if path.name.startswith("mask_"):
            assert set(names) == {"R", "G", "B", "A"}
            assert set(np.unique(ch["A"])) <= {0.0, 1.0}
            assert np.array_equal(ch["R"], ch["A"])
            assert (spec.x, spec.y, spec.width, spec.height) == (0, 0, W, H)
            continue
        assert names[:5] == ["R", "G", "B", "A", "Z"], path
        assert formats["Z"] == "float", path
        # data window inside the display window
        assert 0 <= spec.x and spec.x + spec.width <= W and 0 <= spec.y and spec.y + spec.height <= H
        # empty pixels: rgba 0 and Z = +inf; covered pixels have finite positive Z
        empty = (ch["A"] == 0) & (ch["R"] == 0) & (ch["G"] == 0) & (ch["B"] == 0)
        assert np.all(np.isinf(ch["Z"][empty])), path
        assert np.all(np.isfinite(ch["Z"][~empty]) & (ch["Z"][~empty] > 0)), path
        assert ch["A"].min() >= 0 and ch["A"].max() <= 1
        if path.name.startswith("truth"):
            if path.name == "truth.exr":
                assert (spec.x, spec.y, spec.width, spec.height) == (0, 0, W, H)
        else:
            # a layer's data window is the bounding box of its non-empty pixels + 1 px
            x0, y0, x1, y1 = bbox_window(nonempty(ch))
            assert (spec.x, spec.y, spec.x + spec.width - 1, spec.y + spec.height - 1) == (x0, y0, x1, y1), path
    if name != "wide_depth":   # wide_depth layers reach three frame edges; others must not fill the frame
        _, spec = read(SAMPLES / name / js["layers"][0])
        assert (spec.width, spec.height) != (W, H)


@pytest.mark.parametrize("name", ALL_SCENES)
def test_camera_matrices_follow_convention(name):
    js = scene(name)
    M, MN, *_ = camera_from_json(js["camera"])
    for path in exr_files(name):
        if path.name.startswith("mask_") or path.name == "light_view.exr":
            continue
        _, spec = read(path)
        np.testing.assert_allclose(matrix(spec, "worldToCamera"), M, atol=2e-6)
        np.testing.assert_allclose(matrix(spec, "worldToNDC"), MN, atol=2e-6)
    np.testing.assert_allclose(np.array(js["camera"]["worldToNDC"]), MN, atol=2e-6)
    if name in SHADOW_SCENES:
        lc = js["light_camera"]
        LM, LMN, R, *_ = camera_from_json(lc)
        _, spec = read(SAMPLES / name / js["light_view"])
        np.testing.assert_allclose(matrix(spec, "worldToCamera"), LM, atol=2e-6)
        np.testing.assert_allclose(matrix(spec, "worldToNDC"), LMN, atol=2e-6)
        # the light camera looks along the light's direction of travel
        np.testing.assert_allclose(R[:, 2], js["light"]["direction"], atol=1e-6)


def _spheres(name):
    js = scene(name)
    return [(o, js) for o in js["objects"] if o["type"] == "sphere"]


@pytest.mark.parametrize("name", ["sphere_plane", "translucent", "silhouettes"] + SHADOW_SCENES)
def test_world_to_ndc_projects_sphere_centre(name):
    for obj, _js in _spheres(name):
        ch, spec = read(SAMPLES / name / obj["layer"])
        x, y = project(matrix(spec, "worldToNDC"), obj["centre"])
        cz = (np.append(obj["centre"], 1.0) @ matrix(spec, "worldToCamera"))[2]
        i, j = int(math.floor(y)), int(math.floor(x))
        assert ch["A"][i, j] == 1.0
        # the nearest point of a sphere has camera z = centre z - radius
        r = obj["radius"]
        assert cz - r - 1e-4 <= ch["Z"][i, j] <= cz - r + 0.02 * r
        # alpha-weighted centroid of the sphere layer is the projected centre
        a = ch["A"]
        if a[0].any() or a[-1].any() or a[:, 0].any() or a[:, -1].any():
            continue   # clipped by the frame
        yy, xx = np.mgrid[0:H, 0:W] + 0.5
        cx, cy = (a * xx).sum() / a.sum(), (a * yy).sum() / a.sum()
        assert abs(cx - x) < 0.5 and abs(cy - y) < 0.5, (cx, cy, x, y)


@pytest.mark.parametrize("name", SHADOW_SCENES)
def test_light_view_projects_sphere_centre(name):
    js = scene(name)
    sph = [o for o in js["objects"] if o["type"] == "sphere"][0]
    ch, spec = read(SAMPLES / name / js["light_view"])
    x, y = project(matrix(spec, "worldToNDC"), sph["centre"])
    assert abs(x - W / 2) < 1e-3 and abs(y - H / 2) < 1e-3
    cz = (np.append(sph["centre"], 1.0) @ matrix(spec, "worldToCamera"))[2]
    # orthographic: NDC z is camera z (depth along the light)
    q = np.append(sph["centre"], 1.0) @ matrix(spec, "worldToNDC")
    assert q[3] == pytest.approx(1.0) and q[2] == pytest.approx(cz, rel=1e-6)
    zc = ch["Z"][H // 2 - 1:H // 2 + 1, W // 2 - 1:W // 2 + 1]
    assert np.all(np.abs(zc - (cz - sph["radius"])) < 1e-3)


# ---------------------------------------------------------------- Z rules

@pytest.mark.parametrize("name", COMP_SCENES + ["silhouettes"] + SHADOW_SCENES)
def test_truth_z_is_closest_of_layers(name):
    js = scene(name)
    layers = [read(SAMPLES / name / f)[0] for f in js["layers"]]
    truth, _ = read(SAMPLES / name / js["truth"])
    zmin = np.minimum.reduce([layer["Z"] for layer in layers])
    assert np.array_equal(truth["Z"], zmin)
    # where exactly one layer is non-empty, truth is that layer
    ne = [nonempty(layer) for layer in layers]
    count = sum(m.astype(int) for m in ne)
    unshadowed = np.ones((H, W), dtype=bool)
    if name in SHADOW_SCENES:   # the truth's ground is darkened where it is in shadow
        unshadowed = read(SAMPLES / name / js["shadow_truth"])[0]["A"] == 0
    n_only = 0
    for layer, m in zip(layers, ne, strict=True):
        only = m & (count == 1) & unshadowed
        n_only += only.sum()
        assert np.array_equal(truth["Z"][only], layer["Z"][only])
        assert np.allclose(rgba(truth)[only], rgba(layer)[only], atol=1e-3), name
    assert n_only > 100


def inside_clip(obj, xx, yy):
    """Pixels (top-left corners xx, yy) lying wholly inside the object's screen clip rectangle."""
    if "clip_rect_px" not in obj:
        return np.ones(xx.shape, dtype=bool)
    x0, y0, x1, y1 = obj["clip_rect_px"]
    return (xx >= x0) & (xx + 1 <= x1) & (yy >= y0) & (yy + 1 <= y1)


@pytest.mark.parametrize("name", PLANAR_SCENES)
def test_layer_z_is_closest_filter(name):
    """A plane layer's Z is the minimum depth over its sub-samples: between the
    minimum over the pixel's corners and a little above it, below the centre depth."""
    js = scene(name)
    cam = js["camera"]
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    checked = 0
    for obj in js["objects"]:
        ch, _ = read(SAMPLES / name / obj["layer"])
        corners = np.stack([plane_depth(cam, obj, xx + dx, yy + dy) for dx in (0, 1) for dy in (0, 1)])
        lo, hi = corners.min(0), corners.max(0)
        centre = plane_depth(cam, obj, xx + 0.5, yy + 0.5)
        full = (ch["A"] == obj["opacity"]) & inside_clip(obj, xx, yy)
        full &= np.isfinite(hi)
        z = ch["Z"][full]
        tol = 1e-6 * np.abs(z) + 1e-7
        assert np.all(z >= lo[full] - tol)
        span = hi[full] - lo[full]
        assert np.all(z <= lo[full] + 0.2 * span + tol)
        slope = span > 1e3 * tol
        assert np.all(z[slope] < centre[full][slope])
        checked += full.sum()
    assert checked > 5000


# ---------------------------------------------------------------- masks

@pytest.mark.parametrize("name", COMP_SCENES)
def test_confused_mask_only_where_layers_overlap(name):
    js = scene(name)
    m, _ = read(SAMPLES / name / js["masks"]["confused"])
    a0, a1 = (read(SAMPLES / name / f)[0]["A"] for f in js["layers"])
    mask = m["A"] > 0
    assert mask.sum() >= 20, mask.sum()
    assert np.all((a0[mask] > 0) & (a1[mask] > 0))
    if name == "crossing_planes":
        assert mask.sum() >= 80


@pytest.mark.parametrize("name", PLANAR_SCENES)
def test_confused_mask_follows_plane_intersection(name):
    """For two planes the sign of z_a - z_b changes along a straight screen line:
    a confused pixel must have corners of both signs; most pixels (fully covered
    by both layers) whose corners differ in sign are confused."""
    js = scene(name)
    cam = js["camera"]
    objs_a = [o for o in js["objects"] if o["layer"] == js["layers"][0]]
    objs_b = [o for o in js["objects"] if o["layer"] == js["layers"][1]]
    m, _ = read(SAMPLES / name / js["masks"]["confused"])
    mask = m["A"] > 0
    a0, a1 = (read(SAMPLES / name / f)[0]["A"] for f in js["layers"])
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    crossing = np.zeros((H, W), dtype=bool)
    region = np.zeros((H, W), dtype=bool)
    for pa, pb in zip(objs_a, objs_b, strict=True):       # the k-th plane of one layer crosses the k-th of the other
        with np.errstate(invalid="ignore"):     # inf - inf (both planes missed at a corner): no sign
            signs = np.stack([np.nan_to_num(np.sign(plane_depth(cam, pa, xx + dx, yy + dy)
                                                    - plane_depth(cam, pb, xx + dx, yy + dy)), nan=0.0)
                              for dx in (0, 1) for dy in (0, 1)])
        inside = inside_clip(pa, xx, yy) & inside_clip(pb, xx, yy)
        crossing |= inside & (signs.max(0) > 0) & (signs.min(0) < 0)
        region |= inside
    assert np.all(crossing[mask & region])
    both_full = (a0 == objs_a[0]["opacity"]) & (a1 == objs_b[0]["opacity"]) & region
    missed = crossing & both_full & ~mask
    assert (crossing & both_full).sum() > 50
    assert missed.sum() <= 0.1 * (crossing & both_full).sum() + 1


# ---------------------------------------------------------------- operators

def test_silhouettes_depth_sorted_over_matches_truth():
    js = scene("silhouettes")
    layers = [read(SAMPLES / "silhouettes" / f)[0] for f in js["layers"]]
    truth = rgba(read(SAMPLES / "silhouettes" / js["truth"])[0])
    comp = rgba(layers[-1])
    for layer in reversed(layers[:-1]):
        comp = over(rgba(layer), comp)
    err = np.abs(comp - truth).max(axis=-1)
    fractional = sum(((layer["A"] > 0) & (layer["A"] < 1)).astype(int) for layer in layers)
    assert err[fractional == 0].max() <= 2e-3        # only half rounding
    assert err[fractional <= 1].max() <= 0.03        # edge over a textured interior
    assert np.sqrt((err ** 2).mean()) < 2e-3
    # and the layers really are disjoint in depth, in the listed order
    for f, b in zip(layers, layers[1:], strict=False):
        assert f["Z"][np.isfinite(f["Z"])].max() < b["Z"][np.isfinite(b["Z"])].min()


def test_moving_disc_box_shutter_mean_matches_truth():
    js = scene("moving_disc")
    d = SAMPLES / "moving_disc"
    static = rgba(read(d / js["static"])[0])
    truth_ch, _ = read(d / js["truth"])
    truth = rgba(truth_ch)
    moving = rgba(read(d / js["truth_moving_only"])[0])
    acc = np.zeros_like(static)
    acc_m = np.zeros_like(static)
    for s in js["subframes"]:
        sub = rgba(read(d / s["file"])[0])
        acc += s["weight"] * over(sub, static)
        acc_m += s["weight"] * sub
    err = np.abs(acc - truth).max(axis=-1)
    assert err.max() < 5e-3 and np.sqrt((err ** 2).mean()) < 5e-4
    assert np.abs(acc_m - moving).max() < 5e-3
    # outside mask_moving the truth is the static frame, inside it is not
    mask = read(d / js["masks"]["moving"])[0]["A"] > 0
    assert np.array_equal(truth[~mask], static[~mask])
    assert (np.abs(truth - static).max(-1)[mask] > 1e-3).mean() > 0.5
    # a single sub-frame is a poor substitute (the motion is fast)
    mid = rgba(read(d / js["frame"])[0])
    assert np.abs(over(mid, static) - truth).max() > 0.3
    assert np.array_equal(truth_ch["Z"][mask], np.minimum(read(d / js["static"])[0]["Z"],
                                                          read(d / js["truth_moving_only"])[0]["Z"])[mask])


def test_moving_disc_motion_vectors():
    js = scene("moving_disc")
    d = SAMPLES / "moving_disc"
    mv = js["motion_vectors"]
    frame, spec = read(d / js["frame"])
    cov = frame["A"] > 0
    assert np.allclose(frame["motion.u"][cov], mv["u"]) and np.allclose(frame["motion.v"][cov], mv["v"])
    assert np.all(frame["motion.u"][~cov] == 0)

    def centroid(f):
        a = read(d / f)[0]["A"]
        yy, xx = np.mgrid[0:H, 0:W] + 0.5
        return (a * xx).sum() / a.sum(), (a * yy).sum() / a.sum()

    (x0, y0), (x1, y1) = centroid("sub.0001.exr"), centroid("sub.0064.exr")
    assert x1 - x0 == pytest.approx(mv["u"] * 63 / 64, abs=0.05)
    assert y1 - y0 == pytest.approx(mv["v"] * 63 / 64, abs=0.05)
    # the shutter-open position projects through worldToNDC as recorded
    disc = [o for o in js["objects"] if o["type"] == "disc"][0]
    x, y = project(matrix(spec, "worldToNDC"), disc["point"])
    assert (x, y) == pytest.approx(tuple(js["disc"]["centre_px_at_time_0"]), abs=1e-3)
    # fast enough to strobe with few sub-frames: 4 sub-frames step further than the disc's size
    speed = math.hypot(mv["u"], mv["v"])
    assert speed / 4 > 2 * js["disc"]["radius_px"] > speed / 64


# ---------------------------------------------------------------- shadows

@pytest.mark.parametrize("name", SHADOW_SCENES)
def test_shadow_truth_matches_ray_traced_geometry(name):
    js = scene(name)
    d = SAMPLES / name
    sh, _ = read(d / js["shadow_truth"])
    ground, _ = read(d / js["receiver"])
    sph = [o for o in js["objects"] if o["type"] == "sphere"][0]
    to_light = -np.array(js["light"]["direction"], float)
    assert np.all(sh["R"] == 0) and np.all(sh["A"] <= ground["A"])
    assert np.array_equal(sh["Z"][sh["A"] > 0], ground["Z"][sh["A"] > 0])
    a = sh["A"]
    pad = np.pad(a, 1, mode="edge")
    neigh = np.stack([pad[1 + dy:H + 1 + dy, 1 + dx:W + 1 + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    g = np.pad(ground["A"], 1, mode="edge")
    gfull = np.stack([g[1 + dy:H + 1 + dy, 1 + dx:W + 1 + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)]).min(0) == 1
    inside = (neigh.min(0) == 1) & gfull
    outside = (neigh.max(0) == 0) & gfull
    assert inside.sum() > 10
    yy, xx = np.mgrid[0:H, 0:W].astype(float) + 0.5
    o, dirs = pixel_rays(js["camera"], xx, yy)
    t = -o[1] / dirs[..., 1]                       # ground plane y = 0
    p = o + t[..., None] * dirs
    oc = p - np.array(sph["centre"])
    b = oc @ to_light
    c = (oc * oc).sum(-1) - sph["radius"] ** 2
    hit = (b * b - c >= 0) & (-b + np.sqrt(np.maximum(b * b - c, 0)) > 0)
    assert np.all(hit[inside]) and not np.any(hit[outside])
    # where the shadow of the sphere centre falls
    x, y = js["shadow_of_sphere_centre"]["pixel"]
    if name == "shadow_sphere":
        assert a[int(y), int(x)] == 1.0


@pytest.mark.parametrize("name", SHADOW_SCENES)
def test_shadow_truth_composite(name):
    js = scene(name)
    d = SAMPLES / name
    caster = rgba(read(d / js["caster"])[0])
    ground = rgba(read(d / js["receiver"])[0])
    sh = read(d / js["shadow_truth"])[0]["A"]
    truth = rgba(read(d / js["truth"])[0])
    dark = ground.copy()
    dark[..., :3] *= (1 - js["shadow_opacity"] * sh)[..., None]
    err = np.abs(over(caster, dark) - truth).max(-1)
    edge = ((caster[..., 3] > 0) & (caster[..., 3] < 1)) | ((sh > 0) & (sh < 1))
    assert err[~edge].max() < 2e-3
    assert np.sqrt((err ** 2).mean()) < 5e-3


# ---------------------------------------------------------------- determinism

def _compare_trees(a: Path, b: Path):
    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.suffix in (".exr", ".json"))
    fb = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file() and p.suffix in (".exr", ".json"))
    assert fa == fb
    for rel in fa:
        if rel.suffix == ".json":
            assert json.loads((a / rel).read_text()).keys() == json.loads((b / rel).read_text()).keys()
            continue
        ca, sa = read(a / rel)
        cb, sb = read(b / rel)
        assert (sa.x, sa.y, sa.width, sa.height) == (sb.x, sb.y, sb.width, sb.height), rel
        for k in ca:
            x, y = ca[k], cb[k]
            with np.errstate(invalid="ignore"):
                same = (x == y) | (np.abs(x - y) <= 1e-3 * np.maximum(1.0, np.abs(x)))
            # bit-identical on one machine; allow rare last-bit libm differences elsewhere
            assert same.mean() > 0.999, (rel, k)


@pytest.mark.slow
def test_generator_is_deterministic(tmp_path):
    out = tmp_path / "regen"
    # the card scenes' edge-refined ray tracing makes this the slowest test (about 4 min under load)
    subprocess.run([sys.executable, str(SAMPLES / "generate.py"), "--out", str(out), "-q"],
                   check=True, timeout=900)
    _compare_trees(SAMPLES, out)
    # byte-for-byte on the same machine run twice
    out2 = tmp_path / "regen2"
    subprocess.run([sys.executable, str(SAMPLES / "generate.py"), "--out", str(out2), "-q",
                    "--only", "silhouettes", "moving_disc"], check=True, timeout=300)
    for sc in ("silhouettes", "moving_disc"):
        for p in (out / sc).iterdir():
            assert p.read_bytes() == (out2 / sc / p.name).read_bytes(), p
