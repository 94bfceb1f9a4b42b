"""Drop-shadow passes: kernels against slow references, geometry against ray-traced truth."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from conftest import SAMPLES, TOL, run_rgbaz
from naive_shadow import (iou, naive_march, naive_silhouette_runs, perspective_camera, sphere_scene,
                          ortho_camera)
from rgbaz.core.errors import InputError, UsageError
from rgbaz.kernels.shadow import march_layer, silhouette_rows
from rgbaz.core.model import Window
from rgbaz.ops.shadow import (ShadowOptions, caster_interval, drop_shadow, light_offsets, outline_edges,
                              shadow_layer)

BACK_LIGHT = (-0.35, -1.0, -0.8)


def alpha_of(layer, opacity=0.7):
    return layer.rgba[..., 3].astype(np.float64) / opacity


@pytest.fixture(scope="module")
def back_scene():
    return sphere_scene(light=("directional", BACK_LIGHT))


@pytest.fixture(scope="module")
def front_scene():
    cam = perspective_camera((0.8, 2.4, -7.5), (0.0, 0.5, 0.0), 40.0, Window(0, 0, 95, 95))
    c2w = cam.camera_to_world
    light = tuple(c2w[2, :3] + 0.12 * c2w[0, :3] - 0.10 * c2w[1, :3])
    return sphere_scene(light=("directional", light)), light


# --------------------------------------------------------------------------- kernels vs references

@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.booleans(), st.booleans())
def test_march_matches_reference(seed, round_edges, perspective_layer):
    rng = np.random.default_rng(seed)
    h, w = 9, 11
    display = Window(0, 0, w - 1, h - 1)
    if perspective_layer:
        cam = perspective_camera((0.3, 2.0, -4.0), (0.0, 1.0, 0.0), 50.0, display)
    else:
        cam = ortho_camera((0.0, 1.0, -4.0), (0.0, 1.0, 0.0), 1.5, display, up=(0.0, 1.0, 0.0))
    alpha = np.where(rng.random((h, w)) < 0.6, rng.random((h, w)), 0.0)
    alpha[rng.random((h, w)) < 0.4] = 1.0
    zf = np.where(alpha > 0, 3.5 + rng.random((h, w)), np.inf)
    zb = np.where(alpha > 0, zf + rng.random((h, w)), -np.inf)
    edge = outline_edges(alpha)
    bbox = np.array([-3.0, 3.0, -1.0, 4.0, 3.4, 5.1])
    lc = np.eye(4)
    ln = cam.camera_to_ndc
    lwin = cam.window_params
    for _ in range(20):
        g = np.array([rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(4, 7)])
        d = rng.normal(size=3)
        t_hi = np.inf if rng.random() < 0.5 else float(rng.uniform(0.5, 5))
        step = float(rng.choice([0.25, 0.5, 1.0]))
        got = march_layer(g[0], g[1], g[2], d[0], d[1], d[2], t_hi, lc, ln, lwin, 0, 0, zf, zb, alpha, edge,
                          bbox, step, round_edges)
        want = naive_march(g, d, t_hi, lc, ln, lwin, (0, 0), zf, zb, alpha, edge, bbox, step)
        if round_edges:
            # the round-edge profile only narrows outline intervals (checked exactly below)
            assert got <= want + TOL
        else:
            assert abs(got - want) <= TOL


def test_round_edges_only_narrow_outline_pixels():
    """With round edges an outline pixel's interval shrinks towards the outline, never grows."""
    alpha = np.zeros((3, 5))
    alpha[:, 2:] = 1.0
    alpha[:, 1] = 0.5
    edge = outline_edges(alpha)
    assert edge[1, 1, 0] > 0.99 and abs(edge[1, 1, 2]) < 1e-12  # inward normal +x, edge through the centre
    zf = np.where(alpha > 0, 4.0, np.inf)
    zb = np.where(alpha > 0, 6.0, -np.inf)
    display = Window(0, 0, 4, 2)
    cam = ortho_camera((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), 2.5, display, up=(0.0, 1.0, 0.0))
    bbox = np.array([-10, 10, -10, 10, 3.9, 6.1])
    # a ray along the view direction at camera depth band [4.0, 4.4] through the outline pixel's covered half
    for frac, hit_round in ((0.55, False), (0.95, True)):
        x = -2.5 + (1 + frac) * 1.0  # pixel column 1, fraction frac across it
        args = (x, 0.0, 4.0, 0.0, 0.0, 1.0, 0.4, np.eye(4), cam.camera_to_ndc, cam.window_params, 0, 0,
                zf, zb, alpha, edge, bbox, 0.5)
        assert march_layer(*args, False) == 1.0
        assert march_layer(*args, True) == (1.0 if hit_round else 0.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 1), st.floats(1, 50)), min_size=1, max_size=24), st.booleans())
def test_silhouette_runs_match_reference(pix, closest):
    alpha = np.array([[p[0] if p[0] > 0.05 else 0.0 for p in pix]])
    z = np.array([[p[1] for p in pix]])
    out = np.empty_like(z)
    wt = np.empty_like(z)
    zeros = np.zeros_like(z)
    silhouette_rows(z, alpha, zeros, zeros, False, closest, out, wt)
    want, want_w = naive_silhouette_runs(z[0].tolist(), alpha[0].tolist(), closest)
    cov = alpha[0] > 0
    np.testing.assert_allclose(out[0][cov], np.array(want)[cov], rtol=1e-12, atol=TOL)
    np.testing.assert_array_equal(wt[0][cov], np.array(want_w)[cov])


def test_mirror_back_of_an_orthographic_sphere():
    """Mirror thickness of an orthographic sphere: the back depth at the centre is close to zc + r."""
    sc = sphere_scene(camera=ortho_camera((0.0, 1.3, -6.0), (0.0, 1.3, 0.3), 1.2, Window(0, 0, 63, 63),
                                          up=(0.0, 1.0, 0.0)), light_view=False)
    alpha, zf, zb = caster_interval(sc.caster, "mirror", camera=sc.camera)
    zc = 6.3
    centre = zb[31:33, 31:33]
    np.testing.assert_allclose(centre, zc + 0.75, atol=0.06)
    _, zf0, zb0 = caster_interval(sc.caster, "none", camera=sc.camera)
    assert np.all(zb0[alpha > 0] - zf0[alpha > 0] < zb[alpha > 0] - zf[alpha > 0] + 1e-9)


def test_light_offsets_lie_on_the_disc():
    off = light_offsets(8, 0.4)
    r = np.hypot(off[:, 0], off[:, 1])
    assert r.max() <= 0.2 + 1e-12 and r.max() > 0.15
    assert abs(off[:, 0].mean()) < 1e-9 and abs(off[:, 1].mean()) < 1e-9
    assert np.all(light_offsets(4, 0.0) == 0)


# --------------------------------------------------------------------------- accuracy against ray tracing

def test_mirror_against_ray_traced_back_light(back_scene):
    sh = shadow_layer([back_scene.caster], ShadowOptions(light_dir=BACK_LIGHT), receiver=back_scene.ground)
    assert iou(alpha_of(sh), back_scene.truth) >= 0.88


def test_none_is_too_small_for_a_back_light(back_scene):
    sh = shadow_layer([back_scene.caster], ShadowOptions(light_dir=BACK_LIGHT, thickness="none"),
                      receiver=back_scene.ground)
    a = alpha_of(sh)
    assert a.sum() < 0.8 * back_scene.truth.sum()


def test_light_view_against_ray_traced(back_scene):
    sh = shadow_layer([back_scene.caster], ShadowOptions(light_dir=BACK_LIGHT), light_view=back_scene.light_view,
                      receiver=back_scene.ground)
    assert iou(alpha_of(sh), back_scene.truth) >= 0.97
    # the light view alone gives the light too
    sh2 = shadow_layer([back_scene.caster], ShadowOptions(), light_view=back_scene.light_view,
                       receiver=back_scene.ground)
    assert iou(alpha_of(sh2), alpha_of(sh)) >= 0.995


def test_mirror_with_light_near_the_camera(front_scene):
    scene, light = front_scene
    sh = shadow_layer([scene.caster], ShadowOptions(light_dir=light), receiver=scene.ground)
    assert iou(alpha_of(sh), scene.truth) >= 0.95


@pytest.mark.parametrize("name,min_iou", [("shadow_sphere", {"mirror": 0.88, "lightview": 0.97}),
                                          ("shadow_sphere_frontlight", {"mirror": 0.95, "lightview": 0.97})])
def test_sample_layers(name, min_iou):
    d = SAMPLES / name
    if not (d / "scene.json").exists():
        pytest.skip(f"sample_layers/{name} not generated")
    from rgbaz.io.exr import read_layer
    from rgbaz.ops.align import pad_layer
    from rgbaz.ops.shadow import read_light_view

    scene = json.loads((d / "scene.json").read_text())
    full = lambda layer: pad_layer(layer, layer.display_window)  # noqa: E731
    caster, ground = read_layer(str(d / "caster.exr")), read_layer(str(d / "ground.exr"))
    truth = full(read_layer(str(d / "shadow_truth.exr"))).rgba[..., 3].astype(np.float64)
    truth_comp = full(read_layer(str(d / "truth.exr"))).rgba.astype(np.float64)
    opts = ShadowOptions(light_dir=tuple(scene["light"]["direction"]), opacity=scene["shadow_opacity"])
    rmse = {}
    for model, lv in (("none", None), ("mirror", None),
                      ("lightview", read_light_view(str(d / "light_view.exr")))):
        o = replace(opts, thickness=model) if model != "lightview" else opts
        sh = shadow_layer([caster], o, light_view=lv, receiver=ground)
        if model in min_iou:
            assert iou(full(sh).rgba[..., 3].astype(np.float64) / o.opacity, truth) >= min_iou[model], model
        comp = full(drop_shadow([caster], o, light_view=lv, receiver=ground, onto=ground))
        rmse[model] = math.sqrt(float(np.mean((comp.rgba.astype(np.float64) - truth_comp) ** 2)))
    # the composite's error falls as the model of the hidden side improves
    assert rmse["lightview"] < rmse["mirror"] <= rmse["none"] + 1e-4, rmse
    assert rmse["mirror"] < 0.02 and rmse["lightview"] < 0.004, rmse


# --------------------------------------------------------------------------- behaviour

def test_overhead_light_project_equals_flatten_and_is_the_disc():
    sc = sphere_scene(light=("directional", (0.0, -1.0, 0.0)), light_view=False)
    proj = shadow_layer([sc.caster], ShadowOptions(light_dir=(0.0, -3.0, 0.0)), receiver=sc.ground)
    flat = shadow_layer([sc.caster], ShadowOptions(method="flatten"), receiver=sc.ground)
    np.testing.assert_allclose(alpha_of(proj), alpha_of(flat), atol=TOL)
    assert iou(alpha_of(flat), sc.truth) >= 0.9


def test_point_light_close_gives_a_larger_shadow():
    centre = np.array([0.0, 1.3, 0.3])
    sizes = []
    for dist in (1.5, 30.0):
        pos = tuple(centre + dist * np.array([0.35, 1.0, 0.8]) / np.linalg.norm([0.35, 1.0, 0.8]))
        sc = sphere_scene(light=("point", pos), light_view=False)
        sh = shadow_layer([sc.caster], ShadowOptions(light_pos=pos), receiver=sc.ground)
        assert iou(alpha_of(sh), sc.truth) >= 0.85
        sizes.append(alpha_of(sh).sum())
    assert sizes[0] > 1.3 * sizes[1]


def test_blob_grows_with_height_and_hard_edge_at_softness_zero():
    areas, partial = [], []
    for y in (1.0, 2.5):
        sc = sphere_scene(centre=(0.0, y, 0.3), light_view=False)
        soft = shadow_layer([sc.caster], ShadowOptions(method="blob", softness=0.6))
        a = alpha_of(soft)
        areas.append(float((a > 1e-3).sum()))
        hard = alpha_of(shadow_layer([sc.caster], ShadowOptions(method="blob", softness=0.0)))
        partial.append(((hard > 0.01) & (hard < 0.99)).sum() / max(1, (hard > 0.01).sum()))
        assert np.all(hard <= 1 + 1e-3)
        soft_partial = ((a > 0.01) & (a < 0.99)).sum() / max(1, (a > 0.01).sum())
        assert soft_partial > 2 * partial[-1]
    assert areas[1] > 1.2 * areas[0]
    assert max(partial) < 0.35  # a hard blob is partial only on its outline pixels


def test_softness_makes_a_penumbra_that_grows_with_height():
    widths = []
    for y in (1.0, 2.2):
        sc = sphere_scene(centre=(0.0, y, 0.3), light=("directional", (0.0, -1.0, 0.0)), light_view=False)
        a = alpha_of(shadow_layer([sc.caster], ShadowOptions(method="flatten", softness=0.3, samples=6)))
        widths.append(((a > 0.05) & (a < 0.95)).sum())
        hard = alpha_of(shadow_layer([sc.caster], ShadowOptions(method="flatten")))
        assert ((hard > 0.05) & (hard < 0.95)).sum() < widths[-1]
    assert widths[1] > widths[0]


@pytest.mark.parametrize("options", [ShadowOptions(method="flatten", softness=0.3, samples=6),
                                     ShadowOptions(method="blob", softness=0.2),
                                     ShadowOptions(method="project", light_dir=BACK_LIGHT, softness=0.1, samples=4)])
def test_progress_bands_change_no_byte(options, monkeypatch):
    """The shadow pass runs in bands of rows for its progress reports: one band, seven or the default
    twenty give the same bytes (rows are independent)."""
    import rgbaz.ops.shadow as shadow_ops

    sc = sphere_scene(centre=(0.0, 1.4, 0.3), light=("directional", (0.3, -1.0, 0.2)), light_view=False)
    layers = []
    for steps in (1, 7, shadow_ops.PROGRESS_STEPS):
        monkeypatch.setattr(shadow_ops, "PROGRESS_STEPS", steps)
        layers.append(shadow_layer([sc.caster], options))
    assert layers[0].rgba[..., 3].any()
    for other in layers[1:]:
        assert other.data_window == layers[0].data_window
        np.testing.assert_array_equal(other.rgba.view(np.uint32), layers[0].rgba.view(np.uint32))
        np.testing.assert_array_equal(other.z.view(np.uint32), layers[0].z.view(np.uint32))


def test_opacity_colour_and_z():
    sc = sphere_scene(light=("directional", (0.0, -1.0, 0.0)), light_view=False)
    sh = shadow_layer([sc.caster], ShadowOptions(method="flatten", opacity=0.5, color=(0.2, 0.1, 0.0)))
    a = sh.rgba[..., 3].astype(np.float64)
    assert abs(a.max() - 0.5) < 1e-3
    np.testing.assert_allclose(sh.rgba[..., 0].astype(np.float64), 0.2 * a, atol=2e-3)
    zplane = sc.ground.z
    inside = a > 0
    # closest filter: the shadow's Z is the plane's nearest depth inside the pixel
    assert np.all(sh.z[inside] <= zplane[inside] * (1 + 1e-5))
    assert np.all(np.isinf(sh.z[~inside]))


def test_receiver_keeps_shadows_off_other_objects(back_scene):
    recv = back_scene.ground
    raised = recv.z.copy()
    raised[:, :48] *= 0.9  # the left half of the "ground" is something else, not on the plane
    from dataclasses import replace
    other = replace(recv, z=raised)
    sh = shadow_layer([back_scene.caster], ShadowOptions(light_dir=BACK_LIGHT), receiver=other)
    a = alpha_of(sh)
    assert np.all(a[:, :48] == 0) and a[:, 48:].sum() > 10
    assert np.all(np.isinf(sh.z[a == 0]))


def test_light_below_the_plane_gives_no_shadow_and_says_so():
    sc = sphere_scene(light_view=False)
    said = []
    sh = shadow_layer([sc.caster], ShadowOptions(light_dir=(0.0, 1.0, 0.2)), warn=said.append)
    assert np.all(sh.rgba == 0) and said and "below the ground plane" in said[0]
    said.clear()
    sh = shadow_layer([sc.caster], ShadowOptions(light_pos=(0.0, -2.0, 0.0)), warn=said.append)
    assert np.all(sh.rgba == 0) and said


def test_grazing_light_stays_finite_and_bounded():
    """A light nearly in the plane: the shadow of a sphere resting on it runs to the horizon."""
    sc = sphere_scene(centre=(0.0, 0.75, 0.3), light_view=False, cam_pos=(0.0, 3.0, -9.0))
    for tilt in (1e-3, 1e-7):
        d = (0.05, -tilt, 1.0)
        sh = shadow_layer([sc.caster], ShadowOptions(light_dir=d))
        a = sh.rgba[..., 3].astype(np.float64)
        assert np.all(np.isfinite(a)) and a.max() <= 0.7 + 1e-3 and a.sum() > 0
        assert np.all(np.isfinite(sh.z[a > 0]))


def test_camera_along_the_plane_horizon():
    """Camera level with the ground: the sky gets alpha 0 and the shadow is still right."""
    cam = perspective_camera((0.0, 0.6, -6.0), (0.0, 0.6, 0.0), 50.0, Window(0, 0, 95, 95))
    sc = sphere_scene(camera=cam, light=("directional", BACK_LIGHT), light_view=False)
    sh = shadow_layer([sc.caster], ShadowOptions(light_dir=BACK_LIGHT))
    a = alpha_of(sh)
    assert np.all(a[:47] == 0)
    assert iou(a, sc.truth) >= 0.8


def test_camera_across_the_plane_looking_down():
    cam = perspective_camera((0.0, 8.0, 0.3), (0.0, 0.0, 0.3), 40.0, Window(0, 0, 95, 95), up=(0.0, 0.0, 1.0))
    light = (0.3, -1.0, 0.2)
    sc = sphere_scene(camera=cam, light=("directional", light), light_view=False)
    sh = shadow_layer([sc.caster], ShadowOptions(light_dir=light), receiver=sc.ground)
    assert iou(alpha_of(sh), sc.truth) >= 0.88


def test_caster_partly_outside_the_frame():
    sc = sphere_scene(centre=(3.0, 1.3, 0.3), light=("directional", (0.0, -1.0, 0.0)), light_view=False)
    said = []
    sh = shadow_layer([sc.caster], ShadowOptions(method="flatten"), warn=said.append)
    a = alpha_of(sh)
    assert any("edge of its data window" in m for m in said)
    assert np.all(np.isfinite(a)) and a.sum() > 0
    assert np.all(a <= 1 + 1e-3)
    # the visible part of the sphere still casts its part of the disc
    assert iou(a, sc.truth * (a > 0)) >= 0.8


def test_several_casters_and_bad_inputs(back_scene):
    two = shadow_layer([back_scene.caster, back_scene.caster], ShadowOptions(light_dir=BACK_LIGHT))
    one = shadow_layer([back_scene.caster], ShadowOptions(light_dir=BACK_LIGHT))
    assert np.all(alpha_of(two) >= alpha_of(one) - 1e-3)
    with pytest.raises(UsageError, match="needs a light"):
        shadow_layer([back_scene.caster], ShadowOptions())
    with pytest.raises(UsageError):
        shadow_layer([back_scene.caster], ShadowOptions(light_dir=(0, -1, 0), light_pos=(0, 1, 0)))
    from dataclasses import replace
    bare = replace(back_scene.caster, attributes={}, name="bare.exr")
    with pytest.raises(InputError, match="bare.exr: .*--camera-matrix and --camera-fov"):
        shadow_layer([bare], ShadowOptions(light_dir=BACK_LIGHT))


def test_nan_and_inf_depth_do_not_make_nan(back_scene):
    from dataclasses import replace
    z = back_scene.caster.z.copy()
    z[40:42, 40:60] = np.nan
    z[44, 40:60] = np.inf
    z[46, 40:60] = 0.0
    bad = replace(back_scene.caster, z=z)
    sh = shadow_layer([bad], ShadowOptions(light_dir=BACK_LIGHT))
    assert np.all(np.isfinite(sh.rgba.astype(np.float64)))


def test_cli_shadow_and_onto(tmp_path, back_scene):
    from rgbaz.io.exr import read_layer, write_layer

    caster = tmp_path / "caster.exr"
    ground = tmp_path / "ground.exr"
    write_layer(back_scene.caster, str(caster))
    write_layer(back_scene.ground, str(ground))
    out = tmp_path / "shadow.exr"
    p = run_rgbaz("shadow", caster, "--light-dir", ",".join(map(str, BACK_LIGHT)), "--receiver", ground,
                  "-o", out)
    assert p.returncode == 0, p.stderr
    sh = read_layer(str(out))
    assert iou(sh.rgba[..., 3].astype(np.float64) / 0.7, back_scene.truth) >= 0.88
    comp = tmp_path / "comp.exr"
    p = run_rgbaz("shadow", caster, "--light-dir", ",".join(map(str, BACK_LIGHT)), "--onto", ground, "-o", comp)
    assert p.returncode == 0, p.stderr
    c = read_layer(str(comp)).rgba.astype(np.float64)
    g = back_scene.ground.rgba.astype(np.float64)
    dark = back_scene.truth > 0.99
    dark &= back_scene.caster.rgba[..., 3] == 0
    assert dark.sum() > 20
    # in the shadow the ground shows through at 1 - opacity
    close = np.all(np.abs(c[dark][:, :3] - 0.3 * g[dark][:, :3]) < 0.02, axis=1)
    assert close.mean() > 0.98
    p = run_rgbaz("shadow", caster, "-o", tmp_path / "x.exr")
    assert p.returncode == 2 and "needs a light" in p.stderr and len(p.stderr.strip().splitlines()) == 1
