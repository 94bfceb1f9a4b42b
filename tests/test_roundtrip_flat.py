"""Flat round trips: read, write, read again gives identical pixels.

Covers half, float and uint channels, Z with inf/NaN, per-channel alpha,
extra channels, data windows off the origin and outside the display window,
every lossless compression, single-part (``write_layer``) and multi-part
(``write_parts``) files, and the real Beachball images when present.
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import exr_images

OpenEXR = pytest.importorskip("OpenEXR")

from rgbaz.io import check_file, read_layer, write_layer, write_parts  # noqa: E402
from rgbaz.core.model import Layer, Window  # noqa: E402

LOSSLESS = ("none", "rle", "zips", "zip", "piz")


def _box(w: Window):
    return (np.array([w.x0, w.y0], np.int32), np.array([w.x1, w.y1], np.int32))


SOURCE_WINDOW, SOURCE_DISPLAY = Window(3, -2, 12, 5), Window(0, 0, 9, 9)


def _source(path, colour_dtype, window=SOURCE_WINDOW, display=SOURCE_DISPLAY):
    h, w = window.shape
    rng = np.random.default_rng(11)
    ch = {c: rng.uniform(-1, 4, (h, w)).astype(colour_dtype) for c in ("R", "G", "B")}
    a = rng.uniform(0, 1, (h, w)).astype(colour_dtype)
    a[0, :3] = 0  # a 1x1 window is then one empty pixel
    ch["A"] = a
    for c in ("R", "G", "B"):
        ch[c][0, :2] = 0  # two empty pixels: alpha 0 and rgb 0
    z = rng.uniform(0.1, 1e4, (h, w)).astype(np.float32)
    zf = z.reshape(-1)
    zf[[1 % zf.size, 2 % zf.size, 3 % zf.size]] = np.inf, np.nan, 0.0  # inf, NaN, 0 where there is room
    ch["Z"] = z
    ch["ZBack"] = z + 1
    ch["AR"], ch["AG"], ch["AB"] = a.copy(), a.copy(), a.copy()
    ch["id"] = rng.integers(0, 2**32 - 1, (h, w), dtype=np.uint32)  # beyond float32's 2^24
    ch["motion.u"] = rng.normal(size=(h, w)).astype(np.float16)
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                  "dataWindow": _box(window), "displayWindow": _box(display)},
                 {k: v.copy() for k, v in ch.items()}).write(str(path))
    return ch


def _same_layer(a: Layer, b: Layer):
    assert a.data_window == b.data_window and a.display_window == b.display_window
    assert a.rgba.dtype == b.rgba.dtype
    np.testing.assert_array_equal(a.rgba, b.rgba)
    for name in ("z", "zback", "alpha_rgb"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y)  # NaN == NaN here
    assert set(a.extra) == set(b.extra)
    for k in a.extra:
        assert a.extra[k].dtype == b.extra[k].dtype, k
        np.testing.assert_array_equal(a.extra[k], b.extra[k])


@pytest.mark.parametrize("colour", [np.float16, np.float32, np.uint32], ids=["half", "float", "uint"])
@pytest.mark.parametrize("compression", LOSSLESS)
def test_single_part_round_trip(tmp_path, colour, compression):
    src = _source(tmp_path / "src.exr", colour)
    extra = ("id", "motion.u")
    first = read_layer(str(tmp_path / "src.exr"), extra=extra)
    # the first read is faithful to the file (uint as uint, not normalised; half as half)
    np.testing.assert_array_equal(first.extra["id"], src["id"])
    np.testing.assert_array_equal(first.rgba[..., 0], src["R"].astype(first.rgba.dtype))
    assert first.rgba.dtype == (np.float16 if colour == np.float16 else np.float32)
    assert np.isinf(first.z[0, 0]) and np.isinf(first.z[0, 1])  # empty pixels get Z = +inf
    write_layer(first, str(tmp_path / "copy.exr"), compression=compression)
    check_file(str(tmp_path / "copy.exr"))
    second = read_layer(str(tmp_path / "copy.exr"), extra=extra)
    _same_layer(first, second)
    assert second.channel_types["id"] == "uint"


def test_empty_and_one_pixel_windows(tmp_path):
    for window in (Window(5, 5, 5, 5), Window(-3, 7, -3, 7)):
        _source(tmp_path / "one.exr", np.float16, window=window)
        first = read_layer(str(tmp_path / "one.exr"))
        write_layer(first, str(tmp_path / "one_copy.exr"))
        _same_layer(first, read_layer(str(tmp_path / "one_copy.exr")))


def test_multi_part_round_trip(tmp_path):
    names = []
    layers = []
    for i, (dtype, window) in enumerate([(np.float16, Window(0, 0, 7, 5)), (np.float32, Window(-4, 2, 3, 9)),
                                          (np.uint32, Window(10, 10, 10, 12))]):
        _source(tmp_path / f"p{i}.exr", dtype, window=window)
        layers.append(read_layer(str(tmp_path / f"p{i}.exr"), extra=("id", "motion.u")))
        names.append(f"layer{i}")
    write_parts(layers, str(tmp_path / "multi.exr"), names=names, compression="piz")
    assert len(check_file(str(tmp_path / "multi.exr"))) == 3
    again = [read_layer(f"{tmp_path / 'multi.exr'}:{n}", extra=("id", "motion.u")) for n in names]
    for a, b in zip(layers, again, strict=True):
        _same_layer(a, b)
    # and once more through write_parts: still identical
    write_parts(again, str(tmp_path / "multi2.exr"), names=names)
    for n, a in zip(names, layers, strict=True):
        _same_layer(a, read_layer(f"{tmp_path / 'multi2.exr'}:{n}", extra=("id", "motion.u")))


def test_write_parts_rejects_duplicate_names(tmp_path):
    from rgbaz.core.errors import UsageError

    _source(tmp_path / "a.exr", np.float16)
    layer = read_layer(str(tmp_path / "a.exr"))
    with pytest.raises(UsageError):
        write_parts([layer, layer], str(tmp_path / "dup.exr"), names=["x", "x"])
    assert not (tmp_path / "dup.exr").exists()


@pytest.mark.realfiles
def test_real_single_and_multi_part_round_trip(tmp_path):
    single = exr_images("Beachball", "singlepart.0001.exr")
    multi = exr_images("Beachball", "multipart.0001.exr")
    extra = ("forward.left.u", "forward.left.v", "disparityL.x")
    a = read_layer(str(single), extra=extra)
    write_layer(a, str(tmp_path / "single.exr"), compression="zips")
    _same_layer(a, read_layer(str(tmp_path / "single.exr"), extra=extra))
    left = read_layer(f"{single}:left")
    write_layer(left, str(tmp_path / "left.exr"))
    _same_layer(left, read_layer(str(tmp_path / "left.exr")))
    names = ["rgba_right", "depth_left", "forward_left"]
    extras = [(), (), ("forward.u", "forward.v")]
    parts = [read_layer(f"{multi}:{n}", extra=e) for n, e in zip(names, extras, strict=True)]
    write_parts(parts, str(tmp_path / "multi.exr"), names=names)
    for n, e, p in zip(names, extras, parts, strict=True):
        _same_layer(p, read_layer(f"{tmp_path / 'multi.exr'}:{n}", extra=e))


def test_multipart_view_joins_colour_and_depth_parts():
    """``multipart.exr:left`` reads the view's colour part and the Z of its depth part."""
    from conftest import exr_images
    import OpenEXR

    path = exr_images("Beachball", "multipart.0001.exr")
    layer = read_layer(f"{path}:left", require_z=True)
    parts = {p.header["name"]: p for p in OpenEXR.File(str(path), separate_channels=True).parts}
    rgba_part, depth_part = parts["rgba_left"], parts["depth_left"]
    (x0, y0), _ = rgba_part.header["dataWindow"]
    (dx0, dy0), (dx1, dy1) = depth_part.header["dataWindow"]
    assert (layer.data_window.x0, layer.data_window.y0) == (x0, y0)
    np.testing.assert_array_equal(layer.rgba[..., 0], rgba_part.channels["R"].pixels)
    z = depth_part.channels["Z"].pixels.astype(np.float32)
    sub = layer.z[dy0 - y0: dy1 - y0 + 1, dx0 - x0: dx1 - x0 + 1]
    empty = np.all(layer.rgba[dy0 - y0: dy1 - y0 + 1, dx0 - x0: dx1 - x0 + 1] == 0, axis=-1)
    np.testing.assert_array_equal(sub[~empty], z[~empty])
    # a part chosen by name finds its view's depth part too
    assert read_layer(f"{path}:rgba_left", require_z=True).z is not None
