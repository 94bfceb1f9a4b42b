"""Deep output in every layout rgbaz reads: tiled deep parts, multi-part files of flat and deep
parts (views), and ``info``'s deep statistics through rgbaz's own reader.

Every file written here is read back three ways: by rgbaz (both engines), by the OpenEXR
bindings (the reference library; only files without a ``deepImageState`` attribute, which the
3.5 bindings refuse) and by ``oiiotool --info -v`` / ``--stats``.
"""
from __future__ import annotations

import random
import re
import subprocess

import numpy as np
import OpenEXR
import pytest

from conftest import mutated_copies
from rgbaz.core.errors import InputError, UsageError
from rgbaz.apps.info import describe
from rgbaz.io import (check_file, read, read_deep, read_deep_counts, read_layer, view_spec, write_deep,
                      write_layer, write_parts)
from rgbaz.io import deep as deep_io
from rgbaz.io import exrheader as eh
from rgbaz.core.model import DeepLayer, Layer, Window


def _random_deep(h=23, w=38, *, seed=5, window=None, zback=True, extra=True, half=True) -> DeepLayer:
    """Random samples (0-4 per pixel, some empty rows), not tidy: readable by the bindings."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, 5, (h, w))
    counts[h // 3] = 0  # an empty line
    offsets = np.concatenate(([0], np.cumsum(counts.ravel())))
    n = int(offsets[-1])
    dt = np.float16 if half else np.float32
    rgba = rng.random((n, 4)).astype(dt).astype(np.float32)
    z = (rng.random(n) * 100).astype(np.float32)
    zb = z + rng.random(n).astype(np.float32) if zback else z.copy()
    win = window or Window(3, -2, 3 + w - 1, -2 + h - 1)
    types = {c: "half" if half else "float" for c in "RGBA"}
    ext = {"id": rng.integers(0, 500, n).astype(np.float32)} if extra else {}
    return DeepLayer(offsets=offsets, rgba=rgba, z=z, zback=zb, data_window=win,
                     display_window=Window(0, 0, 63, 31), has_zback=zback, extra=ext, channel_types=types)


def _flat(h=23, w=38, seed=9) -> Layer:
    rng = np.random.default_rng(seed)
    rgba = rng.random((h, w, 4)).astype(np.float16)
    z = (rng.random((h, w)) * 50).astype(np.float32)
    return Layer(rgba=rgba, z=z, data_window=Window(3, -2, 3 + w - 1, -2 + h - 1),
                 display_window=Window(0, 0, 63, 31), channel_types={c: "half" for c in "RGBA"})


def bindings_samples(path, part=0):
    """Per-pixel counts and every channel's samples concatenated, as the OpenEXR library reads them."""
    p = OpenEXR.File(str(path), separate_channels=True).parts[part]
    counts, values = None, {}
    for name, ch in p.channels.items():
        px = ch.pixels
        c = np.fromiter((0 if s is None else len(s) for s in px.flat), np.int64, px.size)
        assert counts is None or np.array_equal(c, counts)
        counts = c
        got = [np.asarray(s) for s in px.flat if s is not None and len(s)]
        values[name] = np.concatenate(got) if got else np.zeros(0, np.float32)
    return counts, values, p


def assert_same_deep(a: DeepLayer, b: DeepLayer, colour_as_half: bool = False):
    """Bit-identical samples (``a``'s colour rounded to half first when ``colour_as_half``)."""
    assert a.data_window == b.data_window and a.display_window == b.display_window
    assert np.array_equal(a.offsets, b.offsets)
    colour = a.rgba.astype(np.float16).astype(np.float32) if colour_as_half else a.rgba
    for x, y in ((colour, b.rgba), (a.z, b.z), (a.zback, b.zback)):
        assert np.array_equal(np.asarray(x, np.float32).view(np.uint32), np.asarray(y, np.float32).view(np.uint32))


def assert_bindings_agree(path, layer: DeepLayer, part=0):
    counts, values, _ = bindings_samples(path, part)
    assert np.array_equal(counts, np.diff(layer.offsets))
    for k, c in enumerate("RGBA"):
        assert np.array_equal(values[c].astype(np.float32), layer.rgba[:, k]), c
    assert np.array_equal(values["Z"], layer.z)
    if layer.has_zback:
        assert np.array_equal(values["ZBack"], layer.zback)
    for name, arr in layer.extra.items():
        assert np.array_equal(values[name], arr), name


def _oiiotool(oiiotool, *args) -> str:
    out = subprocess.run([oiiotool, *map(str, args)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "error" not in out.stderr.lower(), out.stderr
    return out.stdout


# --------------------------------------------------------------------------- tiled deep output

@pytest.mark.parametrize("comp", ["zips", "rle", "none"])
@pytest.mark.parametrize("tile", [(16, 8), (5, 7), (64, 64), (1, 1)])
def test_tiled_deep_round_trip(tmp_path, comp, tile):
    src = _random_deep()
    out = tmp_path / f"tiled_{comp}_{tile[0]}x{tile[1]}.exr"
    write_deep(src, str(out), comp, tile=tile)
    part = eh.parse_file(str(out)).parts[0]
    assert part.storage == "deeptile" and part.tile_size == tile and part.level_mode == "one"
    assert part.compression == comp
    assert not eh.parse_file(str(out)).flags & eh.FLAG_TILED  # the single-part tiled bit is for flat tiles
    back = read_deep(str(out), extra=("id",))
    assert_same_deep(src, back)
    assert np.array_equal(back.extra["id"], src.extra["id"])
    assert_same_deep(src, read_deep(str(out), engine="numpy", extra=("id",)))
    assert np.array_equal(read_deep_counts(str(out)).ravel(), np.diff(src.offsets))
    assert_bindings_agree(out, src)
    assert len(check_file(str(out))) == 1


def test_tiled_deep_with_empty_window_and_state(tmp_path):
    empty = DeepLayer(offsets=np.zeros(1, np.int64), rgba=np.zeros((0, 4), np.float32),
                      z=np.zeros(0, np.float32), zback=np.zeros(0, np.float32),
                      data_window=Window(0, 0, -1, -1), display_window=Window(0, 0, 9, 9))
    write_deep(empty, str(tmp_path / "e.exr"), tile=(4, 4))
    back = read_deep(str(tmp_path / "e.exr"))
    assert back.total_samples == 0 and back.display_window == Window(0, 0, 9, 9)
    from rgbaz.ops.deep import merge

    tidy = merge([_random_deep(6, 7)])
    write_deep(tidy, str(tmp_path / "t.exr"), tile=(4, 4))
    part = eh.parse_file(str(tmp_path / "t.exr")).parts[0]
    assert part.deep_image_state == "tidy" and part.storage == "deeptile"
    back = read_deep(str(tmp_path / "t.exr"))
    assert back.tidy
    assert_same_deep(tidy, back)


@pytest.mark.parametrize("tile", [None, (0, 4), (4, -1), ("a", 2)])
def test_bad_tile_sizes_are_usage_errors(tmp_path, tile):
    if tile is None:
        write_deep(_random_deep(3, 3), str(tmp_path / "ok.exr"), tile=None)
        assert eh.parse_file(str(tmp_path / "ok.exr")).parts[0].storage == "deepscanline"
        return
    with pytest.raises(UsageError, match="tile size"):
        write_deep(_random_deep(3, 3), str(tmp_path / "bad.exr"), tile=tile)
    assert not (tmp_path / "bad.exr").exists()


def test_tiled_deep_read_by_oiiotool(tmp_path, oiiotool):
    src = _random_deep(zback=False, extra=False)
    out = tmp_path / "tiled.exr"
    write_deep(src, str(out), tile=(16, 8))
    info = _oiiotool(oiiotool, "--info", "-v", out)
    assert "deep" in info and "tile size: 16 x 8" in info
    assert re.search(r"\b38 x +23, 5 channel, deep", info) and "pixel data origin: x=3, y=-2" in info
    stats = _oiiotool(oiiotool, "--stats", out)
    counts = np.diff(src.offsets)
    assert f"Total deep samples in all pixels: {counts.sum()}" in stats
    assert f"Max deep samples in any pixel : {counts.max()}" in stats
    assert f"Pixels with no deep samples: {(counts == 0).sum()}" in stats
    fin = re.search(r"Stats FiniteCount: ([\d ]+)", stats).group(1).split()
    assert fin == [str(counts.sum())] * 5
    # oiiotool's channel order: R G B A Z; its minimum over the samples is ours
    mins = [float(v) for v in re.search(r"Stats Min: ([-\d. ]+)", stats).group(1).split()]
    assert mins[4] == pytest.approx(float(src.z.min()), abs=1e-6)  # printed with 6 decimals
    assert mins[3] == pytest.approx(float(src.rgba[:, 3].min()), abs=1e-6)


# --------------------------------------------------------------------------- multi-part output

def test_multipart_flat_and_deep_parts(tmp_path):
    deep_a, deep_b, flat = _random_deep(seed=1), _random_deep(seed=2, zback=False), _flat()
    out = tmp_path / "multi.exr"
    write_parts([deep_a, flat, deep_b], str(out), names=["deep.left", "flat.left", "deep.right"],
                views=["left", "left", "right"])
    f = eh.parse_file(str(out))
    assert f.multipart and f.flags & eh.FLAG_NON_IMAGE
    assert [(p.name, p.attributes.get("view"), p.storage) for p in f.parts] == [
        ("deep.left", "left", "deepscanline"), ("flat.left", "left", "scanlineimage"),
        ("deep.right", "right", "deepscanline")]
    assert len(check_file(str(out))) == 3
    # rgbaz: by part name and by view
    assert_same_deep(deep_a, read_deep(f"{out}:deep.left"))
    assert_same_deep(deep_b, read_deep(f"{out}:right"))
    assert isinstance(read(f"{out}:right"), DeepLayer)
    back = read_layer(f"{out}:flat.left")
    assert np.array_equal(back.rgba, flat.rgba) and np.array_equal(back.z, flat.z)
    # the OpenEXR library reads every part, the same samples and pixels
    assert_bindings_agree(out, deep_a, 0)
    assert_bindings_agree(out, deep_b, 2)
    fp = OpenEXR.File(str(out), separate_channels=True).parts[1]
    assert fp.header["view"] == "left"
    assert np.array_equal(fp.channels["R"].pixels, flat.rgba[..., 0])
    assert np.array_equal(fp.channels["Z"].pixels, flat.z)


@pytest.mark.parametrize("tile", [None, (8, 8)])
def test_multipart_read_by_oiiotool(tmp_path, oiiotool, tile):
    deep, flat = _random_deep(extra=False), _flat()
    out = tmp_path / "multi.exr"
    write_parts([deep, flat], str(out), names=["deep", "flat"], views=["left", "left"], tile=tile,
                compression="piz")
    info = _oiiotool(oiiotool, "--info", "-v", "-a", out)
    assert "2 subimages" in info
    assert 'name: "deep"' in info and 'name: "flat"' in info and info.count('view: "left"') == 2
    assert 'compression: "zips"' in info and 'compression: "piz"' in info
    if tile:
        assert info.count("tile size: 8 x 8") == 2
    stats = _oiiotool(oiiotool, "--stats", "-a", out)
    assert f"Total deep samples in all pixels: {deep.total_samples}" in stats
    if tile:
        assert [p.storage for p in eh.parse_file(str(out)).parts] == ["deeptile", "tiledimage"]
        assert_bindings_agree(out, deep, 0)


def test_write_parts_rejects_parts_that_cannot_share_a_file(tmp_path):
    a = _random_deep()
    b = _random_deep()
    b.display_window = Window(0, 0, 99, 99)
    with pytest.raises(UsageError, match="same displayWindow"):
        write_parts([a, b], str(tmp_path / "x.exr"), names=["a", "b"])
    with pytest.raises(UsageError, match="unique"):
        write_parts([a, a], str(tmp_path / "x.exr"), names=["a", "a"])
    with pytest.raises(UsageError, match="not valid for deep"):
        write_parts([a], str(tmp_path / "x.exr"), deep_compression="piz")
    assert not list(tmp_path.iterdir())


def test_one_part_is_a_single_part_file_with_name_and_view(tmp_path):
    write_parts([_random_deep()], str(tmp_path / "one.exr"), names=["deep.left"], views=["left"])
    f = eh.parse_file(str(tmp_path / "one.exr"))
    assert not f.multipart and f.parts[0].name == "deep.left" and f.parts[0].attributes["view"] == "left"
    write_parts([_flat()], str(tmp_path / "flat.exr"), names=["beauty"], tile=(16, 16))
    f = eh.parse_file(str(tmp_path / "flat.exr"))
    assert f.flags & eh.FLAG_TILED and f.parts[0].storage == "tiledimage"
    assert np.array_equal(read_layer(str(tmp_path / "flat.exr")).rgba, _flat().rgba)


def test_write_layer_tiled(tmp_path):
    flat = _flat()
    write_layer(flat, str(tmp_path / "t.exr"), tile=(7, 5))
    part = eh.parse_file(str(tmp_path / "t.exr")).parts[0]
    assert part.storage == "tiledimage" and part.tile_size == (7, 5)
    back = read_layer(str(tmp_path / "t.exr"))
    assert np.array_equal(back.rgba, flat.rgba) and np.array_equal(back.z, flat.z)


# --------------------------------------------------------------------------- views of the inputs

def test_view_spec(tmp_path):
    (tmp_path / "left").mkdir()
    single = tmp_path / "left" / "b.exr"
    d = _random_deep(4, 4)
    d.attributes = {"view": "left"}
    write_deep(d, str(single))
    plain = tmp_path / "plain.exr"
    write_deep(_random_deep(4, 4), str(plain))
    stereo = tmp_path / "stereo.exr"
    write_parts([_random_deep(4, 4), _random_deep(4, 4)], str(stereo), names=["a", "b"],
                views=["left", "right"])
    assert view_spec(str(tmp_path / "%V" / "b.exr"), "left") == str(single)
    assert view_spec(str(single), "left") == str(single)  # its one part is that view
    assert view_spec(str(plain), "right") == str(plain)  # says nothing of views: shared
    assert view_spec(str(stereo), "right") == f"{stereo}:right"
    assert view_spec(f"{stereo}:a", "right") == f"{stereo}:a"
    with pytest.raises(InputError, match="no view 'right'"):
        view_spec(str(single), "right")


# --------------------------------------------------------------------------- the merge command

def test_merge_command_tiles_views_and_flat_parts(tmp_path, rgbaz, oiiotool):
    from rgbaz.ops.deep import flatten, merge_files

    for view, seed in (("left", 11), ("right", 12)):
        (tmp_path / view).mkdir()
        write_deep(_random_deep(seed=seed, extra=False), str(tmp_path / view / "fg.exr"))
    bg = tmp_path / "bg.exr"  # one file for both views
    write_deep(_random_deep(seed=13, zback=False, extra=False), str(bg))
    out = tmp_path / "stereo.exr"
    proc = rgbaz("merge", "--views", "left,right", tmp_path / "%V" / "fg.exr", bg, "--with-flat",
                 "--tile", "16,16", "-o", out)
    assert proc.returncode == 0, proc.stderr
    f = eh.parse_file(str(out))
    assert [(p.name, p.attributes.get("view"), p.storage, p.tile_size) for p in f.parts] == [
        ("deep.left", "left", "deeptile", (16, 16)), ("flat.left", "left", "tiledimage", (16, 16)),
        ("deep.right", "right", "deeptile", (16, 16)), ("flat.right", "right", "tiledimage", (16, 16))]
    for view in ("left", "right"):
        want = merge_files([str(tmp_path / view / "fg.exr"), str(bg)])
        got = read_deep(f"{out}:{view}")
        assert got.tidy
        assert_same_deep(want, got, colour_as_half=True)  # the inputs' colour is half, so is the output's
        flat = read_layer(f"{out}:flat.{view}")
        ref = flatten(want)
        assert np.array_equal(flat.rgba, ref.rgba.astype(flat.rgba.dtype))
        assert np.array_equal(flat.z, ref.z)
    stats = _oiiotool(oiiotool, "--stats", "-a", out)
    assert stats.count("Total deep samples in all pixels") == 2
    # a plain merge with tiles: one deep part
    proc = rgbaz("merge", bg, "--tile", "8", "-o", tmp_path / "one.exr")
    assert proc.returncode == 0, proc.stderr
    assert eh.parse_file(str(tmp_path / "one.exr")).parts[0].tile_size == (8, 8)
    bad = rgbaz("merge", bg, "--tile", "0,4", "-o", tmp_path / "bad.exr")
    assert bad.returncode == 2 and "tile size" in bad.stderr


def test_merge_views_of_a_file_that_has_other_views(tmp_path, rgbaz):
    d = _random_deep(4, 4, extra=False)
    d.attributes = {"view": "left"}
    write_deep(d, str(tmp_path / "left.exr"))
    proc = rgbaz("merge", "--views", "left,right", tmp_path / "left.exr", "-o", tmp_path / "m.exr")
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"rgbaz: error: {tmp_path / 'left.exr'}: has no view 'right' (has: left)"
    assert not (tmp_path / "m.exr").exists()


# --------------------------------------------------------------------------- info's deep statistics

def _expected_stats(values: np.ndarray) -> dict:
    v = values.astype(np.float64) if values.dtype.kind == "f" else values
    fin = v[np.isfinite(v)] if v.dtype.kind == "f" else v
    return {"count": v.size, "finite": fin.size, "nan": int(np.isnan(v).sum()) if v.dtype.kind == "f" else 0,
            "posinf": int((v == np.inf).sum()), "neginf": int((v == -np.inf).sum()), "zero": int((v == 0).sum()),
            "min": fin.min().item() if fin.size else None, "max": fin.max().item() if fin.size else None}


def test_info_deep_stats_from_rgbaz_reader(tmp_path, monkeypatch):
    """Tiled and multi-part deep parts, a uint channel and NaN/inf values, against the bindings;
    OpenImageIO's per-sample reader is never used for them."""
    import rgbaz.apps.info as info

    def refuse(*a, **k):
        raise AssertionError("OpenImageIO's per-sample deep reader was used")

    monkeypatch.setattr(info, "_deep_stats_oiio", refuse)
    rng = np.random.default_rng(4)
    h, w = 9, 13
    chans = {c: np.empty((h, w), object) for c in ("R", "G", "B", "A", "Z", "id")}
    for y in range(h):
        for x in range(w):
            n = int(rng.integers(0, 4))
            for c in chans:
                if not n:
                    chans[c][y, x] = None
                elif c == "id":
                    chans[c][y, x] = rng.integers(0, 9, n).astype(np.uint32)
                else:
                    v = rng.random(n)
                    v[rng.random(n) < 0.2] = np.nan
                    v[rng.random(n) < 0.1] = np.inf
                    chans[c][y, x] = v.astype(np.float16 if c in "RGBA" else np.float32)
    td = OpenEXR.TileDescription()
    td.xSize, td.ySize, td.mode = 4, 4, OpenEXR.ONE_LEVEL
    path = tmp_path / "tiles.exr"
    OpenEXR.File({"type": OpenEXR.deeptile, "compression": OpenEXR.RLE_COMPRESSION, "tiles": td}, chans
                 ).write(str(path))
    part = describe(str(path), all_channels=True)["parts"][0]
    counts, values, _ = bindings_samples(path)
    assert part["samples"]["total"] == counts.sum() and part["samples"]["empty_pixels"] == (counts == 0).sum()
    for name in ("A", "Z", "R", "id"):
        assert part["stats"][name] == _expected_stats(values[name]), name
    assert part["stats"]["id"]["max"] == int(values["id"].max())  # the values, not their bit patterns

    multi = tmp_path / "multi.exr"
    deep = _random_deep(extra=False)
    write_parts([_flat(), deep], str(multi), names=["flat", "deep"], tile=(8, 8))
    d = describe(str(multi))
    assert d["parts"][1]["samples"]["total"] == deep.total_samples
    assert d["parts"][1]["stats"]["Z"] == _expected_stats(deep.z)


def test_read_deep_values_batches_and_stored_blocks(tmp_path, monkeypatch):
    """Many small batches, and blocks stored as they are next to packed ones (random data does
    not compress), give the samples read_deep gives."""
    monkeypatch.setattr(deep_io, "_VALUES_BATCH", 700)
    src = _random_deep(31, 45, seed=3)
    for comp, tile in (("zips", None), ("rle", (7, 3)), ("none", (16, 16)), ("zips", (5, 5))):
        out = tmp_path / f"v_{comp}_{tile}.exr"
        write_deep(src, str(out), comp, tile=tile)
        counts, values = deep_io.read_deep_values(str(out), 0)
        assert np.array_equal(counts.ravel(), np.diff(src.offsets))
        names = [c.name for c in eh.parse_file(str(out)).parts[0].channels]
        assert sorted(values) == sorted(names)
        if tile is None:  # scan lines: pixel order
            assert np.array_equal(values["Z"], src.z)
            assert np.array_equal(values["A"].astype(np.float32), src.rgba[:, 3])
            assert np.array_equal(values["id"], src.extra["id"])
        else:  # tiles: chunk order, the same samples
            assert np.array_equal(np.sort(values["ZBack"]), np.sort(src.zback))
            assert np.array_equal(np.sort(values["G"].astype(np.float32)), np.sort(src.rgba[:, 1]))
    with pytest.raises(InputError, match="no channel"):
        deep_io.read_deep_values(str(out), 0, ["nope"])


def test_info_on_damaged_tiled_and_multipart_files(tmp_path):
    """Flipped bytes and truncations: a description or an InputError, nothing else."""
    src = _random_deep(12, 17, seed=8, extra=False)
    write_deep(src, str(tmp_path / "t.exr"), "zips", tile=(4, 4))
    write_parts([src, _flat(12, 17)], str(tmp_path / "m.exr"), names=["d", "f"])
    rnd = random.Random(5)
    for name in ("t.exr", "m.exr"):
        for k, buf in mutated_copies((tmp_path / name).read_bytes(), rnd, 40):
            p = tmp_path / f"bad_{k}_{name}"
            p.write_bytes(buf)
            try:
                d = describe(str(p))
            except InputError:
                continue
            assert all("samples" in q or not q["deep"] for q in d["parts"])
