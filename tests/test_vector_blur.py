"""Vector blur: against a slow scatter reference, depth order, hole filling, convergence to accumulation."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import naive_blur as naive
from conftest import TOL, exr_images
from rgbaz.core.errors import InputError, UsageError
from rgbaz.io.exr import read_layer, write_layer
from rgbaz.core.model import Layer, Window
from rgbaz.ops.align import pad_layer
from rgbaz.ops.blur import Shutter, blur_vectors, make_shutter, vector_blur

DISPLAY = Window(0, 0, 63, 47)


def on(layer, win):
    return pad_layer(layer, win).rgba.astype(np.float64)


def test_zero_vectors_leave_the_frame_unchanged():
    rng = np.random.default_rng(1)
    win = Window(3, 2, 20, 15)
    a = rng.random(win.shape) * (rng.random(win.shape) > 0.3)
    rgba = np.concatenate([rng.random(win.shape + (3,)) * a[..., None], a[..., None]], -1).astype(np.float32)
    z = (rng.random(win.shape) * 5 + 1).astype(np.float32)
    z[a == 0] = np.inf
    layer = Layer(rgba=rgba, z=z, data_window=win, display_window=DISPLAY)
    zero = np.zeros(win.shape, np.float32)
    for shutter in (Shutter(), make_shutter("gaussian", angle=180, offset="start")):
        out, info = vector_blur(layer, zero, zero, shutter=shutter, samples=7)
        assert out.data_window == win
        np.testing.assert_array_equal(out.rgba, rgba)
        np.testing.assert_array_equal(out.z, z)


@given(seed=st.integers(0, 2**31), samples=st.integers(1, 6), static_mode=st.sampled_from([0, 1, 2]))
@settings(max_examples=25, deadline=None)
def test_against_the_scatter_reference(seed, samples, static_mode):
    rng = np.random.default_rng(seed)
    win = Window(int(rng.integers(0, 5)), int(rng.integers(0, 5)), 0, 0)
    win = Window(win.x0, win.y0, win.x0 + int(rng.integers(0, 9)), win.y0 + int(rng.integers(0, 7)))
    h, w = win.shape
    a = rng.choice([0.0, 0.5, 1.0], size=(h, w))
    rgba = np.concatenate([rng.random((h, w, 3)) * a[..., None], a[..., None]], -1).astype(np.float32)
    z = rng.choice([1.0, 2.0, 3.0], size=(h, w)).astype(np.float32)  # ties exercise the stable order
    u = (rng.random((h, w)) * 8 - 4).astype(np.float32)
    v = (rng.random((h, w)) * 6 - 3).astype(np.float32)
    layer = Layer(rgba=rgba, z=z, data_window=win, display_window=DISPLAY)
    static = None
    if static_mode:
        sw = Window(0, 0, 12, 10)
        sa = rng.random(sw.shape).astype(np.float32)
        static = Layer(rgba=np.concatenate([0.5 * sa[..., None].repeat(3, -1), sa[..., None]], -1)
                       .astype(np.float32), z=rng.choice([1.5, 2.5], size=sw.shape).astype(np.float32),
                       data_window=sw, display_window=DISPLAY)
    shutter = Shutter(-0.5, 0.5, "tent")
    out, _ = vector_blur(layer, u, v, shutter=shutter, samples=samples, static=static,
                         static_op=("zmin" if static_mode == 2 else "over"), fill_holes=False)
    times = shutter.slice_times(samples)
    want, wwin = naive.vector_blur(layer, u, v, times, shutter.weights(times), static=static,
                                   static_depth=(static_mode == 2), spacing=shutter.length / samples)
    both = out.data_window.union(wwin)
    ref = on(Layer(rgba=want, z=None, data_window=wwin, display_window=DISPLAY), both)
    np.testing.assert_allclose(on(out, both), ref, rtol=0, atol=TOL)


def _square_coverage(shape, cx, cy, half, angle, ss=32):
    """Coverage of each pixel by a square (centre, half side, rotation), ss x ss samples per pixel."""
    h, w = shape
    o = (np.arange(ss) + 0.5) / ss
    ys = (np.arange(h)[:, None, None, None] + o[None, None, :, None])
    xs = (np.arange(w)[None, :, None, None] + o[None, None, None, :])
    c, s = np.cos(angle), np.sin(angle)
    px, py = xs - cx, ys - cy
    inside = (np.abs(c * px + s * py) <= half) & (np.abs(-s * px + c * py) <= half)
    return inside.mean(axis=(2, 3))


def test_opaque_edges_move_as_edges_not_boxes():
    """A sub-pixel shift of an antialiased opaque square: each edge pixel moved as the straight edge its
    coverage says (``edges``, the default) lands where the shifted square is; moved as a uniform box it
    gets a second box filter across every edge.  Measured against the shifted square's own coverage."""
    shape, cx, cy, half, angle = (32, 32), 15.3, 14.6, 7.0, 0.35
    a = _square_coverage(shape, cx, cy, half, angle).astype(np.float32)
    win = Window(0, 0, shape[1] - 1, shape[0] - 1)
    rgba = np.stack([0.8 * a, 0.5 * a, 0.2 * a, a], -1).astype(np.float32)
    layer = Layer(rgba=rgba, z=np.where(a > 0, 2.0, np.inf).astype(np.float32), data_window=win,
                  display_window=win)
    du, dv = 0.45, 0.3  # one time sample at t = 1: a pure shift
    want = _square_coverage(shape, cx + du, cy + dv, half, angle)
    u, v = np.full(shape, du, np.float32), np.full(shape, dv, np.float32)
    # the corners are not straight edges; away from them (2 px) the sides are exact but for the coverage
    # estimate's own sampling
    c, s = np.cos(angle), np.sin(angle)
    corners = [(cx + du + c * px - s * py, cy + dv + s * px + c * py) for px in (-half, half) for py in (-half, half)]
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]] + 0.5
    sides = np.all([np.hypot(xx - x, yy - y) > 2.5 for x, y in corners], axis=0)
    errors = {}
    for edges in (True, False):
        out, _ = vector_blur(layer, u, v, shutter=Shutter(0.5, 1.5), samples=1, edges=edges, fill_holes=False)
        got = pad_layer(out, win).rgba[..., 3].astype(np.float64)
        errors[edges] = (float(np.sqrt(((got - want) ** 2).mean())), float(np.abs(got - want)[sides].max()))
    assert errors[True][0] < 0.2 * errors[False][0], errors
    assert errors[True][1] < 0.01 < errors[False][1], errors


def _scene(fast_in_front: bool):
    """Uniform grey background (Z 10, still) and a red bar 4 px wide moving 12 px/frame right."""
    win = Window(0, 0, 39, 9)
    rgba = np.zeros(win.shape + (4,), np.float32)
    rgba[...] = [0.2, 0.2, 0.2, 1.0]
    z = np.full(win.shape, 10.0, np.float32)
    u = np.zeros(win.shape, np.float32)
    bar = (slice(2, 8), slice(16, 20))
    rgba[bar] = [1.0, 0.0, 0.0, 1.0]
    z[bar] = 1.0 if fast_in_front else 20.0
    u[bar] = 12.0
    return Layer(rgba=rgba, z=z, data_window=win, display_window=win), u, np.zeros_like(u), bar


def test_near_fast_object_smears_over_the_far_background():
    layer, u, v, bar = _scene(fast_in_front=True)
    out, _ = vector_blur(layer, u, v, samples=12)
    r = on(out, layer.data_window)
    # truth: the bar at each time (at sub-pixel positions: half-pixel steps here) over the still
    # background, by exact area; the background is uniform, so filling uncovered pixels is exact too
    times = Shutter().slice_times(12)
    truth = np.zeros_like(r)
    cols = np.arange(r.shape[1], dtype=np.float64)
    for t in times:
        x0 = 16 + t * 12
        cov = np.clip(np.minimum(cols + 1, x0 + 4) - np.maximum(cols, x0), 0, 1)
        img = np.array(layer.rgba, np.float64)
        img[bar] = [0.2, 0.2, 0.2, 1.0]
        img[2:8] = cov[None, :, None] * [1.0, 0.0, 0.0, 1.0] + (1 - cov[None, :, None]) * img[2:8]
        truth += img / 12
    np.testing.assert_allclose(r, truth, atol=TOL)
    assert np.all(r[..., 3] == pytest.approx(1.0))  # no holes where the bar was
    assert r[4, 11, 0] > 0.2  # red reaches 5 px left of the bar...
    assert r[4, 25, 0] > 0.2  # ...and 6 px right of it


def test_far_moving_object_does_not_smear_over_a_near_one():
    layer, u, v, bar = _scene(fast_in_front=False)
    # a near still block left of the bar, where the bar's smear passes
    layer.rgba[2:8, 8:14] = [0.0, 0.0, 1.0, 1.0]
    layer.z[2:8, 8:14] = 0.5
    out, _ = vector_blur(layer, u, v, samples=12)
    r = on(out, layer.data_window)
    np.testing.assert_allclose(r[2:8, 8:14], np.broadcast_to([0, 0, 1, 1], (6, 6, 4)), atol=TOL)
    # and over the far background the bar still smears
    assert r[4, 22, 0] > 0.2 and r[4, 6, 0] == pytest.approx(0.2)


def test_moving_only_layer_holes_stay_empty():
    layer, u, v, bar = _scene(fast_in_front=True)
    only = np.zeros_like(layer.rgba)
    only[bar] = layer.rgba[bar]
    moving = Layer(rgba=only, z=np.where(np.any(only != 0, -1), layer.z, np.inf).astype(np.float32),
                   data_window=layer.data_window, display_window=layer.display_window)
    a, _ = vector_blur(moving, u, v, samples=8, fill_holes=True)
    b, _ = vector_blur(moving, u, v, samples=8, fill_holes=False)
    np.testing.assert_array_equal(a.rgba, b.rgba)
    # total coverage is conserved: 24 pixels of alpha 1 smeared, nothing invented
    assert a.rgba[..., 3].astype(np.float64).sum() == pytest.approx(24.0)


def _disc_frames(n_times, r=4.0, c=(0.9, 0.6, 0.2), motion=(14.0, 6.0), size=(32, 48)):
    """Accumulated truth (n_times sub-frames over [-0.5, 0.5]) and the centre frame with vectors."""
    h, w = size
    cx, cy = 22.0, 15.0
    times = Shutter().slice_times(n_times)
    acc = np.zeros((h, w, 4))
    for t in times:
        a = naive.disc_alpha(h, w, cx + t * motion[0], cy + t * motion[1], r)
        acc += np.concatenate([np.array(c) * a[..., None], a[..., None]], -1) / n_times
    a = naive.disc_alpha(h, w, cx, cy, r)
    rgba = np.concatenate([np.array(c) * a[..., None], a[..., None]], -1).astype(np.float32)
    win = Window(0, 0, w - 1, h - 1)
    frame = Layer(rgba=rgba, z=np.where(a > 0, 3.0, np.inf).astype(np.float32), data_window=win,
                  display_window=win)
    u = np.where(a > 0, motion[0], 0).astype(np.float32)
    v = np.where(a > 0, motion[1], 0).astype(np.float32)
    return acc, frame, u, v


def test_translating_disc_approaches_accumulated_truth():
    truth, frame, u, v = _disc_frames(256)
    errs = []
    for s in (2, 4, 8, 32):
        out, _ = vector_blur(frame, u, v, samples=s)
        d = on(out, frame.data_window) - truth
        errs.append(float(np.sqrt(np.mean(d * d))))
    assert errs == sorted(errs, reverse=True) and errs[0] > 3 * errs[-1], errs
    assert errs[-1] < 0.01


def test_file_interface_scale_y_up_and_nan_vectors(tmp_path):
    _, frame, u, v = _disc_frames(4)
    f1, f2 = str(tmp_path / "a.exr"), str(tmp_path / "b.exr")
    write_layer(Layer(rgba=frame.rgba, z=frame.z, data_window=frame.data_window,
                      display_window=frame.display_window, extra={"mv.u": u, "mv.v": v}), f1)
    up = v.copy()
    up[3, 3] = np.nan
    write_layer(Layer(rgba=frame.rgba, z=frame.z, data_window=frame.data_window,
                      display_window=frame.display_window, extra={"mv.u": 0.5 * u, "mv.v": -0.5 * up}), f2)
    a = blur_vectors(f1, "mv", samples=8)
    b = blur_vectors(f2, "mv", samples=8, vector_scale=2.0, y_up=True)
    np.testing.assert_allclose(b.layer.rgba, a.layer.rgba, atol=TOL)
    assert any("NaN or infinite motion" in w and f2 in w and " 1 pixel" in w for w in b.warnings)
    assert not a.warnings
    with pytest.raises(InputError):
        blur_vectors(f1, "motion")


def test_beachball_vectors():
    path = exr_images("Beachball", "singlepart.0001.exr")
    spec = f"{path}:left"
    res = blur_vectors(spec, "forward.left", samples=4)
    src = read_layer(spec)
    out = res.layer
    assert out.data_window.union(src.data_window) == out.data_window
    rgba = out.rgba.astype(np.float64)
    assert np.isfinite(rgba).all() and rgba[..., 3].max() <= 1 + 1e-3 and rgba[..., 3].min() >= 0
    # blur spreads coverage but does not create or lose much of it (edges leave the data window: no)
    assert rgba[..., 3].sum() == pytest.approx(src.rgba[..., 3].astype(np.float64).sum(), rel=0.05)


def _split_background_bar():
    """A red bar (x 16..19, Z 1) moving 12 px/frame right over a still background that is blue left of
    x = 18 and green from x = 18 on (Z 10): the background hidden by the bar is unknown, the bar's two
    halves sit in front of different colours."""
    layer, u, v, bar = _scene(fast_in_front=True)
    layer.rgba[:, :18] = [0.0, 0.0, 0.8, 1.0]
    layer.rgba[:, 18:] = [0.0, 0.8, 0.0, 1.0]
    layer.rgba[bar] = [1.0, 0.0, 0.0, 1.0]
    return layer, u, v, bar


def test_holes_take_the_background_the_object_leaves_behind():
    layer, u, v, bar = _split_background_bar()
    # one slice at t = +0.25: the bar is 3 px right of its frame position and has uncovered x 16..18,
    # which lie behind it (to its left): the background there is the blue it left behind, even at x 18,
    # nearer to the green on its other side
    late, _ = vector_blur(layer, u, v, shutter=Shutter(0.0, 0.5), samples=1)
    r = on(late, layer.data_window)
    np.testing.assert_allclose(r[2:8, 16:19], np.broadcast_to([0, 0, 0.8, 1], (6, 3, 4)), atol=TOL)
    np.testing.assert_allclose(r[2:8, 19:23], np.broadcast_to([1, 0, 0, 1], (6, 4, 4)), atol=TOL)
    # at t = -0.25 the bar went left, so the pixels it uncovered (x 17..19) take the green on its right
    early, _ = vector_blur(layer, u, v, shutter=Shutter(-0.5, 0.0), samples=1)
    r = on(early, layer.data_window)
    np.testing.assert_allclose(r[2:8, 17:20], np.broadcast_to([0, 0.8, 0, 1], (6, 3, 4)), atol=TOL)


def test_holes_at_sub_pixel_positions_are_partly_filled():
    layer, u, v, bar = _split_background_bar()
    # t = +0.125: 1.5 px right; x 16 is uncovered, x 17 half covered by the bar's trailing edge
    out, _ = vector_blur(layer, u, v, shutter=Shutter(0.0, 0.25), samples=1)
    r = on(out, layer.data_window)
    np.testing.assert_allclose(r[4, 16], [0, 0, 0.8, 1], atol=TOL)
    np.testing.assert_allclose(r[4, 17], [0.5, 0, 0.4, 1], atol=TOL)
    np.testing.assert_allclose(r[4, 21], [0.5, 0.4, 0, 1], atol=TOL)  # leading edge half over the green


def test_static_layer_fills_the_holes():
    layer, u, v, bar = _split_background_bar()
    sw = layer.data_window
    static = Layer(rgba=np.broadcast_to(np.float32([0.3, 0.3, 0.3, 1.0]), sw.shape + (4,)).copy(),
                   z=np.full(sw.shape, 50.0, np.float32), data_window=sw, display_window=sw)
    out, _ = vector_blur(layer, u, v, shutter=Shutter(0.0, 0.5), samples=1, static=static, static_op="over")
    r = on(out, sw)
    np.testing.assert_allclose(r[2:8, 16:19], np.broadcast_to([0.3, 0.3, 0.3, 1], (6, 3, 4)), atol=TOL)
    np.testing.assert_allclose(r[:, :16], layer.rgba[:, :16], atol=TOL)  # elsewhere the frame covers it


def test_backward_vectors_and_nuke_y_up(tmp_path):
    _, frame, u, v = _disc_frames(4)
    f1, f2 = str(tmp_path / "fwd.exr"), str(tmp_path / "bwd.exr")
    write_layer(Layer(rgba=frame.rgba, z=frame.z, data_window=frame.data_window,
                      display_window=frame.display_window, extra={"forward.u": u, "forward.v": v}), f1)
    # Nuke's backward layer, y up: points to where the pixel was a frame earlier, v up the image
    write_layer(Layer(rgba=frame.rgba, z=frame.z, data_window=frame.data_window,
                      display_window=frame.display_window, extra={"backward.u": -u, "backward.v": v}), f2)
    a = blur_vectors(f1, "forward", samples=8, shutter=Shutter(0.0, 1.0))
    b = blur_vectors(f2, "backward", samples=8, shutter=Shutter(0.0, 1.0), direction="backward", y_up=True)
    np.testing.assert_allclose(b.layer.rgba, a.layer.rgba, atol=TOL)
    c = blur_vectors(f2, "backward", samples=8, shutter=Shutter(0.0, 1.0))  # read as forward: the other way
    assert c.layer.data_window != a.layer.data_window
    with pytest.raises(UsageError):
        blur_vectors(f1, "forward", direction="sideways")


def test_error_keeps_falling_past_the_nearest_pixel_floor():
    # 40 px/frame: from 32 samples on the slices are closer than 2 px, where nearest-pixel splatting
    # stopped improving; area splatting keeps getting closer to the accumulated truth
    truth, frame, u, v = _disc_frames(512, motion=(40.0, 13.0), size=(40, 72))
    errs = {}
    for s in (8, 16, 32):
        out, _ = vector_blur(frame, u, v, samples=s)
        d = on(out, frame.data_window) - truth
        errs[s] = float(np.sqrt(np.mean(d * d)))
    assert errs[8] > 2 * errs[16] > 4 * errs[32] * 0.9, errs
