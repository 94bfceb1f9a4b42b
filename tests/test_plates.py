"""Plates: PNG/TIFF inputs wherever a flat layer is accepted, linear by their metadata, infinitely far."""
from __future__ import annotations

import numpy as np
import pytest

from rgbaz.core.errors import InputError
from rgbaz.core.model import Layer
from rgbaz.io.exr import read, read_layer
from rgbaz.io.texture import srgb_to_linear
from rgbaz.ops import composite as C

oiio = pytest.importorskip("OpenImageIO")


def _write(path, px, fmt):
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(px.shape[1], px.shape[0], px.shape[2], fmt))
    out.write_image(px)
    out.close()


@pytest.fixture
def png(tmp_path):
    px = np.array([[[0, 128, 255], [64, 64, 64]]], np.uint8)
    p = tmp_path / "plate.png"
    _write(p, px, "uint8")
    return str(p), px


def test_png_is_read_linear_opaque_and_infinitely_far(png):
    path, px = png
    layer = read_layer(path)
    np.testing.assert_allclose(layer.rgba[..., :3], srgb_to_linear(px / 255.0), rtol=1e-5, atol=1e-6)
    assert (layer.rgba[..., 3] == 1).all() and np.isposinf(layer.z).all()
    as_linear = read_layer(path, input_colorspace="linear")
    np.testing.assert_allclose(as_linear.rgba[..., :3], px / 255.0, rtol=1e-6)
    assert isinstance(read(path), Layer)


def test_float_tiff_is_linear(tmp_path):
    px = np.array([[[0.25, 0.5, 2.0, 0.5]]], np.float32)
    p = tmp_path / "plate.tif"
    _write(p, px, "float")
    layer = read_layer(str(p))
    # float TIFF: linear; its alpha is associated (TIFF's default), so the colour stays as stored
    np.testing.assert_allclose(layer.rgba[0, 0], px[0, 0], rtol=1e-6)


@pytest.mark.parametrize("op", ["over", "zmin", "comp"])
def test_a_plate_is_behind_every_layer_with_depth(png, op):
    path, _ = png
    plate = read_layer(path)
    fg = Layer.from_arrays(np.array([[[0.5, 0, 0, 0.5], [0, 0, 0, 0]]], np.float32), z=np.array([[3.0, 4.0]]))
    ref = C.over([fg, plate]).rgba
    if op == "zmin":  # the nearest input's pixel: the fg where it has one, else the plate's
        ref = np.where(fg.rgba[..., 3:] > 0, fg.rgba, plate.rgba)
    out = getattr(C, op)([plate, fg] if op != "over" else [fg, plate])
    np.testing.assert_allclose(out.rgba, ref, rtol=1e-6, atol=1e-7)
    assert out.z[0, 0] == 3.0 and np.isposinf(out.z[0, 1])


def test_unreadable_files_keep_one_line_errors(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_text("hello")
    with pytest.raises(InputError, match=r"bad magic number.*nor an image OpenImageIO reads") as e:
        read_layer(str(bad))
    assert "\n" not in str(e.value)
    with pytest.raises(InputError, match="no such file"):
        read_layer(str(tmp_path / "missing.png"))


def test_info_says_a_plate_has_no_depth(png):
    from rgbaz.apps.info import describe, format_text

    path, _ = png
    text = format_text(describe(path))
    assert "3 part" not in text and "a plate without Z: infinitely far for zmin and comp" in text
