"""Strobing analysis: fast small objects warn, slow ones do not, fewer sub-frames are suggested when they do."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from conftest import SAMPLES
from rgbaz.io.exr import write_layer
from rgbaz.model import Layer, Window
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
