"""Billboard cards (docs/cards.md): placement, facing modes, coverage, Z, textures, loops, paths, lists, deep,
bad input; the kernel against the slow reference (naive_card.py)."""
from __future__ import annotations

import json
import os
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import run_rgbaz
from naive_card import render_naive
from naive_shadow import look_at
from rgbaz.core.camera import Camera
from rgbaz.core.errors import InputError, UsageError
from rgbaz.core.model import Layer, Window
from rgbaz.ops import cards as C


# ---------------------------------------------------------------- helpers

def ortho_camera(w2c, half_width, display: Window) -> Camera:
    hw = half_width
    hh = hw * display.height / display.width
    c2n = np.array([[0.5 / hw, 0, 0, 0], [0, -0.5 / hh, 0, 0], [0, 0, 1, 0], [0.5, 0.5, 0, 1]])
    return Camera(np.asarray(w2c, float), np.asarray(w2c, float) @ c2n, display)


def reference(cam: Camera) -> C.Reference:
    return C.Reference(cam, cam.display_window, cam.display_window,
                       {"worldToCamera": cam.world_to_camera, "worldToNDC": cam.world_to_ndc})


def solid(h=8, w=8, rgba=(0.8, 0.4, 0.2, 1.0)) -> C.Texture:
    px = np.empty((h, w, 4), np.float32)
    px[...] = rgba
    return C.texture_from_array(px, unassociated=True, encoded=False)


def pattern(h=64, w=48, seed=3) -> np.ndarray:
    """A premultiplied texture with detail at every scale and a soft-edged alpha."""
    y, x = np.mgrid[0:h, 0:w] + 0.5
    rng = np.random.default_rng(seed)
    noise = rng.random((h, w))
    a = np.clip(1.3 - 1.6 * np.hypot(x / w - 0.5, y / h - 0.5) * 2, 0, 1) * (0.6 + 0.4 * noise)
    rgb = np.stack([0.5 + 0.5 * np.sin(x / 3.1), 0.5 + 0.5 * np.cos(y / 4.7), noise], axis=-1)
    return np.concatenate([rgb * a[..., None], a[..., None]], axis=-1).astype(np.float32)


def full(layer: Layer, window: Window):
    """rgba (float64) and z of a flat layer over ``window``, empty outside its data window."""
    rgba = np.zeros(window.shape + (4,))
    z = np.full(window.shape, np.inf)
    dw = layer.data_window.intersect(window)
    if not dw.is_empty:
        ys, xs = dw.slices_in(window)
        ly, lx = dw.slices_in(layer.data_window)
        rgba[ys, xs] = layer.rgba[ly, lx]
        z[ys, xs] = layer.z[ly, lx]
    return rgba, z


def one(cam, frame, tex, **kw):
    return C.render([C.Placed(frame, tex, **kw)], reference(cam))


SMALL = Window(0, 0, 63, 47)


def write_reference(path, cam: Camera | None, display=SMALL, attrs=None):
    from rgbaz.io.exr import write_layer

    attributes = dict(attrs or {})
    if cam is not None:
        attributes.update(worldToCamera=cam.world_to_camera, worldToNDC=cam.world_to_ndc)
    w = Window(display.x0, display.y0, display.x0, display.y0)
    layer = Layer(np.zeros((1, 1, 4), np.float16), np.full((1, 1), np.inf, np.float32), w, display,
                  attributes=attributes)
    write_layer(layer, str(path))
    return str(path)


def write_png(path, rgba8):
    import OpenImageIO as oiio

    h, w, n = rgba8.shape
    out = oiio.ImageOutput.create(str(path))
    assert out is not None, oiio.geterror()
    spec = oiio.ImageSpec(w, h, n, "uint8")
    spec.attribute("oiio:UnassociatedAlpha", 1)  # the values are straight colour, as PNG stores them
    out.open(str(path), spec)
    out.write_image(np.ascontiguousarray(rgba8, np.uint8))
    out.close()
    return str(path)


CAM90 = Camera.from_fov(90.0, np.eye(4), Window(0, 0, 99, 99))     # pixel = 0.02 * depth


# ---------------------------------------------------------------- placement and projection

def test_view_plane_card_at_known_position_covers_expected_pixels():
    # at depth 10 a pixel is 0.2 world units; a 2 x 2 card centred at (1, 1) spans pixels [50, 60) x [40, 50)
    fr = C.card_frame(CAM90, (1.0, 1.0, 10.0), 2.0, 2.0, facing="view-plane")
    out = one(CAM90, fr, solid())
    assert out.data_window == Window(50, 40, 59, 49)
    a = out.rgba[..., 3]
    assert np.allclose(a, 1.0, atol=1e-9)
    assert np.allclose(out.z, 10.0, rtol=1e-12)
    assert np.allclose(out.rgba[..., :3], [0.8, 0.4, 0.2], atol=1e-6)


def test_edge_coverage_is_the_exact_area():
    # 2.1 wide: edges at pixel 49.75 and 60.25 (and rows 39.75, 50.25): a quarter of the edge pixels
    fr = C.card_frame(CAM90, (1.0, 1.0, 10.0), 2.1, 2.1, facing="view-plane")
    rgba, _ = full(one(CAM90, fr, solid(rgba=(1, 1, 1, 1))), CAM90.display_window)
    a = rgba[..., 3]
    assert a[45, 49] == pytest.approx(0.25, abs=1e-9)
    assert a[45, 60] == pytest.approx(0.25, abs=1e-9)
    assert a[39, 55] == pytest.approx(0.25, abs=1e-9)
    assert a[39, 49] == pytest.approx(0.0625, abs=1e-9)
    assert a.sum() == pytest.approx(10.5 * 10.5, abs=1e-6)
    # a card rolled 30 degrees: the area is still exact
    fr = C.card_frame(CAM90, (0.0, 0.0, 10.0), 2.0, 1.0, facing="view-plane", roll=30.0)
    rgba, _ = full(one(CAM90, fr, solid(rgba=(1, 1, 1, 1))), CAM90.display_window)
    assert rgba[..., 3].sum() == pytest.approx(10.0 * 5.0, abs=1e-6)
    assert 0 < np.count_nonzero((rgba[..., 3] > 0) & (rgba[..., 3] < 1))


def test_texture_orientation_unmirrored_from_the_front():
    # a 2 x 2 texture: red top-left, green top-right, blue bottom-left, white bottom-right
    tex = np.zeros((2, 2, 4), np.float32)
    tex[0, 0], tex[0, 1], tex[1, 0], tex[1, 1] = (1, 0, 0, 1), (0, 1, 0, 1), (0, 0, 1, 1), (1, 1, 1, 1)
    t = C.texture_from_array(tex, unassociated=False, encoded=False)
    for facing in ("camera", "view-plane", "cylindrical"):
        fr = C.card_frame(CAM90, (0.0, 0.0, 10.0), 4.0, 4.0, facing=facing)
        rgba, _ = full(one(CAM90, fr, t), CAM90.display_window)
        assert rgba[42, 42, :3].tolist() == pytest.approx([1, 0, 0], abs=1e-6), facing     # top-left red
        assert rgba[42, 57, :3].tolist() == pytest.approx([0, 1, 0], abs=1e-6), facing     # top-right green
        assert rgba[57, 42, :3].tolist() == pytest.approx([0, 0, 1], abs=1e-6), facing     # bottom-left blue
    # seen from the back (a fixed normal facing away) the image is mirrored
    fr = C.card_frame(CAM90, (0.0, 0.0, 10.0), 4.0, 4.0, facing="fixed", normal=(0, 0, 1))
    rgba, _ = full(one(CAM90, fr, t), CAM90.display_window)
    assert rgba[42, 42, :3].tolist() == pytest.approx([0, 1, 0], abs=1e-6)


def test_mirrored_camera_matrices_still_give_an_upright_unmirrored_card():
    # a camera whose camera-space x axis points left (det worldToCamera < 0), its projection flipped to match
    # (the same image of the world: worldToNDC is CAM90's)
    cam = Camera(np.diag([-1.0, 1.0, 1.0, 1.0]), CAM90.world_to_ndc, CAM90.display_window)
    tex = np.zeros((1, 2, 4), np.float32)
    tex[0, 0], tex[0, 1] = (1, 0, 0, 1), (0, 1, 0, 1)
    t = C.texture_from_array(tex, unassociated=False, encoded=False)
    for facing in ("camera", "view-plane"):
        rgba, _ = full(one(cam, C.card_frame(cam, (0.0, 0.0, 10.0), 4.0, 2.0, facing=facing), t),
                       cam.display_window)
        assert rgba[50, 42, 0] == pytest.approx(1.0) and rgba[50, 57, 1] == pytest.approx(1.0), facing


@pytest.mark.parametrize("facing", ["camera", "cylindrical", "fixed"])
def test_facing_modes_agree_on_the_optical_axis(facing):
    cam = Camera.from_fov(50.0, look_at((0.3, 1.2, -4.0), (0.3, 1.2, 5.0)), Window(0, 0, 79, 59))
    tex = C.texture_from_array(pattern(), unassociated=False, encoded=False)
    at = (0.3, 1.2, 3.0)
    ref = one(cam, C.card_frame(cam, at, 1.5, 2.0, facing="view-plane", roll=10.0), tex)
    fr = C.card_frame(cam, at, 1.5, 2.0, facing=facing, normal=(0, 0, -1), roll=10.0)
    out = one(cam, fr, tex)
    assert out.data_window == ref.data_window
    np.testing.assert_allclose(out.rgba, ref.rgba, atol=1e-6)
    np.testing.assert_allclose(out.z, ref.z, rtol=1e-9)


def test_cylindrical_keeps_world_up_and_camera_mode_tilts():
    cam = Camera.from_fov(45.0, look_at((0.0, 6.0, -8.0), (0.0, 0.0, 0.0)), Window(0, 0, 63, 63))
    view = C.View(cam)
    cyl = C.card_frame(view, (1.0, 0.0, 0.5), 1.0, 2.0, facing="cylindrical", anchor="bottom")
    assert cyl.up == pytest.approx([0, 1, 0])
    assert cyl.normal[1] == pytest.approx(0.0, abs=1e-12)
    to_cam = np.array([0.0, 6.0, -8.0]) - cyl.centre
    horizontal = np.array([to_cam[0], 0.0, to_cam[2]]) / np.hypot(to_cam[0], to_cam[2])
    assert cyl.normal == pytest.approx(horizontal)
    # the base sits on --at
    assert cyl.centre - cyl.up * 1.0 == pytest.approx([1.0, 0.0, 0.5])
    sph = C.card_frame(view, (1.0, 0.0, 0.5), 1.0, 2.0, facing="camera", anchor="bottom")
    to_cam = np.array([0.0, 6.0, -8.0]) - sph.centre      # from its own centre
    assert sph.normal == pytest.approx(to_cam / np.linalg.norm(to_cam), abs=1e-9)
    assert sph.centre - sph.up * 1.0 == pytest.approx([1.0, 0.0, 0.5])
    assert sph.up[1] < 0.95 and abs(sph.up @ sph.normal) < 1e-12
    assert np.cross(sph.up, [0, 1, 0]) @ sph.normal == pytest.approx(0.0, abs=1e-12)  # up in the vertical plane
    # a different world up: cards stand along +z
    cz = C.card_frame(view, (0.0, 0.0, 0.0), 1.0, 1.0, facing="cylindrical", up=(0, 0, 1))
    assert cz.up == pytest.approx([0, 0, 1]) and cz.normal[2] == pytest.approx(0.0, abs=1e-12)


def test_roll_turns_counter_clockwise_about_the_anchor():
    fr = C.card_frame(CAM90, (0.0, 0.0, 10.0), 2.0, 4.0, facing="view-plane", anchor="bottom", roll=90.0)
    # rolled 90 degrees counter-clockwise: the card's up points to the image's left, its base stays at --at
    assert fr.up == pytest.approx([-1, 0, 0], abs=1e-12)
    assert fr.centre == pytest.approx([-2.0, 0.0, 10.0])


def test_orthographic_camera():
    cam = ortho_camera(look_at((0, 0, -10), (0, 0, 0)), 2.0, Window(0, 0, 79, 59))
    fr = C.card_frame(cam, (0.5, 0.0, 0.0), 1.0, 1.0, facing="camera")
    assert fr.normal == pytest.approx([0, 0, -1])       # along the view direction, not towards a point
    out = one(cam, fr, solid(rgba=(1, 1, 1, 1)))
    # 80 px across 4 world units: 20 px per unit; the card spans x in [0, 1] -> pixels [40, 60)
    assert out.rgba[..., 3].sum() == pytest.approx(400.0, abs=1e-6)
    assert out.data_window.x0 == 40 and out.data_window.x1 == 59
    assert np.allclose(out.z, 10.0)


def test_z_is_the_closest_depth_of_the_plane_in_each_pixel():
    cam = Camera.from_fov(60.0, look_at((0, 0.5, -5), (0, 0, 0)), Window(0, 0, 47, 39))
    fr = C.card_frame(cam, (0.2, 0.0, 1.0), 3.0, 2.0, facing="fixed", normal=(0.8, 0.3, -1.0), roll=20.0)
    out = one(cam, fr, solid(rgba=(1, 1, 1, 1)))
    rgba, z = full(out, cam.display_window)
    inside = rgba[..., 3] == 1.0
    assert inside.sum() > 100
    yy, xx = np.nonzero(inside)
    # the plane's depth at the pixel corners, from the world geometry
    n = fr.normal
    depths = []
    for dx in (0, 1):
        for dy in (0, 1):
            a, b = cam.sight_lines(xx + dx, yy + dy)
            c2w = cam.camera_to_world
            o = a @ c2w[:3, :3] + c2w[3, :3]
            d = b @ c2w[:3, :3]
            t = ((fr.centre - o) @ n) / (d @ n)
            depths.append(t)          # b has camera z 1: the line parameter is the camera depth
    np.testing.assert_allclose(z[inside], np.min(depths, axis=0), rtol=1e-6)


# ---------------------------------------------------------------- against the slow reference

CASES = [
    # (camera position, target, at, size, facing, normal, roll, texture size)
    ((0.0, 1.0, -5.0), (0, 0.5, 0), (0.3, 0.6, 0.5), (1.6, 2.0), "fixed", (0.7, 0.1, -1.0), 25.0, (48, 64)),
    ((1.5, 2.0, -4.0), (0, 0.5, 0), (-0.4, 0.2, 0.0), (1.0, 1.0), "camera", None, -40.0, (256, 256)),
    ((0.0, 0.4, -3.0), (0, 0.5, 0), (0.0, 0.5, -1.0), (1.2, 0.9), "cylindrical", None, 0.0, (8, 6)),
]


@pytest.mark.parametrize("case", CASES, ids=["oblique", "minified-rolled", "magnified"])
def test_kernel_matches_supersampled_reference(case):
    pos, target, at, size, facing, normal, roll, (tw, th) = case
    cam = Camera.from_fov(50.0, look_at(pos, target), Window(0, 0, 63, 47))
    texels = pattern(th, tw)
    tex = C.texture_from_array(texels, unassociated=False, encoded=False)
    fr = C.card_frame(cam, at, *size, facing=facing, normal=normal, roll=roll)
    out = C.render([C.Placed(fr, tex)], reference(cam), quality=C.Quality.named("high"))
    rgba, z = full(out, cam.display_window)
    ref_rgba, ref_z = render_naive(cam, fr, texels, cam.display_window, n=24)
    err = rgba - ref_rgba
    assert np.sqrt((err ** 2).mean()) < 1e-3, np.sqrt((err ** 2).mean())
    assert np.abs(err).max() < 0.05
    # Z: the kernel's is the exact minimum over the covered polygon, the reference's over its samples
    both = np.isfinite(z) & np.isfinite(ref_z)
    assert both.sum() > 50
    assert np.all(z[both] <= ref_z[both] * (1 + 1e-9))
    assert np.all(ref_z[both] - z[both] <= 0.02 * z[both])


def test_default_quality_close_to_reference_and_draft_cheaper():
    cam = Camera.from_fov(50.0, look_at((0.5, 0.8, -4.0), (0, 0.4, 0)), Window(0, 0, 63, 47))
    texels = pattern(128, 128, seed=5)
    tex = C.texture_from_array(texels, unassociated=False, encoded=False)
    fr = C.card_frame(cam, (0.0, 0.4, 0.0), 1.2, 1.2, facing="camera", roll=15.0)
    ref_rgba, _ = render_naive(cam, fr, texels, cam.display_window, n=24)
    errs = {}
    for q in ("draft", "normal", "high"):
        rgba, _ = full(C.render([C.Placed(fr, tex)], reference(cam), quality=C.Quality.named(q)),
                       cam.display_window)
        errs[q] = float(np.sqrt(((rgba - ref_rgba) ** 2).mean()))
    assert errs["high"] < 1e-3 and errs["normal"] < 2e-3 and errs["draft"] < 1e-2


def test_far_card_is_filtered_not_aliased():
    """A 512-texel checker seen 1:40 must come out grey (its mean), not as a moire of its texels."""
    n = 512
    y, x = np.mgrid[0:n, 0:n]
    chk = ((x + y) % 2).astype(np.float32)
    tex = np.stack([chk, chk, chk, np.ones_like(chk)], axis=-1)
    t = C.texture_from_array(tex, unassociated=False, encoded=False)
    fr = C.card_frame(CAM90, (0.0, 0.0, 100.0), 25.6, 25.6, facing="camera", roll=7.0)   # ~13 px
    rgba, _ = full(one(CAM90, fr, t), CAM90.display_window)
    inner = rgba[..., 3] > 0.999
    assert inner.sum() > 50
    np.testing.assert_allclose(rgba[inner, :3], 0.5, atol=0.01)


# ---------------------------------------------------------------- textures

def test_mip_levels_are_area_averages_of_any_size():
    rng = np.random.default_rng(0)
    img = rng.random((5, 7, 4)).astype(np.float32)
    levels = C.mip_levels(img)
    assert [lv.shape[:2] for lv in levels] == [(5, 7), (3, 4), (2, 2), (1, 1)]
    for lv in levels:
        np.testing.assert_allclose(lv.mean(axis=(0, 1)), img.mean(axis=(0, 1)), rtol=1e-5)
    bounds = C.bound_levels(levels)
    assert [b.shape for b in bounds] == [lv.shape[:2] + (2,) for lv in levels]
    rough = [b[..., 0] for b in bounds]
    # the coarsest bound is the largest 3 x 3 spread of the finest level anywhere
    pad = np.pad(img, [(1, 1), (1, 1), (0, 0)], mode="edge")
    spreads = [np.ptp(pad[y:y + 3, x:x + 3], axis=(0, 1)).max() for y in range(5) for x in range(7)]
    assert rough[-1][0, 0] == pytest.approx(max(spreads), rel=1e-6)
    assert rough[0][2, 3] == pytest.approx(max(spreads[(y * 7 + x)] for y in (1, 2, 3) for x in (2, 3, 4)),
                                           rel=1e-6)
    assert bounds[-1][0, 0, 1] == pytest.approx(float(img.max()))          # the peak
    flat = C.bound_levels(C.mip_levels(np.ones((4, 4, 4), np.float32)))
    assert all(float(b[..., 0].max()) == 0.0 and float(b[..., 1].min()) == 1.0 for b in flat)
    empty = C.bound_levels(C.mip_levels(np.pad(np.ones((2, 2, 4), np.float32), [(6, 0), (6, 0), (0, 0)])))
    assert empty[0][0, 0, 1] == 0.0 and empty[0][5, 5, 1] == 1.0


def test_png_is_linearised_and_premultiplied(tmp_path):
    px = np.array([[[128, 64, 255, 128], [255, 255, 255, 0]]], np.uint8)
    tex = C.read_texture(write_png(tmp_path / "t.png", px))
    a = 128 / 255
    expect = C.srgb_to_linear(np.array([128, 64, 255]) / 255.0) * a
    np.testing.assert_allclose(tex.levels[0][0, 0], list(expect) + [a], rtol=1e-5)
    np.testing.assert_allclose(tex.levels[0][0, 1], 0.0)            # alpha 0: no colour
    lin = C.read_texture(str(tmp_path / "t.png"), colorspace="linear")
    np.testing.assert_allclose(lin.levels[0][0, 0, :3], np.array([128, 64, 255]) / 255.0 * a, rtol=1e-5)


def test_exr_texture_is_taken_as_premultiplied_linear(tmp_path):
    from rgbaz.io.exr import write_layer

    rgba = np.array([[[0.2, 0.1, 0.05, 0.5], [2.0, 0.0, 0.0, 1.0]]], np.float32)
    w = Window(0, 0, 1, 0)
    write_layer(Layer(rgba, None, w, w), str(tmp_path / "t.exr"), colour_type="float")
    tex = C.read_texture(str(tmp_path / "t.exr"))
    np.testing.assert_allclose(tex.levels[0], rgba)
    assert tex.has_alpha


def test_texture_without_alpha_is_opaque_with_a_warning(tmp_path):
    import OpenImageIO as oiio

    path = str(tmp_path / "rgb.png")
    out = oiio.ImageOutput.create(path)
    out.open(path, oiio.ImageSpec(2, 2, 3, "uint8"))
    out.write_image(np.full((2, 2, 3), 255, np.uint8))
    out.close()
    said = []
    tex = C.read_texture(path, warn=said.append)
    assert not tex.has_alpha and np.all(tex.levels[0][..., 3] == 1.0)
    assert said and "no alpha" in said[0]


def test_unreadable_texture_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="no such texture"):
        C.read_texture(str(tmp_path / "missing.png"))
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image at all")
    with pytest.raises(InputError):
        C.read_texture(str(bad))


# ---------------------------------------------------------------- loops and paths

def test_loop_indexing_wraps(tmp_path):
    for k in range(1001, 1005):
        (tmp_path / f"fire.{k:04d}.png").write_bytes(b"")
    (tmp_path / "fire.12.png").write_bytes(b"")        # too few digits for ####: not part of the loop
    loop = C.Loop.of(str(tmp_path / "fire.####.png"))
    assert loop.numbers == [1001, 1002, 1003, 1004]
    assert [loop.index(f) for f in range(1001, 1010)] == [0, 1, 2, 3, 0, 1, 2, 3, 0]
    assert [loop.index(f) for f in (1000, 999, 1)] == [3, 2, 0]             # wraps backwards too
    assert [loop.index(f, offset=2) for f in range(1001, 1005)] == [2, 3, 0, 1]
    assert loop.file_at(1006).endswith("fire.1002.png")
    assert C.frame_of(1001.49) == 1001 and C.frame_of(1001.5) == 1002 and C.frame_of(-0.2) == 0
    with pytest.raises(InputError, match="no files match"):
        C.Loop.of(str(tmp_path / "smoke.####.png"))
    with pytest.raises(UsageError, match="frame token"):
        C.Loop.of(str(tmp_path / "fire.png"))


def test_keyframes_csv_json_interpolate_and_hold(tmp_path):
    csv = tmp_path / "p.csv"
    csv.write_text("# frame,x,y,z\nframe,x,y,z\n10, 0, 0, 5\n20, 10, 2, 5\n")
    k = C.Keyframes.read(str(csv))
    assert k.at(15).tolist() == pytest.approx([5, 1, 5])
    assert k.at(12.5).tolist() == pytest.approx([2.5, 0.5, 5])
    assert k.at(0).tolist() == pytest.approx([0, 0, 5]) and k.at(99).tolist() == pytest.approx([10, 2, 5])
    js = tmp_path / "p.json"
    js.write_text(json.dumps([{"frame": 20, "x": 10, "y": 2, "z": 5}, {"frame": 10, "at": [0, 0, 5]}]))
    assert C.Keyframes.read(str(js)).at(15).tolist() == pytest.approx([5, 1, 5])
    assert C.Keyframes.from_json({"keys": [[1, 0, 0, 0], [3, 2, 0, 0]]}, "x").at(2).tolist() == [1, 0, 0]
    (tmp_path / "dup.csv").write_text("1,0,0,0\n1,1,1,1\n")
    with pytest.raises(InputError, match="keyed twice"):
        C.Keyframes.read(str(tmp_path / "dup.csv"))
    (tmp_path / "short.csv").write_text("1,0,0\n")
    with pytest.raises(InputError, match="frame,x,y,z"):
        C.Keyframes.read(str(tmp_path / "short.csv"))


def plan_jobs(output, frames=None, time=None, subframes=None, animated=False):
    """The files a card command writes, as the shot planner (rgbaz.shot.plan) makes them."""
    from rgbaz.shot import ShotRequest, plan

    here = os.path.dirname(os.path.abspath(__file__))
    tex = os.path.join(here, "test_cards.py")  # the planner checks that a still card's texture exists
    spec = C.CardSpec(image=tex, at=(0.0, 0.0, 1.0))
    if animated:
        spec.path = C.Keyframes.from_rows([[0, 0.0, 0.0, 1.0]], "inline")
    req = ShotRequest("card", [], output, files=dict(like=tex), frames=frames,
                      options=dict(specs=[spec], time=time, subframes=subframes))
    return [SimpleNamespace(time=t.options["time"], output=t.output, frame=C.frame_of(t.options["time"])
                            if subframes else t.frame) for t in plan(req).tasks]


def test_plan_jobs_frames_times_subframes():
    jobs = plan_jobs("c.####.exr", frames="1-3")
    assert [(j.time, j.output) for j in jobs] == [(1.0, "c.0001.exr"), (2.0, "c.0002.exr"), (3.0, "c.0003.exr")]
    subs = plan_jobs("s.####.exr", time=10.0, subframes=4)
    assert [j.time for j in subs] == pytest.approx([9.625, 9.875, 10.125, 10.375])
    assert [j.output for j in subs] == ["s.0001.exr", "s.0002.exr", "s.0003.exr", "s.0004.exr"]
    assert all(j.frame == 10 for j in subs)
    assert plan_jobs("one.exr", time=2.25)[0].time == 2.25
    assert plan_jobs("one.exr")[0].time == 0.0
    with pytest.raises(UsageError, match="needs --frames or --time"):
        plan_jobs("one.exr", animated=True)
    with pytest.raises(UsageError, match="pattern"):
        plan_jobs("one.exr", frames="1-3")
    with pytest.raises(UsageError, match="pattern"):
        plan_jobs("one.exr", time=1.0, subframes=3)
    with pytest.raises(UsageError, match="not both"):
        plan_jobs("c.####.exr", frames="1", time=1.0)


def test_moving_card_follows_its_path_at_sub_frames(tmp_path):
    ref = reference(CAM90)
    spec = C.CardSpec(image="unused", at=None, facing="view-plane", size=(2.0, 2.0))
    spec.path = C.Keyframes.from_rows([[0, -2.0, 0.0, 10.0], [1, 2.0, 0.0, 10.0]], "inline")
    cache = C.TextureCache()
    cache._items[(os.path.abspath("unused"), "auto")] = solid(rgba=(1, 1, 1, 1))
    xs = []
    for t in (0.0, 0.25, 0.5, 1.0):
        out = C.render_cards([spec], ref, t, textures=cache)
        a = out.rgba[..., 3].astype(float)
        cols = np.arange(out.data_window.x0, out.data_window.x1 + 1) + 0.5
        xs.append(float((a.sum(axis=0) * cols).sum() / a.sum()))
    # 0.2 world units per pixel at depth 10: x from -2 to 2 is pixel 40 to 60
    assert xs == pytest.approx([40.0, 45.0, 50.0, 60.0], abs=1e-6)


# ---------------------------------------------------------------- many cards, deep

def _two_cards(cam, intersecting: bool):
    tex = C.texture_from_array(pattern(32, 32), unassociated=False, encoded=False)
    a = C.card_frame(cam, (-0.2, 0.0, 0.0), 2.0, 2.0, facing="fixed", normal=(0.6, 0.0, -1.0))
    if intersecting:
        b = C.card_frame(cam, (0.2, 0.0, 0.0), 2.0, 2.0, facing="fixed", normal=(-0.6, 0.0, -1.0))
    else:
        b = C.card_frame(cam, (0.5, 0.3, 1.5), 2.0, 2.0, facing="camera")
    solid_b = solid(rgba=(0.1, 0.3, 0.9, 0.8))
    return [C.Placed(a, tex, label="a"), C.Placed(b, solid_b, color=(1.0, 0.5, 1.0), opacity=0.9, label="b")]


def test_flat_composite_is_depth_ordered_over_for_disjoint_cards():
    cam = Camera.from_fov(50.0, look_at((0, 0.5, -5), (0, 0, 0)), Window(0, 0, 63, 47))
    placed = _two_cards(cam, intersecting=False)
    ref = reference(cam)
    both = C.render(placed, ref)
    fa, za = full(C.render([placed[0]], ref), cam.display_window)
    fb, zb = full(C.render([placed[1]], ref), cam.display_window)
    assert np.all(za[np.isfinite(za) & np.isfinite(zb)] < zb[np.isfinite(za) & np.isfinite(zb)])
    expect = fa + (1 - fa[..., 3:4]) * fb
    got, z = full(both, cam.display_window)
    np.testing.assert_allclose(got, expect, atol=1e-6)
    np.testing.assert_allclose(z, np.minimum(za, zb))
    # the order of the list does not matter
    swapped, _ = full(C.render(placed[::-1], ref), cam.display_window)
    np.testing.assert_allclose(swapped, expect, atol=1e-6)


def test_deep_output_one_sample_per_card_sorted_and_flattens_to_the_flat_output():
    from rgbaz.ops.deep import flatten

    cam = Camera.from_fov(50.0, look_at((0, 0.5, -5), (0, 0, 0)), Window(0, 0, 63, 47))
    placed = _two_cards(cam, intersecting=True)
    ref = reference(cam)
    deep = C.render(placed, ref, deep=True)
    flat = C.render(placed, ref)
    counts = deep.counts
    assert counts.max() == 2 and (counts == 2).sum() > 100
    off = deep.offsets
    z = deep.z
    for i in np.flatnonzero(np.diff(off) == 2):
        assert z[off[i]] <= z[off[i] + 1]
    flat_from_deep = flatten(deep)
    a, za = full(flat_from_deep, cam.display_window)
    b, zb = full(flat, cam.display_window)
    np.testing.assert_allclose(a, b, atol=2e-6)
    np.testing.assert_allclose(za, zb)
    # each single card's deep samples are its flat pixels
    single = C.render([placed[0]], ref, deep=True)
    s, zs = full(flatten(single), cam.display_window)
    f, zf = full(C.render([placed[0]], ref), cam.display_window)
    np.testing.assert_allclose(s, f, atol=1e-7)


def test_card_list_parsing_defaults_relative_paths_and_errors(tmp_path):
    lst = tmp_path / "forest.json"
    lst.write_text(json.dumps({
        "defaults": {"facing": "cylindrical", "anchor": "bottom", "size": 2},
        "cards": [{"image": "tree.png", "at": [0, 0, 5]},
                  {"image": "tree.png", "at": "1,0,6", "size": [1, 3], "roll": 5, "color": [1, 0.5, 0.5],
                   "opacity": 0.5, "name": "small"},
                  {"loop": "fire.####.png", "path": [[1, 0, 0, 4], [10, 1, 0, 4]], "facing": "camera"}]}))
    specs = C.read_card_list(str(lst))
    assert specs[0].image == str(tmp_path / "tree.png") and specs[0].facing == "cylindrical"
    assert specs[0].size == (2.0, None) and specs[1].size == (1.0, 3.0)
    assert specs[1].label == "small" and specs[1].opacity == 0.5 and specs[1].color == (1, 0.5, 0.5)
    assert specs[2].loop == str(tmp_path / "fire.####.png") and specs[2].path.at(5.5)[0] == pytest.approx(0.5)
    for bad, msg in (([{"image": "a.png"}], "position"), ([{"image": "a.png", "at": [0, 0]}], "3"),
                     ([{"image": "a.png", "at": [0, 0, 1], "colour_typo": 1}], "unknown key"),
                     ([{"image": "a.png", "at": [0, 0, 1], "size": 0}], "zero size"),
                     ([{"image": "a.png", "at": [0, 0, 1], "facing": "fixed"}], "normal"),
                     ({"cards": [], "extra": 1}, "top-level")):
        lst.write_text(json.dumps(bad))
        with pytest.raises(InputError, match=msg):
            C.read_card_list(str(lst))
    lst.write_text("{not json")
    with pytest.raises(InputError, match="JSON"):
        C.read_card_list(str(lst))


# ---------------------------------------------------------------- bad input, documented behaviour

def test_card_behind_the_camera_is_an_empty_layer_with_a_warning():
    ref = reference(CAM90)
    spec = C.CardSpec(image="unused", at=(0.0, 0.0, -5.0), facing="view-plane")
    cache = C.TextureCache()
    cache._items[(os.path.abspath("unused"), "auto")] = solid()
    said = []
    out = C.render_cards([spec], ref, textures=cache, warn=said.append)
    assert out.data_window.is_empty
    assert said and "behind the camera" in said[0]
    deep = C.render_cards([spec], ref, textures=cache, deep=True)
    assert deep.total_samples == 0


def test_card_straddling_the_camera_plane_keeps_its_visible_part():
    # a floor card from behind the camera to far in front: clipped at the near plane, not dropped
    fr = C.card_frame(CAM90, (0.0, -1.0, 5.0), 4.0, 20.0, facing="fixed", normal=(0, 1, 0), up=(0, 0, 1))
    out = one(CAM90, fr, solid(rgba=(1, 1, 1, 1)))
    rgba, z = full(out, CAM90.display_window)
    assert rgba[99, 50, 3] == pytest.approx(1.0)       # the bottom row, just in front of the camera
    assert np.all(z[np.isfinite(z)] > 0)
    assert (rgba[..., 3] > 0).sum() > 500


def test_spec_validation_messages():
    base = dict(image="a.png", at=(0, 0, 1))
    for kw, msg in ((dict(size=(0.0, None)), "zero size"), (dict(size=(1.0, -1.0)), "positive"),
                    (dict(facing="fixed"), "normal"), (dict(facing="sideways"), "unknown facing"),
                    (dict(anchor="top"), "unknown anchor"), (dict(opacity=2.0), "opacity"),
                    (dict(up=(0, 0, 0)), "up axis"), (dict(loop="x.####.png"), "one of them")):
        with pytest.raises(UsageError, match=msg):
            C.CardSpec(**{**base, **kw}).validate()
    with pytest.raises(UsageError, match="position"):
        C.CardSpec(image="a.png").validate()
    with pytest.raises(UsageError, match="parallel"):
        C.card_frame(CAM90, (0, 0, 5), 1, 1, facing="fixed", normal=(0, 1, 0), up=(0, 1, 0))
    top = Camera.from_fov(60.0, look_at((0, 10, 0), (0, 0, 0), up=(0, 0, 1)), Window(0, 0, 31, 31))
    with pytest.raises(UsageError, match="straight along the up axis"):
        C.card_frame(top, (0, 0, 0), 1, 1, facing="cylindrical")


def test_reference_without_camera_names_the_attribute(tmp_path):
    bare = write_reference(tmp_path / "bare.exr", None)
    with pytest.raises(InputError, match="worldToCamera"):
        C.read_reference(bare)
    half = write_reference(tmp_path / "half.exr", None, attrs={"worldToCamera": np.eye(4)})
    with pytest.raises(InputError, match="worldToNDC"):
        C.read_reference(half)
    # the flags stand in for the attributes
    ref = C.read_reference(bare, fov=90.0, matrix=np.eye(4))
    assert ref.camera.same_as(Camera.from_fov(90.0, np.eye(4), Window(0, 0, 63, 47)))
    ok = C.read_reference(write_reference(tmp_path / "cam.exr", CAM90, display=CAM90.display_window))
    assert ok.camera.same_as(CAM90) and ok.region == CAM90.display_window


# ---------------------------------------------------------------- the commands

def test_cli_card_shot_with_loop_and_errors(tmp_path):
    like = write_reference(tmp_path / "like.####.exr".replace("####", "0001"), CAM90, CAM90.display_window)
    colours = [(255, 0, 0), (0, 255, 0), (0, 0, 255)]
    for k, c in enumerate(colours):
        write_png(tmp_path / f"fire.{k + 1:02d}.png", np.array([[list(c) + [255]] * 2] * 2, np.uint8))
    out = tmp_path / "card.####.exr"
    r = run_rgbaz("card", "--loop", tmp_path / "fire.##.png", "--like", like, "--at", "0,0,10", "--size", "2",
                  "--facing", "view-plane", "--frames", "1-4", "-o", out)
    assert r.returncode == 0, r.stderr
    from rgbaz.io.exr import read_layer
    for f, expect in zip(range(1, 5), (0, 1, 2, 0), strict=True):
        layer = read_layer(str(tmp_path / f"card.{f:04d}.exr"))
        px = layer.rgba[layer.rgba.shape[0] // 2, layer.rgba.shape[1] // 2].astype(float)
        assert int(np.argmax(px[:3])) == expect and px[3] == 1.0
        assert layer.attributes["worldToNDC"] == pytest.approx(CAM90.world_to_ndc.astype(np.float32))
    # bad input: exit 2, one line naming what is wrong
    bare = write_reference(tmp_path / "bare.exr", None)
    r = run_rgbaz("card", tmp_path / "fire.01.png", "--like", bare, "--at", "0,0,10", "-o", tmp_path / "x.exr")
    assert r.returncode == 2 and "worldToCamera" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_rgbaz("card", tmp_path / "fire.01.png", "--like", like, "--at", "0,0,10", "--size", "0",
                  "-o", tmp_path / "x.exr")
    assert r.returncode == 2 and "size" in r.stderr
    r = run_rgbaz("card", tmp_path / "nope.png", "--like", like, "--at", "0,0,10", "-o", tmp_path / "x.exr")
    assert r.returncode == 2 and "nope.png" in r.stderr


def test_cli_card_shot_behaves_as_a_farm_task(tmp_path):
    """card/cards shots report like every shot command (rgbaz.shot): a progress line per frame, --json-log,
    --skip-existing after a kill, and a failed frame does not stop the others (one summary, exit 2)."""
    from rgbaz.shot import PROGRESS_RE

    for f in (1, 2, 4):  # frame 3's reference is missing
        write_reference(tmp_path / f"like.{f:04d}.exr", CAM90, CAM90.display_window)
    write_png(tmp_path / "a.png", np.full((4, 4, 4), 200, np.uint8))
    (tmp_path / "p.csv").write_text("1,0,0,10\n4,2,0,10\n")
    args = ["card", tmp_path / "a.png", "--like", tmp_path / "like.####.exr", "--path", tmp_path / "p.csv",
            "-o", tmp_path / "c.####.exr"]
    log = tmp_path / "log.json"
    r = run_rgbaz(*args, "--frames", "1-4", "--json-log", log)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    progress = [PROGRESS_RE.match(ln) for ln in lines if PROGRESS_RE.match(ln)]
    assert [(m.group(1), m.group(4)) for m in progress] == [("1", "done"), ("2", "done"), ("3", "failed"),
                                                            ("4", "done")]
    assert "like.0003.exr" in lines[-1] and "3 done" in lines[-1] and "1 failed" in lines[-1], lines[-1]
    records = [json.loads(x) for x in log.read_text().splitlines()]
    assert [x["status"] for x in records] == ["done", "done", "failed", "done"]
    # every file the frame reads: the reference, the texture, the keyframes
    assert records[0]["inputs"] == [str(tmp_path / "like.0001.exr"), str(tmp_path / "a.png"),
                                    str(tmp_path / "p.csv")]
    assert [p.name for p in sorted(tmp_path.glob("c.*.exr"))] == ["c.0001.exr", "c.0002.exr", "c.0004.exr"]
    # the missing reference arrives: a re-run with --skip-existing renders only frame 3
    write_reference(tmp_path / "like.0003.exr", CAM90, CAM90.display_window)
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("c.*.exr")}
    r = run_rgbaz(*args, "--frames", "1-4", "--skip-existing")
    assert r.returncode == 0, r.stderr
    assert "3 skipped (1-2,4)" in r.stderr.strip().splitlines()[-1], r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("c.*.exr") if p.name in before} == before
    assert (tmp_path / "c.0003.exr").exists()
    # an existing JSON log is an output like the others: --no-clobber keeps it
    r = run_rgbaz(*args, "--frames", "1-4", "--json-log", log, "--no-clobber")
    assert r.returncode == 2 and "--no-clobber" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert [json.loads(x)["status"] for x in log.read_text().splitlines()] == ["done", "done", "failed", "done"]


def test_cli_cards_deep_merges_with_a_rendered_layer(tmp_path):
    from rgbaz.io.deep import read_deep
    from rgbaz.io.exr import read_layer, write_layer

    cam = CAM90
    like = write_reference(tmp_path / "like.exr", cam, cam.display_window)
    write_png(tmp_path / "a.png", np.full((4, 4, 4), 200, np.uint8))
    lst = tmp_path / "cards.json"
    lst.write_text(json.dumps([{"image": "a.png", "at": [0, 0, 10], "size": 4, "facing": "fixed",
                                "normal": [1, 0, -1]},
                               {"image": "a.png", "at": [0, 0, 10], "size": 4, "facing": "fixed",
                                "normal": [-1, 0, -1], "color": [0.2, 0.4, 1.0]}]))
    r = run_rgbaz("cards", lst, "--like", like, "--deep", "-o", tmp_path / "deep.exr")
    assert r.returncode == 0, r.stderr
    deep = read_deep(str(tmp_path / "deep.exr"))
    assert deep.counts.max() == 2
    # a rendered layer: an opaque wall at depth 10, in front of half of each card
    rgba = np.zeros((100, 100, 4), np.float16)
    rgba[:, :50] = (0.5, 0.5, 0.5, 1.0)
    z = np.full((100, 100), np.inf, np.float32)
    z[:, :50] = 10.0
    write_layer(Layer(rgba, z, cam.display_window, cam.display_window), str(tmp_path / "wall.exr"))
    r = run_rgbaz("comp", tmp_path / "wall.exr", tmp_path / "deep.exr", "-o", tmp_path / "comp.exr")
    assert r.returncode == 0, r.stderr
    comp = read_layer(str(tmp_path / "comp.exr"))
    # left of the middle card a (z = 10 + x) is in front of the wall and card b (z = 10 - x) behind it;
    # right of it the wall is absent and b is in front of a
    row, col = 50 - comp.data_window.y0, 45 - comp.data_window.x0
    i = 50 * 100 + 45 - (deep.data_window.y0 * 100 + deep.data_window.x0) if False else None
    d = {k: v for k, v in zip(("x0", "y0"), (deep.data_window.x0, deep.data_window.y0), strict=True)}
    pix = (50 - d["y0"]) * deep.data_window.width + (45 - d["x0"])
    s0, s1 = deep.offsets[pix], deep.offsets[pix + 1]
    assert s1 - s0 == 2 and deep.z[s0] < 10.0 < deep.z[s0 + 1]
    front = deep.rgba[s0].astype(float)
    expect = front + (1 - front[3]) * np.array([0.5, 0.5, 0.5, 1.0])
    np.testing.assert_allclose(comp.rgba[row, col].astype(float), expect, atol=2e-3)
    assert i is None
