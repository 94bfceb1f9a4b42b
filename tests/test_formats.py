"""Outputs are what they say (issue 14, part 2): formats by extension, their bit depths and
alpha, the display-referred 8-bit case, OCIO display transforms, the errors; ``info FILE:NAME``
and the default view of a single-part multi-view file."""
from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest

from conftest import SAMPLES, exr_images, run_rgbaz
from rgbaz.core.errors import UsageError
from rgbaz.io import read_layer, write_layer, write_parts
from rgbaz.io.image import PIXEL_TYPES, check_output, is_exr_path, srgb_encode
from rgbaz.core.model import Layer, Window

EXR_MAGIC = b"\x76\x2f\x31\x01"
LAYER0 = SAMPLES / "crossing_planes" / "layer0.exr"
LAYER1 = SAMPLES / "crossing_planes" / "layer1.exr"


def _srgb(x):
    """IEC 61966-2-1, written out here on its own."""
    x = np.clip(x, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def _read(path, unassociated=False):
    """(spec, float pixels) as OpenImageIO reads them; ``unassociated`` keeps stored alpha as is."""
    import OpenImageIO as oiio

    config = oiio.ImageSpec()
    if unassociated:
        config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    px = np.asarray(inp.read_image(0, 0, 0, spec.nchannels, "float"), np.float64)
    inp.close()
    return spec, px


def _ramp(dtype=np.float16, w=16, h=4) -> Layer:
    """A layer whose colour covers 0..1 with alpha 0.25..1, premultiplied."""
    x = np.linspace(0, 1, w, dtype=np.float32)[None, :].repeat(h, 0)
    a = np.linspace(0.25, 1, h, dtype=np.float32)[:, None].repeat(w, 1)
    rgba = np.stack([x * a, (1 - x) * a, 0.5 * x * a, a], -1).astype(dtype)
    win = Window(0, 0, w - 1, h - 1)
    return Layer(rgba=rgba, z=np.full((h, w), 3.0, np.float32), data_window=win, display_window=win)


# --------------------------------------------------------------------------- formats and depths

@pytest.mark.parametrize("ext, half, fmt, pixel, channels", [
    (".tif", True, "tiff", "half", 4),
    (".tif", False, "tiff", "float", 4),
    (".png", True, "png", "uint16", 4),
    (".jxl", True, "jpegxl", "half", 4),
    (".dpx", True, "dpx", "float", 4),
    (".hdr", False, "hdr", "float", 3),
    (".pfm", False, "pnm", "float", 3),
    (".ppm", True, "pnm", "uint16", 3),
    (".tga", True, "targa", "uint8", 4),
    (".jpg", True, "jpeg", "uint8", 3),
    (".bmp", True, "bmp", "uint8", 4),
])
def test_each_extension_writes_its_format_at_its_depth(ext, half, fmt, pixel, channels, tmp_path):
    layer = _ramp(np.float16 if half else np.float32)
    out = tmp_path / f"out{ext}"
    write_layer(layer, str(out))
    assert out.read_bytes()[:4] != EXR_MAGIC
    spec, px = _read(out)
    assert str(spec.format) == pixel and spec.nchannels == channels, (str(spec.format), spec.nchannels)
    if pixel in ("half", "float", "uint16") and channels == 4:
        # linear and premultiplied as OpenImageIO hands images over: the layer's values back
        step = 1 / 65535 if pixel == "uint16" else 1e-3
        assert np.allclose(px, layer.rgba.astype(np.float64), atol=4 * step + 1e-3)


def test_the_table_is_what_openimageio_writes(tmp_path):
    """Every row of PIXEL_TYPES is what the writer keeps (a 16-bit TIFF stays 16-bit)."""
    import OpenImageIO as oiio

    exts = {"tiff": ".tif", "jpegxl": ".jxl", "dpx": ".dpx", "fits": ".fits", "rla": ".rla",
            "png": ".png", "sgi": ".sgi", "iff": ".iff", "targa": ".tga", "webp": ".webp", "gif": ".gif",
            "ico": ".ico", "bmp": ".bmp", "jpeg": ".jpg", "hdr": ".hdr", "pnm": ".ppm"}
    assert set(exts) <= set(PIXEL_TYPES)
    for fmt, ext in exts.items():
        out = tmp_path / f"t{ext}"
        write_layer(_ramp(np.float16, 8, 8), str(out))
        inp = oiio.ImageInput.open(str(out))
        assert inp.format_name() == fmt
        got = str(inp.spec().format)
        inp.close()
        want = PIXEL_TYPES[fmt][0]
        # FITS says float for what its writer stores as half; FITS has no half
        assert got == want or (fmt == "fits" and got == "float"), (fmt, got, want)


def test_eight_bit_is_srgb_on_unpremultiplied_colour_with_alpha(tmp_path):
    layer = _ramp(np.float32)
    out = tmp_path / "out.tga"
    r_layer = tmp_path / "in.exr"
    write_layer(layer, str(r_layer))
    r = run_rgbaz("over", r_layer, "-o", out)
    assert r.returncode == 0, r.stderr
    spec, px = _read(out, unassociated=True)
    assert str(spec.format) == "uint8" and spec.nchannels == 4
    rgba = layer.rgba.astype(np.float64)
    colour = rgba[..., :3] / rgba[..., 3:4]
    assert np.allclose(px[..., :3], _srgb(colour), atol=1 / 255 + 1e-6)
    assert np.allclose(px[..., 3], rgba[..., 3], atol=1 / 255 + 1e-6)


def test_no_alpha_format_is_the_image_over_black(tmp_path):
    layer = _ramp(np.float32)
    out = tmp_path / "out.jpg"
    write_layer(layer, str(out))
    _, px = _read(out)
    want = _srgb(layer.rgba[..., :3].astype(np.float64))
    assert np.abs(px - want).mean() < 0.02  # JPEG is lossy; the curve is on premultiplied colour


def test_outside_the_data_window_is_transparent(tmp_path):
    layer = _ramp(np.float16, 4, 2)
    layer = Layer(rgba=layer.rgba, z=layer.z, data_window=Window(2, 1, 5, 2), display_window=Window(0, 0, 7, 3))
    out = tmp_path / "out.tif"
    write_layer(layer, str(out))
    spec, px = _read(out)
    assert (spec.width, spec.height) == (8, 4)
    assert np.all(px[0] == 0) and np.all(px[:, :2] == 0)
    assert np.allclose(px[1:3, 2:6], layer.rgba, atol=1e-3)


def test_depth_only_format_gets_z(tmp_path):
    layer = _ramp()
    out = tmp_path / "out.zfile"
    write_layer(layer, str(out))
    spec, px = _read(out)
    assert spec.nchannels == 1 and np.allclose(px[..., 0], 3.0)


def test_non_exr_output_carries_software_and_command_line(tmp_path):
    out = tmp_path / "out.png"
    r = run_rgbaz("over", LAYER0, LAYER1, "-o", out)
    assert r.returncode == 0, r.stderr
    spec, _ = _read(out)
    assert spec.getattribute("Software").startswith("rgbaz ")
    assert spec.getattribute("rgbaz:commandLine").startswith("rgbaz over ")


# --------------------------------------------------------------------------- errors

def test_unknown_extension_is_exit_2_before_any_work(tmp_path):
    out = tmp_path / "out.xyz"
    r = run_rgbaz("over", LAYER0, "/no/such/input.exr", "-o", out)
    assert r.returncode == 2
    assert r.stderr.strip().startswith(f"rgbaz: error: {out}: no image format writes '.xyz' files")
    assert len(r.stderr.strip().splitlines()) == 1 and not os.listdir(tmp_path)
    with pytest.raises(UsageError):
        check_output("x.xyz")


def test_deep_output_must_be_exr(tmp_path):
    deep = exr_images("v2", "LowResLeftView", "Balls.exr")
    r = run_rgbaz("merge", deep, "-o", tmp_path / "out.tif")
    assert r.returncode == 2 and "can only be written as EXR" in r.stderr
    with pytest.raises(UsageError):
        write_parts([read_layer(str(LAYER0))], str(tmp_path / "multi.png"))


def test_exr_names():
    assert is_exr_path("a.exr") and is_exr_path("a.EXR") and is_exr_path("-") and is_exr_path("noext")
    assert not is_exr_path("a.tif") and not is_exr_path("a.exr.png")


# --------------------------------------------------------------------------- OCIO

def test_display_transform_with_the_builtin_config(tmp_path):
    src = tmp_path / "grey.exr"
    win = Window(0, 0, 1, 0)
    write_layer(Layer(rgba=np.array([[[0.18, 0.18, 0.18, 1.0], [1.0, 0.0, 0.0, 1.0]]], np.float32), z=None,
                      data_window=win, display_window=win), str(src))
    env = {"OCIO": ""}
    plain, ocio = tmp_path / "plain.tif", tmp_path / "ocio.tif"
    assert run_rgbaz("over", src, "-o", plain, env=env).returncode == 0
    r = run_rgbaz("over", src, "--display", "sRGB - Display", "--display-view", "Un-tone-mapped", "-o", ocio, env=env)
    assert r.returncode == 0, r.stderr
    _, lin = _read(plain)
    _, disp = _read(ocio)
    assert np.allclose(lin[0, 0, :3], 0.18, atol=1e-3)  # without --display a float TIFF stays linear
    assert np.allclose(disp[0, 0, :3], _srgb(0.18), atol=2e-3)  # the un-tone-mapped sRGB view is the curve
    r = run_rgbaz("over", src, "--display", "No Such Display", "-o", tmp_path / "x.png", env=env)
    assert r.returncode == 2 and "is not a display of the OCIO config" in r.stderr
    r = run_rgbaz("over", src, "--display", "sRGB - Display", "-o", tmp_path / "x.exr", env=env)
    assert r.returncode == 2 and "apply to non-EXR outputs" in r.stderr


def test_display_transform_starts_from_the_layers_chromaticities(tmp_path):
    """The same values in ACEScg (chromaticities AP1) and in Rec.709 (none) look different."""
    colour = np.array([[[0.2, 0.1, 0.05, 1.0]]], np.float32)
    win = Window(0, 0, 0, 0)
    rec709, ap1 = tmp_path / "rec709.exr", tmp_path / "ap1.exr"
    write_layer(Layer(rgba=colour, z=None, data_window=win, display_window=win), str(rec709))
    write_layer(Layer(rgba=colour, z=None, data_window=win, display_window=win,
                      attributes={"chromaticities": (0.713, 0.293, 0.165, 0.830, 0.128, 0.044, 0.32168, 0.33767)}),
                str(ap1))
    outs = []
    for src in (rec709, ap1):
        out = tmp_path / f"{src.stem}.tif"
        r = run_rgbaz("over", src, "--display", "sRGB - Display", "--display-view", "Un-tone-mapped", "-o", out,
                      env={"OCIO": ""})
        assert r.returncode == 0, r.stderr
        outs.append(_read(out)[1][0, 0, :3])
    assert np.allclose(outs[0], _srgb(colour[0, 0, :3]), atol=2e-3)  # Rec.709 in, sRGB out: the curve
    assert np.abs(outs[1] - outs[0]).max() > 0.02


def test_display_transform_uses_the_ocio_variable(tmp_path):
    config = tmp_path / "config.ocio"
    config.write_text("""ocio_profile_version: 2
roles: {default: linear, scene_linear: linear}
file_rules:
  - !<Rule> {name: Default, colorspace: default}
displays:
  TestDisplay:
    - !<View> {name: SquareRoot, colorspace: sqrt}
colorspaces:
  - !<ColorSpace> {name: linear, isdata: false}
  - !<ColorSpace>
    name: sqrt
    isdata: false
    from_scene_reference: !<ExponentTransform> {value: [2, 2, 2, 1], direction: inverse}
""")
    src = tmp_path / "in.exr"
    win = Window(0, 0, 0, 0)
    write_layer(Layer(rgba=np.array([[[0.25, 0.25, 0.25, 1.0]]], np.float32), z=None, data_window=win,
                      display_window=win), str(src))
    out = tmp_path / "out.tif"
    r = run_rgbaz("over", src, "--display", "TestDisplay", "-o", out, env={"OCIO": str(config)})
    assert r.returncode == 0, r.stderr
    assert np.allclose(_read(out)[1][0, 0, :3], 0.5, atol=1e-3)


def test_output_help_says_what_each_format_gets():
    r = run_rgbaz("over", "--help")
    text = " ".join(r.stdout.split())
    assert "8-bit sRGB" in text and "OpenImageIO" in text and "--display" in text and "--metadata-from" in text


def test_srgb_encode_matches_the_standard():
    x = np.linspace(-0.5, 1.5, 101)
    assert np.allclose(srgb_encode(x), _srgb(x), atol=1e-6)


# --------------------------------------------------------------------------- selection

def test_info_selects_a_part_by_name(tmp_path):
    a, b = read_layer(str(LAYER0)), read_layer(str(LAYER1))
    multi = tmp_path / "multi.exr"
    write_parts([a, b], str(multi), names=["front", "back"])
    r = run_rgbaz("info", "--json", f"{multi}:back")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)["files"][0]
    assert [p["name"] for p in doc["parts"]] == ["back"] and doc["selection"] == "back"
    r = run_rgbaz("info", f"{multi}:nope")
    assert r.returncode == 2 and "no part, view or channel prefix named 'nope'" in r.stderr


def _stereo(path):
    """A single-part multi-view file: view right (the default) unprefixed, left prefixed."""
    import OpenEXR

    h, w = 2, 3
    chans = {c: np.full((h, w), 0.25, np.float16) for c in ("R", "G", "B", "A")}
    chans.update({f"left.{c}": np.full((h, w), 0.75, np.float16) for c in ("R", "G", "B", "A")})
    chans["Z"] = np.full((h, w), 2.0, np.float32)
    chans["left.Z"] = np.full((h, w), 4.0, np.float32)
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                  "multiView": ["right", "left"]}, chans).write(str(path))


def test_default_view_of_a_single_part_multiview_file_is_selectable(tmp_path):
    src = tmp_path / "stereo.exr"
    _stereo(src)
    right, left = read_layer(f"{src}:right"), read_layer(f"{src}:left")
    assert np.allclose(right.rgba, 0.25) and np.allclose(right.z, 2.0)
    assert np.allclose(left.rgba, 0.75) and np.allclose(left.z, 4.0)
    r = run_rgbaz("info", "--json", "--header-only", f"{src}:right")
    assert r.returncode == 0, r.stderr
    names = [c["name"] for c in json.loads(r.stdout)["files"][0]["parts"][0]["channels"]]
    assert sorted(names) == ["A", "B", "G", "R", "Z"]
    r = run_rgbaz("info", "--json", "--header-only", f"{src}:left")
    names = [c["name"] for c in json.loads(r.stdout)["files"][0]["parts"][0]["channels"]]
    assert all(n.startswith("left.") for n in names) and len(names) == 5
    r = run_rgbaz("over", f"{src}:nope", "-o", tmp_path / "x.exr")
    assert r.returncode == 2 and "view left" in r.stderr and "view right" in r.stderr


def test_real_beachball_right_view(tmp_path):
    src = exr_images("Beachball", "singlepart.0001.exr")
    r = run_rgbaz("over", f"{src}:right", "-o", tmp_path / "right.exr")
    assert r.returncode == 0, r.stderr
    right = read_layer(str(tmp_path / "right.exr"))
    default = read_layer(str(src))
    assert np.array_equal(right.rgba, default.rgba)
    r = run_rgbaz("info", "--header-only", f"{src}:right")
    assert r.returncode == 0 and ":right: 1 part" in r.stdout
    assert "left.{" not in r.stdout and "forward.left" not in r.stdout


def test_tga_is_not_exr_bytes(tmp_path):
    """The issue's first symptom: -o x.tga wrote EXR bytes under a .tga name."""
    out = tmp_path / "x.tga"
    r = run_rgbaz("over", LAYER0, LAYER1, "-o", out)
    assert r.returncode == 0, r.stderr
    data = out.read_bytes()
    assert data[:4] != EXR_MAGIC
    width, height, depth = struct.unpack_from("<HHB", data, 12)
    assert (width, height, depth) == (128, 128, 32)  # Targa header: 32 bits = RGBA
