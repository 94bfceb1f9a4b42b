"""Strobing analysis: fast small objects warn, slow ones do not, fewer sub-frames are suggested when they do."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from conftest import SAMPLES
from rgbaz.io.exr import write_layer
from rgbaz.core.model import Layer, Window
from rgbaz.ops.blur import Shutter, blur_subframes
from rgbaz.ops.strobe import StrobeAnalyser, find_features, report_messages

DISPLAY = Window(0, 0, 199, 99)


def square(alpha, x, y, w, h=None):
    h = w if h is None else h
    alpha[int(y):int(y) + h, int(x):int(x) + w] = 1.0


def analyse(frames, n, length=1.0, display=DISPLAY, win=None):
    """``frames(k, alpha)`` draws sub-frame k into a zero alpha over ``win`` (default the display)."""
    win = win or display
    a = StrobeAnalyser(shutter_length=length)
    times = Shutter(-length / 2, length / 2).slice_times(n)
    for k in range(n):
        alpha = np.zeros(win.shape, np.float32)
        frames(k, alpha)
        a.add(alpha, win, display, float(times[k]))
    return a.report()


def test_fast_small_object_strobes_with_few_subframes():
    # a 4 px square moving 40 px per frame, 4 sub-frames: 10 px jumps over a 4 px object
    r = analyse(lambda k, a: square(a, 20 + 10 * k, 40, 4), 4)
    assert r["strobing"] and r["tracked_objects"] == 1
    o = r["objects"][0]
    assert o["max_step_px"] == pytest.approx(10) and o["extent_px"] == pytest.approx(4)
    assert r["needed_subframes"] == 10 and r["smooth_subframes"] == 40
    warnings, _, _ = report_messages(r)
    assert len(warnings) == 1 and "strobing" in warnings[0] and "at least 10 sub-frames" in warnings[0]


def test_slow_motion_does_not_strobe_and_says_fewer_would_do():
    # 6 px square moving 0.5 px per sub-frame over 16 sub-frames: 8 px in all
    r = analyse(lambda k, a: a.__setitem__((slice(40, 46), slice(None)),
                                           _edge_row(a.shape[1], 30 + 0.5 * k, 6)), 16)
    assert not r["strobing"]
    assert r["objects"][0]["max_step_px"] == pytest.approx(0.5, abs=0.02)
    assert r["fewer_would_do"] == 8
    warnings, notes, _ = report_messages(r)
    assert not warnings and "fewer sub-frames would do: 8" in notes[0]


def _edge_row(width, x0, w):
    """Coverage of [x0, x0 + w) in a row of pixels: sub-pixel positions as partial alpha."""
    xs = np.arange(width)
    return np.clip(np.minimum(xs + 1, x0 + w) - np.maximum(xs, x0), 0, 1).astype(np.float32)


def test_no_motion():
    r = analyse(lambda k, a: (square(a, 50, 50, 8), square(a, 120, 20, 3)), 8)
    assert r["motion"] == "none" and not r["strobing"] and r["fewer_would_do"] == 1
    _, notes, _ = report_messages(r)
    assert "no motion" in notes[0]


def test_several_objects_only_the_fast_one_strobes():
    def frames(k, a):
        square(a, 10 + 12 * k, 10, 5)      # fast and small: strobes
        square(a, 100 + 1 * k, 50, 20)     # slow and big
        square(a, 150, 80, 6)              # still
    r = analyse(frames, 6)
    assert r["tracked_objects"] == 3
    strobing = [o for o in r["objects"] if o["strobing"]]
    assert len(strobing) == 1 and strobing[0]["extent_px"] == pytest.approx(5)
    assert r["needed_subframes"] == math.ceil(72 / 5)


def test_parallel_identical_objects_are_matched_by_prediction():
    # two identical squares 14 px apart, both jumping 9 px: nearest-centroid alone could swap them
    def frames(k, a):
        square(a, 10 + 9 * k, 20, 3)
        square(a, 24 + 9 * k, 20, 3)
    r = analyse(frames, 8)
    assert r["strobing"] and all(o["max_step_px"] == pytest.approx(9) for o in r["objects"])


def test_extent_is_along_the_direction_of_travel():
    # a bar 30 px long and 2 px thin sliding along its length 8 px per sub-frame: no gaps, no strobing
    r = analyse(lambda k, a: square(a, 10 + 8 * k, 50, 30, 2), 5)
    assert not r["strobing"] and r["objects"][0]["extent_px"] == pytest.approx(30)
    # the same bar moving across its thin side strobes
    r = analyse(lambda k, a: square(a, 50, 10 + 8 * k, 30, 2), 5)
    assert r["strobing"] and r["objects"][0]["extent_px"] == pytest.approx(2)
    # diagonal motion of a square: width along the diagonal is between the side and the diagonal
    r = analyse(lambda k, a: square(a, 10 + 7 * k, 10 + 7 * k, 6), 6)
    o = r["objects"][0]
    assert 6 <= o["extent_px"] <= 6 * math.sqrt(2) + 1 and o["strobing"]


def test_objects_entering_the_frame_are_not_measured():
    # one square slides in over the left edge (clipped in every sub-frame), another is inside
    def frames(k, a):
        a[30:40, 0:2 + k] = 1.0
        square(a, 100 + 2 * k, 60, 6)
    r = analyse(frames, 6)
    assert r["clipped_features"] == 6 and r["tracked_objects"] == 1 and not r["strobing"]


def test_no_coverage_at_all():
    r = analyse(lambda k, a: None, 4)
    assert r["motion"] == "unknown" and r["tracked_objects"] == 0 and not r["strobing"]
    _, notes, details = report_messages(r)
    assert not notes and "no feature" in details[0]


def test_data_window_offsets_are_absolute():
    # features are found in each sub-frame's own data window; positions must be comparable
    a = StrobeAnalyser(shutter_length=1.0)
    for k in range(3):
        win = Window(20 * k, 5, 20 * k + 9, 14)
        alpha = np.zeros(win.shape, np.float32)
        alpha[2:6, 2:6] = 1
        a.add(alpha, win, DISPLAY, time=k / 3)
    r = a.report()
    assert r["objects"][0]["max_step_px"] == pytest.approx(20) and r["strobing"]


def _flood_labels(mask):
    """Reference: components by breadth-first flood fill, 8-connected, as sets of pixels."""
    h, w = mask.shape
    seen = np.zeros_like(mask, dtype=bool)
    comps = []
    for i in range(h):
        for j in range(w):
            if mask[i, j] and not seen[i, j]:
                stack, comp = [(i, j)], set()
                seen[i, j] = True
                while stack:
                    y, x = stack.pop()
                    comp.add((y, x))
                    for dy in (-1, 0, 1):
                        for dx in (-1, 0, 1):
                            yy, xx = y + dy, x + dx
                            if 0 <= yy < h and 0 <= xx < w and mask[yy, xx] and not seen[yy, xx]:
                                seen[yy, xx] = True
                                stack.append((yy, xx))
                comps.append(frozenset(comp))
    return set(comps)


@given(st.integers(1, 14), st.integers(1, 14), st.floats(0.1, 0.8), st.integers(0, 2**31))
@settings(max_examples=60, deadline=None)
def test_labelling_against_flood_fill(h, w, density, seed):
    from rgbaz.kernels.blur import label_components

    mask = np.random.default_rng(seed).random((h, w)) < density
    labels = np.zeros((h, w), np.int32)
    ws = int(mask.sum()) + 1
    n = label_components(mask, labels, np.zeros(ws, np.int64), np.zeros(ws, np.int64))
    got = {frozenset(zip(*np.nonzero(labels == lab), strict=True)) for lab in range(1, n + 1)}
    got = {frozenset((int(y), int(x)) for y, x in c) for c in got}
    assert got == _flood_labels(mask) and len(got) == n
    assert (labels > 0).sum() == mask.sum()


def test_features_of_a_disc():
    yy, xx = np.mgrid[0:40, 0:40]
    alpha = (((xx + 0.5 - 20.3) ** 2 + (yy + 0.5 - 18.7) ** 2) <= 36).astype(np.float32)
    (f,) = find_features(alpha, Window(10, 10, 49, 49), Window(0, 0, 99, 99))
    assert f.cx == pytest.approx(30.3, abs=0.05) and f.cy == pytest.approx(28.7, abs=0.05)
    assert np.all(np.abs(f.widths - 12) <= 1.0) and not f.clipped


def test_blur_subframes_warns(tmp_path):
    files = []
    for k in range(4):
        rgba = np.zeros((6, 6, 4), np.float32)
        rgba[1:5, 1:5] = [0.5, 0.5, 0.5, 1.0]
        layer = Layer(rgba=rgba, z=None, data_window=Window(20 + 15 * k, 30, 25 + 15 * k, 35), display_window=DISPLAY)
        files.append(str(tmp_path / f"s{k}.exr"))
        write_layer(layer, files[-1])
    res = blur_subframes(files)
    assert any("strobing" in w and "at least 15 sub-frames" in w for w in res.warnings), res.warnings
    assert res.analysis["strobing"]
    assert not blur_subframes(files, analyse=False).warnings


def test_sample_scene_strobes_with_4_not_with_16():
    scene = SAMPLES / "moving_disc"
    if not (scene / "sub.0064.exr").exists():
        pytest.skip("sample_layers/moving_disc not generated")
    files = [str(scene / f"sub.{k:04d}.exr") for k in range(1, 65)]
    r4 = blur_subframes(files[8::16]).analysis
    assert r4["strobing"] and 6 <= r4["needed_subframes"] <= 8  # 63 px of motion over a 10 px disc
    r16 = blur_subframes(files[2::4]).analysis
    assert not r16["strobing"] and r16["smooth_subframes"] > 16
    r64 = blur_subframes(files).analysis
    assert not r64["strobing"] and r64["objects"][0]["max_step_px"] == pytest.approx(63.2 / 64, abs=0.05)


# --------------------------------------------------------------------------- opaque sub-frames

OW, OH = 160, 64
OPAQUE = Window(0, 0, OW - 1, OH - 1)


def _background(rng, w=OW, h=OH, x_offset=0):
    """A textured opaque background (smooth ramps plus fixed speckle) and a receding ground Z."""
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    xs = xs + x_offset
    speckle = np.random.default_rng(99).uniform(0, 0.2, (h, w + 200)).astype(np.float32)
    speckle = 0.5 * (speckle + np.roll(speckle, 1, axis=1))[:, x_offset:x_offset + w]
    rgb = np.stack([0.3 + 0.1 * np.sin(xs / 5.0) + speckle, 0.4 + 0.1 * np.cos(ys / 4.0 + xs / 9.0),
                    0.2 + 0.05 * np.sin(xs / 3.0 + ys / 7.0) + 0.5 * speckle], axis=-1)
    z = (50.0 + 0.5 * ys + 0.05 * xs).astype(np.float32)
    return rgb.astype(np.float32), z


def _disc_frames(n, travel=120.0, radius=5.0, sigma=0.01, seed=0):
    """Opaque sub-frames of a shaded disc crossing a textured background, with render noise."""
    rng = np.random.default_rng(seed)
    bg, bz = _background(rng)
    times = Shutter().slice_times(n)
    ys, xs = np.mgrid[0:OH, 0:OW] + 0.5
    for k in range(n):
        cx = OW / 2 + travel * times[k]
        inside = (xs - cx) ** 2 + (ys - OH / 2) ** 2 <= radius ** 2
        rgb, z = bg.copy(), bz.copy()
        rgb[inside] = [0.9, 0.5, 0.2]
        rgb[inside] *= (1.0 - 0.03 * (xs[inside] - cx))[:, None]
        z[inside] = 10.0
        rgb += rng.normal(0, sigma, rgb.shape).astype(np.float32)
        yield k, times[k], rgb, z


def _opaque_report(frames):
    a = StrobeAnalyser(shutter_length=1.0)
    for _k, t, rgb, z in frames:
        win = Window(0, 0, rgb.shape[1] - 1, rgb.shape[0] - 1)
        a.add(np.ones(rgb.shape[:2], np.float32), win, win, float(t), rgb=rgb, z=z)
    return a.report()


def test_opaque_disc_strobes_at_8_subframes():
    # 120 px over the shutter in 8 sub-frames: 15 px jumps of a 10 px disc
    r = _opaque_report(_disc_frames(8))
    assert r["strobing"] and r["tracked_objects"] == 1, r
    o = r["objects"][0]
    assert o["max_step_px"] == pytest.approx(15, abs=0.5)
    assert 9 <= o["extent_px"] <= 11
    assert 12 <= r["needed_subframes"] <= 14  # 120 px over a disc 9-10 pixel centres wide
    warnings, notes, _ = report_messages(r)
    assert len(warnings) == 1 and "strobing" in warnings[0] and not any("camera" in s for s in notes)


def test_opaque_disc_does_not_strobe_at_64_subframes():
    r = _opaque_report(_disc_frames(64))
    assert not r["strobing"] and r["motion"] == "measured" and r["tracked_objects"] == 1, r
    o = r["objects"][0]
    # the true step is 120 / 64 = 1.875 px; the footprints read from the changes alone (before they were read
    # from Z) made it 5.4 px under the render noise, and the sub-frames needed 35 instead of 12
    assert o["max_step_px"] == pytest.approx(1.875, abs=0.3)
    assert 10 <= r["needed_subframes"] <= 14  # 120 px over a disc 10 px wide
    assert not report_messages(r)[0]


def test_opaque_flat_disc_overlapping_itself_is_one_object():
    # a flat-coloured disc: its overlap with itself does not change, the filled change mask does
    r = _opaque_report(_disc_frames(32, sigma=0.0))
    assert not r["strobing"] and r["tracked_objects"] == 1


def test_opaque_static_noisy_sequence_has_no_motion():
    rng = np.random.default_rng(3)
    bg, bz = _background(rng)

    def frames():
        for k, t in enumerate(Shutter().slice_times(8)):
            grain = rng.normal(0, 0.03, bg.shape).astype(np.float32)
            yield k, t, bg + grain, bz + rng.normal(0, 0.01, bz.shape).astype(np.float32)
    r = _opaque_report(frames())
    assert not r["strobing"] and not r["objects"] and r["motion"] == "none", r
    warnings, notes, _ = report_messages(r)
    assert not warnings and "1 sub-frame would do" in notes[0]


def test_opaque_camera_pan_is_camera_motion_not_an_object():
    rng = np.random.default_rng(4)

    def frames():
        for k, t in enumerate(Shutter().slice_times(8)):
            rgb, z = _background(rng, x_offset=6 * k)  # everything moves 6 px left per sub-frame
            yield k, t, rgb + rng.normal(0, 0.005, rgb.shape).astype(np.float32), z
    r = _opaque_report(frames())
    assert not r["strobing"] and r["motion"] == "camera", r
    assert r["camera_motion"]["steps"] == 7
    assert r["camera_motion"]["median_shift_px"] == pytest.approx([-6, 0], abs=1)
    warnings, notes, _ = report_messages(r)
    assert not warnings and any(n.startswith("camera motion") for n in notes)


def test_blur_subframes_feeds_opaque_colour_and_z(tmp_path):
    files = []
    for k, _t, rgb, z in _disc_frames(8):
        rgba = np.concatenate([rgb, np.ones((OH, OW, 1), np.float32)], axis=-1)
        files.append(str(tmp_path / f"o{k}.exr"))
        write_layer(Layer(rgba=rgba, z=z, data_window=OPAQUE, display_window=OPAQUE), files[-1])
    res = blur_subframes(files)
    assert res.analysis["strobing"] and res.analysis["opaque_steps"] == 7
    assert any("strobing" in w for w in res.warnings), res.warnings


# --------------------------------------------------------------------------- sample scenes, through the CLI

def _scene_blur(rgbaz, tmp_path, name, every=1):
    """``rgbaz blur --json`` over every ``every``-th sub-frame of a sample scene (the middle one of each group):
    (analysis, stderr, scene.json)."""
    import json

    scene = SAMPLES / name
    if not (scene / "scene.json").exists():
        pytest.skip(f"sample_layers/{name} not generated")
    js = json.loads((scene / "scene.json").read_text())
    files = [scene / s["file"] for s in js["subframes"]][every // 2::every]
    res = rgbaz("blur", *files, "-o", tmp_path / "out.exr", "--json")
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)["analysis"], res.stderr, js


def test_scene_disc_strobes_at_8_subframes(rgbaz, tmp_path):
    r, err, js = _scene_blur(rgbaz, tmp_path, "strobe_disc", every=8)
    truth = js["true_motion"]
    assert r["subframes"] == 8 and r["strobing"] and r["tracked_objects"] == 1 and not r["textures"], r
    o = r["objects"][0]
    assert o["max_step_px"] == pytest.approx(truth["step_px"]["8"], abs=0.3)
    # extent counts the pixels the disc touches: its diameter (6 px) + 1
    assert truth["diameter_px"] <= o["extent_px"] <= truth["diameter_px"] + 1.5
    # the truth: 64 px of travel over a 6 px disc needs 11; within 20 %
    assert abs(r["needed_subframes"] - truth["needed_subframes"]) <= 0.2 * truth["needed_subframes"]
    assert "rgbaz: warning: strobing: an object near" in err and "texture" not in err


def test_scene_disc_does_not_strobe_at_64_subframes(rgbaz, tmp_path):
    r, err, js = _scene_blur(rgbaz, tmp_path, "strobe_disc")
    assert r["subframes"] == 64 and not r["strobing"] and r["tracked_objects"] == 1 and not r["textures"], r
    assert r["objects"][0]["max_step_px"] == pytest.approx(js["true_motion"]["step_px"]["64"], abs=0.15)
    assert "warning" not in err


def test_scene_static_noise_has_no_motion(rgbaz, tmp_path):
    r, err, _ = _scene_blur(rgbaz, tmp_path, "strobe_noise")
    assert not r["strobing"] and r["motion"] == "none" and not r["objects"] and not r["textures"], r
    assert "warning" not in err and "1 sub-frame would do" in err


def test_scene_camera_pan_is_a_camera_note(rgbaz, tmp_path):
    r, err, js = _scene_blur(rgbaz, tmp_path, "strobe_pan")
    assert not r["strobing"] and r["motion"] == "camera" and not r["objects"] and not r["textures"], r
    assert r["camera_motion"]["steps"] == 7
    assert r["camera_motion"]["median_shift_px"] == pytest.approx(js["true_motion"]["shift_px_per_subframe"], abs=0.5)
    assert "rgbaz: camera motion" in err and "warning" not in err


def test_scene_spinning_ball_texture_strobes_at_8_subframes(rgbaz, tmp_path):
    r, err, js = _scene_blur(rgbaz, tmp_path, "strobe_ball", every=8)
    truth = js["true_motion"]
    assert r["strobing"] and not r["objects"] and len(r["textures"]) == 1, r
    t = r["textures"][0]
    assert t["centre_px"] == pytest.approx(js["ball"]["centre_px"], abs=1.5)
    assert t["strobing"] and t["step_over_feature"] > 1
    # over the ball the texture moves less and its cells look narrower than at the centre, by the same factor
    assert 0.5 * truth["step_px"]["8"] <= t["max_step_px"] <= 1.1 * truth["step_px"]["8"]
    assert 0.6 * truth["cell_px_at_centre"] <= t["feature_px"] <= 1.2 * truth["cell_px_at_centre"]
    # the truth: speed over cell width is 11.5 sub-frames everywhere on the ball, so 12 are needed; within 25 %
    assert abs(r["needed_subframes"] - truth["needed_subframes"]) <= 0.25 * truth["needed_subframes"]
    assert "rgbaz: warning: strobing: texture inside a stationary object near (14, 14) px moves" in err
    assert "features about" in err


def test_scene_spinning_ball_does_not_strobe_at_64_subframes(rgbaz, tmp_path):
    r, err, js = _scene_blur(rgbaz, tmp_path, "strobe_ball")
    assert not r["strobing"] and not r["objects"] and len(r["textures"]) == 1, r
    t = r["textures"][0]
    assert t["measurements"] >= 50 and t["step_over_feature"] < 0.5
    assert 0.5 * js["true_motion"]["step_px"]["64"] <= t["max_step_px"] <= 1.1 * js["true_motion"]["step_px"]["64"]
    assert "warning" not in err


# --------------------------------------------------------------------------- texture motion, measured

def _cells(h, w, cell, seed, offset=(0.0, 0.0), ss=4):
    """Random grey cells ``cell`` px wide shifted by ``offset`` (box-filtered with ss x ss samples)."""
    rng = np.random.default_rng(seed)
    values = rng.uniform(0.1, 0.9, (h // cell + 8, w // cell + 8))
    ys, xs = np.mgrid[0:h * ss, 0:w * ss] / ss + 0.5 / ss
    i = np.floor((ys - offset[1]) / cell).astype(int) + 4
    j = np.floor((xs - offset[0]) / cell).astype(int) + 4
    return values[i, j].reshape(h, ss, w, ss).mean(axis=(1, 3))


@pytest.mark.parametrize("shift", [(0.4, 0.0), (2.6, -1.3), (-7.2, 3.5)])
def test_texture_motion_recovers_a_sub_pixel_shift(shift):
    from rgbaz.ops.strobe import texture_motion

    l0, l1 = _cells(48, 64, 4, 1), _cells(48, 64, 4, 1, offset=shift)
    yy, xx = np.mgrid[0:48, 0:64]
    mask = (xx - 32) ** 2 + (yy - 24) ** 2 < 20 ** 2
    parts = texture_motion(l0, l1, mask, 0.0)
    # a 40 px region is measured in tiles of 16 px, or at least 4 steps, each against the whole region's texture
    assert len(parts) == (4 if math.hypot(*shift) < 4 else 1)
    for dx, dy, w, x, y in parts:
        assert (dx, dy) == pytest.approx(shift, abs=0.15)
        assert 2.5 <= w <= 6.0  # 4 px cells, from a tile's few cells: within -40 % and +50 %
        assert mask[int(y), int(x)]


def test_texture_motion_ignores_noise_and_flicker():
    from rgbaz.ops.strobe import texture_motion

    rng = np.random.default_rng(5)
    base = _cells(48, 64, 4, 2)
    mask = np.ones(base.shape, bool)
    # grain only: no shift explains independent noise
    assert texture_motion(base + rng.normal(0, 0.05, base.shape), base + rng.normal(0, 0.05, base.shape),
                          mask, 0.05) == []
    # a light that brightens the same texture: changed, but not moved
    assert texture_motion(base, 1.3 * base, mask, 0.0) == []


def test_feature_size_follows_the_texture():
    from rgbaz.ops.strobe import feature_size

    mask = np.ones((64, 96), bool)
    for cell in (2, 4, 8):
        w = feature_size(_cells(64, 96, cell, 3), mask, 1.0, 0.0, 0.0)
        assert 0.75 * cell <= w <= 1.3 * cell, (cell, w)
    # grain on top: the noise's share of the structure function is taken out
    rng = np.random.default_rng(4)
    noisy = _cells(64, 96, 8, 3) + rng.normal(0, 0.05, (64, 96))
    assert 6 <= feature_size(noisy, mask, 1.0, 0.0, 0.05) <= 10.4


def _ball_frames(n, omega, sigma=0.0, flicker=0.0, size=40, radius=15.0, cells=24, seed=0):
    """Opaque sub-frames of a stationary ball with random grey cells spinning about the vertical axis."""
    rng = np.random.default_rng(seed)
    values = rng.uniform(0.15, 0.85, (cells, cells // 2))
    ys, xs = (np.mgrid[0:size * 4, 0:size * 4] + 0.5) / 4
    dx, dy = (xs - size / 2) / radius, (ys - size / 2) / radius
    inside = dx * dx + dy * dy < 1
    nz = np.sqrt(np.maximum(1 - dx * dx - dy * dy, 0))
    lat = np.arcsin(np.clip(-dy, -1, 1))
    j = np.clip(((lat / np.pi + 0.5) * (cells // 2)).astype(int), 0, cells // 2 - 1)
    z = np.where(inside, 5.0 - np.round(8 * nz) / 16, 10.0).reshape(size, 4, size, 4).min(axis=(1, 3))
    for k, t in enumerate(Shutter().slice_times(n)):
        lon = np.arctan2(dx, nz) + omega * (t + 0.5)
        i = np.floor(lon / (2 * np.pi) * cells).astype(int) % cells
        g = np.where(inside, values[i, j] * (1 + flicker * (k % 2)), 0.3).reshape(size, 4, size, 4).mean(axis=(1, 3))
        rgb = np.repeat(g[..., None], 3, axis=-1).astype(np.float32)
        yield k, t, rgb + rng.normal(0, sigma, rgb.shape).astype(np.float32), z.astype(np.float32)


def test_opaque_spinning_ball_with_grain():
    # cells 2 pi 15 / 24 = 3.9 px at the centre, texture speed there 15 omega px per frame
    omega = 4.0
    truth = math.ceil(omega / (2 * math.pi / 24))  # 16: the same everywhere on the ball
    r = _opaque_report(_ball_frames(8, omega, sigma=0.01))
    assert r["strobing"] and not r["objects"] and len(r["textures"]) == 1, r
    assert abs(r["needed_subframes"] - truth) <= 0.25 * truth
    r = _opaque_report(_ball_frames(64, omega, sigma=0.01))
    assert not r["strobing"] and not r["objects"], r
    warnings, _, _ = report_messages(r)
    assert not warnings


def test_opaque_flickering_ball_is_not_texture_motion():
    # nothing spins, the light flickers by 30 %: colour changes where Z does not, explained by no shift
    r = _opaque_report(_ball_frames(8, 0.0, flicker=0.3))
    assert not r["strobing"] and not r["textures"] and r["colour_only_changes"] > 0, r
    _, _, details = report_messages(r)
    assert any("not measured" in d for d in details)


def _wheel_frames(n, omega, size=72, radius=30.0, cell=4.0, seed=0):
    """Opaque sub-frames of a flat wheel facing the camera, random grey cells ``cell`` px wide in its own frame,
    turning ``omega`` radians per frame about its centre: the texture's speed grows from 0 at the hub to
    ``omega * radius`` at the rim, its cells stay the same size."""
    rng = np.random.default_rng(seed)
    values = rng.uniform(0.15, 0.85, (64, 64))
    ys, xs = (np.mgrid[0:size * 4, 0:size * 4] + 0.5) / 4
    dx, dy = xs - size / 2, ys - size / 2
    inside = dx * dx + dy * dy < radius ** 2
    z = np.where(inside, 5.0, 10.0).reshape(size, 4, size, 4).min(axis=(1, 3)).astype(np.float32)
    for k, t in enumerate(Shutter().slice_times(n)):
        a = omega * (t + 0.5)
        u, v = math.cos(a) * dx + math.sin(a) * dy, -math.sin(a) * dx + math.cos(a) * dy
        i, j = (np.floor(v / cell) + 32).astype(int) % 64, (np.floor(u / cell) + 32).astype(int) % 64
        g = np.where(inside, values[i, j], 0.3).reshape(size, 4, size, 4).mean(axis=(1, 3))
        yield k, t, np.repeat(g[..., None], 3, axis=-1).astype(np.float32), z


@pytest.mark.parametrize("n", [8, 16, 64])
def test_opaque_spinning_wheel_is_measured_at_its_rim(n):
    # the rim moves 60 px per frame over 4 px cells: 15 sub-frames needed there, fewer towards the hub; a
    # rotation is no one translation, so the wheel is measured in tiles
    r = _opaque_report(_wheel_frames(n, 2.0))
    assert not r["objects"] and len(r["textures"]) == 1, r
    t = r["textures"][0]
    assert t["median_step_px"] == pytest.approx(60 / n, rel=0.25)
    assert 12 <= r["needed_subframes"] <= 20
    assert r["strobing"] == (n == 8)


def test_opaque_colour_changes_without_z_are_not_measured_as_texture():
    # without Z a moving object's colour changes would look like texture: counted, not measured
    r = _opaque_report((k, t, rgb, None) for k, t, rgb, _z in _ball_frames(8, 4.0))
    assert not r["strobing"] and not r["textures"] and r["colour_only_changes"] > 0, r


@pytest.mark.parametrize("count", [5, 20, 60])
def test_opaque_fireflies_are_not_texture_motion(count):
    # static grain plus fireflies (bright 2 x 2 px specks) at new places in every sub-frame: a firefly next to
    # one of the sub-frame before looks like a speck that moved, but it is small and does not last
    rng = np.random.default_rng(count)
    bg, bz = _background(rng)

    def frames():
        for k, t in enumerate(Shutter().slice_times(16)):
            rgb = bg + rng.normal(0, 0.01, bg.shape).astype(np.float32)
            for _ in range(count):
                y, x = rng.integers(1, bg.shape[0] - 3), rng.integers(1, bg.shape[1] - 3)
                rgb[y:y + 2, x:x + 2] += rng.uniform(1, 5)
            yield k, t, rgb, bz
    r = _opaque_report(frames())
    assert not r["strobing"] and not r["objects"], r
    assert not any(t["steady"] for t in r["textures"])
    assert not report_messages(r)[0]
