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


# --------------------------------------------------------------------------- JPEG and DPX plates

def _oiio_values(path) -> np.ndarray:
    """The file's pixels as OpenImageIO decodes them (0..1 floats: what the colour curves apply to)."""
    inp = oiio.ImageInput.open(str(path))
    try:
        return np.asarray(inp.read_image(0, 0, 0, 3, "float"), np.float32)
    finally:
        inp.close()


@pytest.fixture
def gradient():
    """An 8-bit RGB gradient (smooth, so that JPEG keeps it close)."""
    y, x = np.mgrid[0:16, 0:24]
    return np.stack([x * 10, y * 15, 255 - x * 10], axis=-1).astype(np.uint8)


def _write_spec(path, px, fmt, **attributes):
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(px.shape[1], px.shape[0], px.shape[2], fmt)
    for k, v in attributes.items():
        spec.attribute(k, v)
    assert out.open(str(path), spec), out.geterror()
    out.write_image(px)
    out.close()
    return str(path)


def test_jpeg_plate_is_srgb_opaque_and_infinitely_far(tmp_path, gradient):
    path = _write_spec(tmp_path / "plate.jpg", gradient, "uint8")
    layer = read_layer(path)
    # JPEG is sRGB (OpenImageIO says srgb_rec709_scene): decoded by the sRGB curve from what the file holds
    np.testing.assert_allclose(layer.rgba[..., :3], srgb_to_linear(_oiio_values(path)), rtol=1e-5, atol=1e-6)
    assert (layer.rgba[..., 3] == 1).all() and np.isposinf(layer.z).all()
    assert layer.z.shape == gradient.shape[:2]


@pytest.mark.parametrize("transfer, curve", [
    ("Linear", "linear"),              # OpenImageIO: lin_rec709_scene
    ("ITU-R 709-4", "srgb"),           # srgb_rec709_scene
    ("Logarithmic", "cineon"),         # KodakLog: a log scan
    ("User defined", "srgb"),          # no colour space: integers are sRGB-encoded
])
@pytest.mark.parametrize("bits", ["uint10", "uint16"])
def test_dpx_plate_reads_linear_by_what_openimageio_reports(tmp_path, gradient, transfer, curve, bits):
    from rgbaz.io.texture import cineon_to_linear

    path = _write_spec(tmp_path / "plate.dpx", gradient, bits, **{"dpx:Transfer": transfer})
    stored = _oiio_values(path)
    want = {"linear": stored, "srgb": srgb_to_linear(stored), "cineon": cineon_to_linear(stored)}[curve]
    layer = read_layer(path)
    np.testing.assert_allclose(layer.rgba[..., :3], want, rtol=1e-5, atol=1e-6)
    assert (layer.rgba[..., 3] == 1).all() and np.isposinf(layer.z).all()
    # --input-colorspace overrides the header
    np.testing.assert_allclose(read_layer(path, input_colorspace="linear").rgba[..., :3], stored, rtol=1e-6)


def test_cineon_curve_black_white_and_monotone():
    from rgbaz.io.texture import cineon_to_linear

    codes = np.arange(1024) / 1023
    lin = cineon_to_linear(codes)
    assert abs(lin[95]) < 1e-6 and abs(lin[685] - 1) < 1e-6 and (np.diff(lin) > 0).all()


@pytest.mark.parametrize("ext, fmt", [("jpg", "uint8"), ("dpx", "uint10")])
@pytest.mark.parametrize("op", ["over", "zmin", "comp"])
def test_jpeg_and_dpx_plates_composite_behind_layers_with_depth(tmp_path, gradient, capsys, ext, fmt, op):
    from conftest import cli

    from rgbaz.io.exr import write_layer

    plate = _write_spec(tmp_path / f"plate.{ext}", gradient, fmt)
    h, w = gradient.shape[:2]
    rgba = np.zeros((h, w, 4), np.float32)
    rgba[:8] = (0.25, 0.0, 0.0, 0.5)  # the top half covered, half transparent, at depth 3
    fg_layer = Layer.from_arrays(rgba, z=np.where(np.arange(h)[:, None] < 8, 3.0, np.inf) * np.ones((1, w)))
    fg = str(tmp_path / "fg.exr")
    write_layer(fg_layer, fg, colour_type="float")
    out = tmp_path / "out.exr"
    args = [fg, plate] if op == "over" else [plate, fg]  # zmin/comp: the order does not matter for the depth
    code, _, err = cli(capsys, op, *args, "-o", out)
    assert code == 0, err
    got = read_layer(str(out))
    bg = read_layer(plate).rgba
    if op == "zmin":  # the nearest input: the fg where it has a pixel, the plate elsewhere
        want = np.where(rgba[..., 3:] > 0, rgba, bg)
    else:  # over, and comp of a layer in front of an infinitely far plate, is the fg over the plate
        want = rgba + (1 - rgba[..., 3:]) * bg
    np.testing.assert_allclose(got.rgba.astype(np.float32), want, rtol=2e-3, atol=2e-3)  # half output
    assert (got.z[:8] == 3).all() and np.isposinf(got.z[8:]).all()


@pytest.mark.parametrize("ext, fmt", [("jpg", "uint8"), ("dpx", "uint10")])
def test_info_says_jpeg_and_dpx_plates_have_no_depth(tmp_path, gradient, ext, fmt):
    from rgbaz.apps.info import describe, format_text

    desc = describe(_write_spec(tmp_path / f"plate.{ext}", gradient, fmt, **({"dpx:Transfer": "Logarithmic"}
                                                                           if ext == "dpx" else {})))
    text = format_text(desc)
    assert "a plate without Z: infinitely far for zmin and comp" in text
    # how the readers make it linear, by what OpenImageIO reports
    want = {"jpg": ("srgb", "srgb_rec709_scene"), "dpx": ("cineon", "KodakLog")}[ext]
    assert (desc["parts"][0]["encoding"], desc["parts"][0]["colorspace"]) == want
    assert f"read as {want[0]} (oiio:ColorSpace {want[1]}), made linear" in text
    assert f"scanlineimage, {'jpeg' if ext == 'jpg' else 'dpx'}," in text  # its format, not "None"
