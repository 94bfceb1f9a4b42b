"""Multi-part multi-view files (a part per view, each with a ``view`` attribute): every view composited
with its own alpha and Z and written in the first input's layout (rgbaz.io.views, docs/channels.md)."""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

from conftest import cli, exr_images
from rgbaz.core.channels import ChannelRules
from rgbaz.core.errors import UsageError
from rgbaz.core.model import Layer, Window, pad_array, union_window
from rgbaz.io.exr import read_layer, write_layer
from rgbaz.ops import composite as C

OpenEXR = pytest.importorskip("OpenEXR")
oiio = pytest.importorskip("OpenImageIO")

RULES = ChannelRules()
OPS = ["over", "zmin", "comp"]


def _view_pixels(seed: int, window: Window):
    """Random premultiplied half RGBA (some pixels empty) and float Z over ``window``."""
    rng = np.random.default_rng(seed)
    h, w = window.shape
    a = rng.uniform(0, 1, (h, w, 1)) * (rng.uniform(0, 1, (h, w, 1)) > 0.2)
    rgba = np.concatenate([rng.uniform(0, 1, (h, w, 3)) * a, a], axis=2).astype(np.float16)
    z = rng.uniform(1, 10, (h, w)).astype(np.float32)
    return rgba, z


def _box(w: Window):
    return (np.array([w.x0, w.y0], np.int32), np.array([w.x1, w.y1], np.int32))


DISPLAY = Window(0, 0, 11, 7)


def write_multipart(path, views, seed: int, *, windows=None, mask=True, view_attr=True, shared=False):
    """A multi-part file with a part ``rgba_V`` (R G B A Z) and a part ``mask_V`` (``mask.m``, a
    colour AOV) per view, in the order of ``views`` (the first is the default), each part with its own
    ``owner``, and with ``shared`` a last part ``disparity`` of no view (``disparity.x``, data);
    returns {view: (rgba, z, mask, window)}."""
    parts, content = [], {}
    for k, v in enumerate(views):
        win = (windows or {}).get(v, DISPLAY)
        rgba, z = _view_pixels(seed * 10 + k, win)
        m = (rgba[..., 3] * np.float16(0.5)).astype(np.float16)
        content[v] = (rgba, z, m, win)
        head = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                "dataWindow": _box(win), "displayWindow": _box(DISPLAY), "owner": f"owner {v}"}
        if view_attr:
            head["view"] = v
        chans = {c: np.ascontiguousarray(rgba[..., i]) for i, c in enumerate("RGBA")}
        chans["Z"] = z
        parts.append(OpenEXR.Part(head, chans, f"rgba_{v}"))
        if mask:
            parts.append(OpenEXR.Part(dict(head), {"mask.m": m}, f"mask_{v}"))
    if shared:
        head = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                "dataWindow": _box(DISPLAY), "displayWindow": _box(DISPLAY)}
        disparity = np.random.default_rng(seed).uniform(-3, 3, DISPLAY.shape).astype(np.float16)
        parts.append(OpenEXR.Part(head, {"disparity.x": disparity}, "disparity"))
    OpenEXR.File(parts).write(str(path))
    return content


def write_singlepart(path, content, views):
    """The same views in one part: the default view unprefixed, the others under ``V.``."""
    rgba, z, m, own = content[views[0]]
    win = union_window([content[v][3] for v in views])
    rgba, z, m = pad_array(rgba, own, win, 0), pad_array(z, own, win, np.inf), pad_array(m, own, win, 0)
    layer = Layer(rgba=rgba, z=z, data_window=win, display_window=DISPLAY,
                  channel_types={**dict.fromkeys("RGBA", "half"), "Z": "float"},
                  attributes={"multiView": tuple(views)})
    layer.extra[f"mask.{views[0]}.m"] = m.astype(np.float32)
    layer.channel_types[f"mask.{views[0]}.m"] = "half"
    for v in views[1:]:
        rgba_v, z_v, m_v, win_v = content[v]
        for i, c in enumerate("RGBA"):
            layer.extra[f"{v}.{c}"] = pad_array(rgba_v[..., i].astype(np.float32), win_v, win, 0)
            layer.channel_types[f"{v}.{c}"] = "half"
        layer.extra[f"{v}.Z"] = pad_array(z_v, win_v, win, np.inf)
        layer.extra[f"mask.{v}.m"] = pad_array(m_v.astype(np.float32), win_v, win, 0)
        layer.channel_types[f"mask.{v}.m"] = "half"
    layer.kinds = {n: "data" if n.endswith("Z") else "colour" for n in layer.extra}  # written in their types
    write_layer(layer, str(path))


def _parts(path) -> list[tuple[str, str | None, list[str]]]:
    """(name, view, channels) of every part, as OpenImageIO reads them (subimages)."""
    inp = oiio.ImageInput.open(str(path))
    out, n = [], 0
    while inp.seek_subimage(n, 0):
        s = inp.spec()
        out.append((s.getattribute("name"), s.getattribute("view"), list(s.channelnames)))
        n += 1
    inp.close()
    return out


def _view_layer(content, view) -> Layer:
    """One view of a file :func:`write_multipart` wrote, as a layer of its own (the mask as ``mask.m``)."""
    rgba, z, m, win = content[view]
    return Layer(rgba=rgba, z=z, data_window=win, display_window=DISPLAY,
                 channel_types={**dict.fromkeys("RGBA", "half"), "Z": "float", "mask.m": "half"},
                 extra={"mask.m": m.astype(np.float32)}, kinds={"mask.m": "colour"})


def _check_view(path, view, ref: Layer):
    """View ``view`` of the output ``path`` (read whole: the beauty of the default view, ``V.*`` of the
    others, the mask ``mask.V.m``) equals ``ref``, the op of that view of every input alone."""
    got = read_layer(str(path), channels=RULES)
    views = got.attributes["multiView"]
    if view == views[0]:
        rgba, z = got.rgba.astype(np.float32), got.z
    else:
        rgba = np.stack([got.extra[f"{view}.{c}"] for c in "RGBA"], axis=-1)
        z = got.extra[f"{view}.Z"]
    win = ref.data_window
    np.testing.assert_array_equal(pad_array(rgba, got.data_window, win, 0), ref.rgba.astype(np.float32))
    ne = ref.rgba[..., 3] != 0  # where the view has a pixel (an empty one's Z is +inf or absent)
    np.testing.assert_array_equal(pad_array(z, got.data_window, win, np.inf)[ne], ref.z[ne])
    # the colour AOV composites with its view's alpha (as RGB: half sums rounded once)
    np.testing.assert_allclose(pad_array(got.extra[f"mask.{view}.m"], got.data_window, win, 0),
                               ref.extra["mask.m"], rtol=2e-3, atol=1e-3)


# --------------------------------------------------------------------------- reading

def test_a_multipart_file_reads_as_its_singlepart_twin(tmp_path):
    windows = {"right": Window(0, 0, 9, 7), "left": Window(2, 1, 11, 7)}
    content = write_multipart(tmp_path / "mp.exr", ("right", "left"), 1, windows=windows)
    write_singlepart(tmp_path / "sp.exr", content, ("right", "left"))
    mp, sp = read_layer(str(tmp_path / "mp.exr"), channels=RULES), read_layer(str(tmp_path / "sp.exr"), channels=RULES)
    assert mp.data_window == Window(0, 0, 11, 7)  # the union of the parts' windows
    assert mp.attributes["multiView"] == ("right", "left")
    assert sorted(mp.extra) == sorted(sp.extra) == sorted(
        ["left.R", "left.G", "left.B", "left.A", "left.Z", "mask.left.m", "mask.right.m"])
    np.testing.assert_array_equal(mp.rgba, pad_array(sp.rgba, sp.data_window, mp.data_window, 0))
    for n in sp.extra:
        fill = np.inf if n.endswith("Z") else 0
        np.testing.assert_array_equal(mp.extra[n], pad_array(sp.extra[n], sp.data_window, mp.data_window, fill), n)
        assert mp.kinds[n] == ("data" if n == "left.Z" else "colour"), n
    assert mp.channel_types["left.R"] == "half" and mp.channel_types["left.Z"] == "float"


def test_parts_without_views_are_read_one_at_a_time_as_before(tmp_path):
    path = tmp_path / "aovs.exr"
    write_multipart(path, ("diffuse", "specular"), 2, view_attr=False)  # AOV parts, no view attribute
    layer = read_layer(str(path), channels=RULES)
    first = read_layer(f"{path}:rgba_diffuse", channels=RULES)
    np.testing.assert_array_equal(layer.rgba, first.rgba)
    assert "multiView" not in layer.attributes and not layer.extra  # the first part only, as before


def test_channels_none_reads_the_default_view_beauty(tmp_path):
    path = tmp_path / "mp.exr"
    write_multipart(path, ("right", "left"), 3)
    layer = read_layer(str(path), channels=ChannelRules.parse("none"))
    assert not layer.extra and "rgbaz:parts" not in layer.attributes


# --------------------------------------------------------------------------- compositing and writing

@pytest.mark.parametrize("op", OPS)
def test_each_view_composites_with_its_own_alpha_and_z(tmp_path, capsys, op):
    windows = {"right": Window(0, 0, 9, 7), "left": Window(2, 0, 11, 6)}
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    ca = write_multipart(a, ("right", "left"), 4, windows=windows, shared=True)
    cb = write_multipart(b, ("right", "left"), 5, shared=True)
    out = tmp_path / "out.exr"
    code, _, err = cli(capsys, op, a, b, "-o", out)
    assert code == 0, err
    # the first input's layout: its parts, names, views and order, each part its own channels
    assert _parts(out) == _parts(a)
    for view in ("right", "left"):
        _check_view(out, view, getattr(C, op)([_view_layer(ca, view), _view_layer(cb, view)]))
    # each part carries its own part's attributes (per the metadata rules: Software, command line)
    inp = oiio.ImageInput.open(str(out))
    owners = []
    n = 0
    while inp.seek_subimage(n, 0):
        s = inp.spec()
        owners.append(s.getattribute("Copyright"))  # OpenImageIO's name for the owner attribute
        assert s.getattribute("Software").startswith("rgbaz") and s.getattribute("rgbaz:parts") is None
        n += 1
    inp.close()
    assert owners == ["owner right", "owner right", "owner left", "owner left", None]
    # the shared part's data channel: the front-most contributing input's (over: a, where a has alpha)
    got = read_layer(str(out), channels=RULES)
    assert got.kinds["disparity.x"] == "data"
    if op == "over":
        da, db = (read_layer(str(f), channels=RULES).extra["disparity.x"] for f in (a, b))
        front = pad_array(ca["right"][0][..., 3], ca["right"][3], DISPLAY, 0) != 0
        np.testing.assert_array_equal(got.extra["disparity.x"][front], da[front])
        np.testing.assert_array_equal(got.extra["disparity.x"][~front & (cb["right"][0][..., 3] != 0)],
                                      db[~front & (cb["right"][0][..., 3] != 0)])


def test_metadata_from_keeps_each_part_its_view(tmp_path, capsys):
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    write_multipart(a, ("right", "left"), 12, shared=True)
    write_multipart(b, ("left", "right"), 13)
    out = tmp_path / "out.exr"
    code, _, err = cli(capsys, "over", a, b, "--metadata-from", "1", "-o", out)
    assert code == 0, err
    assert [(n, v) for n, v, _ in _parts(out)] == [(n, v) for n, v, _ in _parts(a)]  # the shared part: no view
    owner = oiio.ImageBuf(str(out), 0, 0).spec().getattribute("Copyright")
    assert owner == "owner left"  # input 1's header (its first part's)


@pytest.mark.parametrize("op", OPS)
def test_mixed_layouts_composite_by_view_name(tmp_path, capsys, op):
    # a single-part file whose default view is right, a multi-part one whose default (first part) is left
    sp, mp = tmp_path / "sp.exr", tmp_path / "mp.exr"
    csp = write_multipart(tmp_path / "src.exr", ("right", "left"), 6)
    write_singlepart(sp, csp, ("right", "left"))
    cmp_ = write_multipart(mp, ("left", "right"), 7)
    for first, second, layout in ((sp, mp, "single"), (mp, sp, "multi")):
        out = tmp_path / f"out_{layout}.exr"
        code, _, err = cli(capsys, op, first, second, "-o", out)
        assert code == 0, err
        if layout == "single":  # the first input's layout: one part, its views in its order
            assert len(_parts(out)) == 1
            assert read_layer(str(out), channels=RULES).attributes["multiView"] == ("right", "left")
        else:
            assert _parts(out) == _parts(mp)
        for view in ("right", "left"):
            pair = [_view_layer(csp, view), _view_layer(cmp_, view)]
            _check_view(out, view, getattr(C, op)(pair if layout == "single" else pair[::-1]))


def test_no_clobber_and_the_atomic_writer_hold_for_multipart_outputs(tmp_path, capsys):
    a = tmp_path / "a.exr"
    write_multipart(a, ("right", "left"), 8)
    layer = C.over([read_layer(str(a), channels=RULES)])
    out = tmp_path / "out.exr"
    out.write_bytes(b"keep")
    with pytest.raises(UsageError, match="exists"):
        write_layer(layer, str(out), no_clobber=True)
    assert out.read_bytes() == b"keep"
    write_layer(layer, str(out))
    assert [p[0] for p in _parts(out)] == [p[0] for p in _parts(a)]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.exr", "out.exr"]  # no temporary left


@pytest.mark.parametrize("compression", ["zip", "piz"])
def test_tiles_and_compressions_of_multipart_outputs(tmp_path, compression):
    a = tmp_path / "a.exr"
    write_multipart(a, ("right", "left"), 9)
    layer = read_layer(str(a), channels=RULES)
    out = tmp_path / "out.exr"
    write_layer(layer, str(out), compression=compression, tile=(4, 4))
    again = read_layer(str(out), channels=RULES)
    np.testing.assert_array_equal(again.rgba, layer.rgba)
    for n in layer.extra:
        np.testing.assert_array_equal(again.extra[n], layer.extra[n], n)


def test_info_lists_the_views_of_a_multipart_file(tmp_path):
    from rgbaz.apps.info import describe, format_text

    a = tmp_path / "a.exr"
    write_multipart(a, ("right", "left"), 10)
    desc = describe(str(a), stats=False)
    assert desc["views"] == ["right", "left"] and desc["views_combined"]
    text = format_text(desc)
    assert "views: right (default), left; every view composited with its own alpha and Z" in text
    assert "no Z in this part" not in text  # each view's Z is in its rgba part
    aovs = tmp_path / "aovs.exr"
    write_multipart(aovs, ("diffuse", "specular"), 11, view_attr=False)
    assert "views" not in describe(str(aovs), stats=False)


# --------------------------------------------------------------------------- the Beachball files

def _subimage(path, name):
    n = oiio.ImageBuf(str(path)).nsubimages
    for i in range(n):
        b = oiio.ImageBuf(str(path), i, 0)
        if b.spec().getattribute("name") == name:
            return b
    raise AssertionError(f"no part {name}")


@pytest.mark.slow
def test_beachball_multipart_over_agrees_with_singlepart_and_oiiotool(tmp_path, capsys, oiiotool):
    beach = exr_images("Beachball")
    mp, sp1, sp2 = (str(beach / f) for f in ("multipart.0001.exr", "singlepart.0001.exr", "singlepart.0002.exr"))
    ours, twin = tmp_path / "mp_over.exr", tmp_path / "sp_over.exr"
    for args, out in (((mp, sp2), ours), ((sp1, sp2), twin)):
        code, _, err = cli(capsys, "over", *args, "-o", out)
        assert code == 0, err
    # every part of the first input, in its order and views
    assert [(n, v) for n, v, _ in _parts(ours)] == [(n, v) for n, v, _ in _parts(mp)]
    # channel by channel the single-part composite of the same frames
    a, b = read_layer(str(ours), channels=RULES), read_layer(str(twin), channels=RULES)
    assert a.data_window == b.data_window and sorted(a.extra) == sorted(b.extra)
    np.testing.assert_array_equal(a.rgba, b.rgba)
    np.testing.assert_array_equal(a.z, b.z)
    for n in b.extra:
        np.testing.assert_array_equal(a.extra[n], b.extra[n], n)
    # against oiiotool, part by part: each view's beauty and its mask, with that view's alpha
    cases = {
        "rgba_right": [mp, "--subimage", "rgba_right", sp2, "--ch", "R,G,B,A"],
        "rgba_left": [mp, "--subimage", "rgba_left", sp2, "--ch", "R=left.R,G=left.G,B=left.B,A=left.A"],
        "whitebarmask_left": [mp, "--subimage", "whitebarmask_left", mp, "--subimage", "rgba_left", "--ch", "A",
                              "--chappend", sp2, "--ch", "whitebarmask.mask=whitebarmask.left.mask,A=left.A"],
    }
    for part, args in cases.items():
        theirs = tmp_path / f"{part}.exr"
        subprocess.run([oiiotool, *args, "--over", "-o", str(theirs)], check=True)
        ref = oiio.ImageBuf(str(theirs))
        got = _subimage(ours, part)
        for c in got.spec().channelnames:
            x = got.get_pixels(oiio.FLOAT, ref.roi)[..., got.spec().channelnames.index(c)]
            y = ref.get_pixels(oiio.FLOAT, ref.roi)[..., ref.spec().channelnames.index(c)]
            np.testing.assert_array_equal(x, y, err_msg=f"{part} {c}")
