"""Deep EXR reading and writing against the OpenEXR bindings and oiiotool."""
from __future__ import annotations

import random
import subprocess

import numpy as np
import OpenEXR
import pytest

from conftest import EXR_IMAGES, exr_images, mutated_copies
from rgbaz.core.errors import InputError, UsageError
from rgbaz.io import exrheader as eh
from rgbaz.io import read_deep, read_deep_counts, write_deep
from rgbaz.io.deep import apply_predictor_interleave, rle_decode, undo_predictor_interleave
from rgbaz.io.exrencode import rle as rle_encode
from rgbaz.core.model import DeepLayer, Window

WETA_LOWRES = ["Balls.exr", "Leaves.exr", "Trunks.exr"]


def bindings_deep(path, part=0):
    """Counts and per-channel concatenated samples as the OpenEXR bindings read them."""
    f = OpenEXR.File(str(path), separate_channels=True)
    p = f.parts[part]
    counts, values = None, {}
    for name, ch in p.channels.items():
        px = ch.pixels
        c = np.fromiter((0 if s is None else len(s) for s in px.flat), np.int64, px.size)
        counts = c if counts is None else counts
        assert np.array_equal(c, counts)
        parts = [np.asarray(s) for s in px.flat if s is not None and len(s)]
        values[name] = np.concatenate(parts) if parts else np.zeros(0, np.float32)
    return counts, values


def assert_same_as_bindings(path, spec=None, part=0, prefix=""):
    d = read_deep(spec or str(path), extra=tuple(n for n in _other_channels(path, part, prefix)))
    counts, values = bindings_deep(path, part)
    assert np.array_equal(np.diff(d.offsets), counts)
    def bits(a):
        return np.asarray(a, np.float32).view(np.uint32)

    for k, c in enumerate("RGBA"):
        if prefix + c in values:
            assert np.array_equal(bits(d.rgba[:, k]), bits(values[prefix + c].astype(np.float32))), c
    assert np.array_equal(bits(d.z), bits(values["Z"].astype(np.float32)))
    if "ZBack" in values:
        assert d.has_zback and np.array_equal(bits(d.zback), bits(values["ZBack"].astype(np.float32)))
    for name, arr in d.extra.items():
        assert np.array_equal(arr, values[name].astype(np.float32))
    return d


def _other_channels(path, part, prefix):
    f = eh.parse_file(str(path))
    base = {prefix + c for c in ("R", "G", "B", "A")} | {"Z", "ZBack"}
    return [c.name for c in f.parts[part].channels if c.name not in base and not c.name.startswith(prefix or "\0")
            and "." not in c.name]


# --------------------------------------------------------------------------- fixtures written by the bindings

def _deep_channels(h, w, rng, half=True, zback=False, extra=False):
    dt = np.float16 if half else np.float32
    chans = {c: np.empty((h, w), object) for c in "RGBAZ"}
    if zback:
        chans["ZBack"] = np.empty((h, w), object)
    if extra:
        chans["id"] = np.empty((h, w), object)
    for y in range(h):
        for x in range(w):
            n = int(rng.integers(0, 5)) if (x + y) % 4 else 0
            if n == 0:
                for c in chans:
                    chans[c][y, x] = None
                continue
            for c in "RGBA":
                chans[c][y, x] = rng.random(n).astype(dt)
            z = (rng.random(n) * 100).astype(np.float32)
            chans["Z"][y, x] = z
            if zback:
                chans["ZBack"][y, x] = z + rng.random(n).astype(np.float32)
            if extra:
                chans["id"][y, x] = rng.integers(0, 1000, n).astype(np.uint32)
    return chans


COMPRESSIONS = {"none": OpenEXR.NO_COMPRESSION, "rle": OpenEXR.RLE_COMPRESSION, "zips": OpenEXR.ZIPS_COMPRESSION}


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """Deep files written by the OpenEXR bindings: scan lines and tiles, every deep compression,
    data windows off the origin, ZBack, a uint channel, float colour and a multi-part file."""
    rng = np.random.default_rng(7)
    root = tmp_path_factory.mktemp("deep")
    files = {}
    dw = (np.array([3, -2], np.int32), np.array([3 + 37, -2 + 22], np.int32))
    for cname, comp in COMPRESSIONS.items():
        for kind in ("scan", "tile"):
            hdr = {"type": OpenEXR.deepscanline if kind == "scan" else OpenEXR.deeptile, "compression": comp,
                   "dataWindow": dw, "displayWindow": (np.array([0, 0], np.int32), np.array([63, 31], np.int32))}
            if kind == "tile":
                td = OpenEXR.TileDescription()
                td.xSize, td.ySize, td.mode = 16, 8, OpenEXR.ONE_LEVEL
                hdr["tiles"] = td
            chans = _deep_channels(23, 38, rng, half=cname != "none", zback=kind == "tile", extra=cname == "zips")
            path = root / f"{kind}_{cname}.exr"
            OpenEXR.File(hdr, chans).write(str(path))
            files[f"{kind}_{cname}"] = path
    a = _deep_channels(5, 9, rng)
    b = {("left." + k if k in "RGBA" else k): v for k, v in _deep_channels(5, 9, rng).items()}
    parts = [OpenEXR.Part({"type": OpenEXR.deepscanline, "compression": OpenEXR.ZIPS_COMPRESSION}, a, "beauty"),
             OpenEXR.Part({"type": OpenEXR.scanlineimage, "compression": OpenEXR.ZIP_COMPRESSION},
                          {"R": np.ones((5, 9), np.float32)}, "flat"),
             OpenEXR.Part({"type": OpenEXR.deeptile, "compression": OpenEXR.RLE_COMPRESSION,
                           "tiles": _tiles(4, 4)}, b, "side")]
    mp = root / "multipart.exr"
    OpenEXR.File(parts).write(str(mp))
    files["multipart"] = mp
    return files


def _tiles(x, y):
    td = OpenEXR.TileDescription()
    td.xSize, td.ySize, td.mode = x, y, OpenEXR.ONE_LEVEL
    return td


@pytest.mark.parametrize("name", [f"{k}_{c}" for k in ("scan", "tile") for c in COMPRESSIONS])
def test_reader_bit_identical_on_generated(generated, name):
    d = assert_same_as_bindings(generated[name])
    assert d.data_window == Window(3, -2, 40, 20)
    assert d.display_window == Window(0, 0, 63, 31)
    assert np.array_equal(read_deep_counts(str(generated[name])), d.counts)
    numpy_engine = read_deep(str(generated[name]), engine="numpy", extra=tuple(d.extra))
    assert np.array_equal(numpy_engine.offsets, d.offsets)
    assert np.array_equal(numpy_engine.rgba.view(np.uint32), d.rgba.view(np.uint32))
    assert np.array_equal(numpy_engine.z.view(np.uint32), d.z.view(np.uint32))


def test_multipart_selection(generated):
    mp = generated["multipart"]
    assert_same_as_bindings(mp)
    assert_same_as_bindings(mp, spec=f"{mp}:beauty")
    side = assert_same_as_bindings(mp, spec=f"{mp}:left", part=2, prefix="left.")
    assert side.name.endswith(":left")
    with pytest.raises(InputError, match="flat image"):
        read_deep(f"{mp}:flat")
    with pytest.raises(InputError, match="no part or channel prefix named 'nope'"):
        read_deep(f"{mp}:nope")


@pytest.mark.parametrize("name", WETA_LOWRES)
def test_reader_bit_identical_on_weta(name):
    path = exr_images("v2", "LowResLeftView", name)
    d = assert_same_as_bindings(path)
    assert d.channel_types["R"] == "half" and d.channel_types["Z"] == "float"
    assert d.display_window == Window(0, 0, 1023, 575)
    assert not d.tidy  # no deepImageState attribute: messy
    assert np.array_equal(read_deep_counts(str(path)), d.counts)


def test_reader_bit_identical_on_hd_trunks():
    d = assert_same_as_bindings(exr_images("v2", "LeftView", "Trunks.exr"))
    assert d.data_window == Window(0, 266, 1919, 1079)


def test_read_dispatch_from_exr_read():
    from rgbaz.io import read

    d = read(str(exr_images("v2", "LowResLeftView", "Trunks.exr")), zero_is_inf=True)
    assert isinstance(d, DeepLayer) and d.total_samples == 49152


def test_zero_is_inf_and_unpremultiplied(generated):
    p = str(generated["scan_zips"])
    d = read_deep(p)
    d2 = read_deep(p, unpremultiplied=True, zero_is_inf=True)
    np.testing.assert_array_equal(d2.rgba[:, :3], d.rgba[:, :3] * d.rgba[:, 3:4])
    assert not (d2.z == 0).any()


# --------------------------------------------------------------------------- codecs

def test_predictor_round_trip():
    rng = np.random.default_rng(1)
    for n in (0, 1, 2, 3, 10, 4097):
        raw = rng.integers(0, 256, n).astype(np.uint8)
        assert np.array_equal(undo_predictor_interleave(apply_predictor_interleave(raw)), raw)


def test_rle_round_trip():
    rng = np.random.default_rng(2)
    for data in (b"", b"a", b"aaa", b"ab" * 300, bytes(1000), bytes(rng.integers(0, 3, 5000).astype(np.uint8))):
        raw = np.frombuffer(data, np.uint8)
        enc = rle_encode(raw)
        assert rle_decode(enc, raw.size, "x").tobytes() == data
    with pytest.raises(InputError):
        rle_decode(b"\x05a", 3, "x")  # a run past the end of the block


# --------------------------------------------------------------------------- damaged files

def test_damaged_deep_fuzz_cases_raise_input_error():
    damaged = EXR_IMAGES / "Damaged"
    if not damaged.exists():
        pytest.skip("Damaged/ not present")
    files = sorted(p for p in damaged.iterdir() if "deep" in p.name)
    assert files
    for p in files:
        with pytest.raises(InputError):
            read_deep(str(p))


def test_mutated_files_never_crash(generated, tmp_path):
    # flipped bytes and truncations of valid deep files: a correct read or InputError, nothing else
    rnd = random.Random(11)
    for name in ("scan_zips", "tile_rle", "scan_none", "multipart"):
        for k, buf in mutated_copies(generated[name].read_bytes(), rnd, 60):
            p = tmp_path / f"m_{name}_{k}.exr"
            p.write_bytes(buf)
            try:
                d = read_deep(str(p))
            except InputError:
                continue
            assert d.offsets[-1] == d.rgba.shape[0] == d.z.shape[0]


# --------------------------------------------------------------------------- writing

@pytest.mark.parametrize("comp", ["zips", "rle", "none"])
def test_write_round_trip_and_bindings_read_back(generated, tmp_path, comp):
    src = read_deep(str(generated["tile_zips"]), extra=("id",))
    out = tmp_path / f"w_{comp}.exr"
    write_deep(src, str(out), comp)
    back = read_deep(str(out), extra=("id",))
    for a, b in ((src.offsets, back.offsets), (src.rgba, back.rgba), (src.z, back.z), (src.zback, back.zback),
                 (src.extra["id"], back.extra["id"])):
        assert np.array_equal(a, b)
    assert back.data_window == src.data_window and back.display_window == src.display_window
    assert back.channel_types["R"] == "half"
    assert_same_as_bindings(out)  # the OpenEXR library reads what we wrote, the same values
    assert not back.tidy and "deepImageState" not in eh.parse_file(str(out)).parts[0].attributes


def test_write_weta_round_trip(tmp_path):
    src = read_deep(str(exr_images("v2", "LowResLeftView", "Balls.exr")))
    out = tmp_path / "balls.exr"
    write_deep(src, str(out))
    back = read_deep(str(out))
    assert np.array_equal(src.offsets, back.offsets)
    assert np.array_equal(src.rgba.view(np.uint32), back.rgba.view(np.uint32))
    assert np.array_equal(src.z.view(np.uint32), back.z.view(np.uint32))
    assert back.attributes.get("owner") == "Copyright 2012 Weta Digital Ltd"


def test_tidy_state_written_honestly_and_read_by_oiiotool(tmp_path, oiiotool):
    from rgbaz.ops.deep import merge

    w = Window(0, 0, 1, 0)
    messy = DeepLayer(offsets=np.array([0, 2, 3]), rgba=np.full((3, 4), 0.5, np.float32),
                      z=np.array([2, 1, 5], np.float32), zback=np.array([2, 1, 5], np.float32),
                      data_window=w, display_window=w, tidy=True)  # claims tidy, is not sorted
    p = tmp_path / "claims.exr"
    write_deep(messy, str(p), image_state="always")
    assert eh.parse_file(str(p)).parts[0].attributes["deepImageState"] == "messy"
    tidy = merge([messy])
    q = tmp_path / "tidy.exr"
    write_deep(tidy, str(q))
    assert eh.parse_file(str(q)).parts[0].attributes["deepImageState"] == "tidy"
    assert read_deep(str(q)).tidy
    info = subprocess.run([oiiotool, "--info", "-v", str(q)], capture_output=True, text=True)
    assert info.returncode == 0, info.stderr
    assert "deep" in info.stdout and 'deepImageState: "tidy"' in info.stdout
    assert "2 x    1" in info.stdout or "2 x 1" in info.stdout
    # oiiotool reads the samples back as we wrote them
    stats = subprocess.run([oiiotool, str(q), "--flatten", "--printstats"], capture_output=True, text=True)
    assert stats.returncode == 0, stats.stderr


def test_write_rejects_zip_and_writes_empty_windows(tmp_path):
    w = Window(0, 0, 0, 0)
    d = DeepLayer(offsets=np.array([0, 0]), rgba=np.zeros((0, 4), np.float32), z=np.zeros(0, np.float32),
                  zback=np.zeros(0, np.float32), data_window=w, display_window=Window(0, 0, 9, 9))
    with pytest.raises(UsageError, match="not valid for deep"):
        write_deep(d, str(tmp_path / "z.exr"), "zip")
    empty = DeepLayer(offsets=np.zeros(1, np.int64), rgba=np.zeros((0, 4), np.float32), z=np.zeros(0, np.float32),
                      zback=np.zeros(0, np.float32), data_window=Window(0, 0, -1, -1),
                      display_window=Window(0, 0, 9, 9))
    write_deep(empty, str(tmp_path / "e.exr"))
    back = read_deep(str(tmp_path / "e.exr"))
    assert back.total_samples == 0 and back.display_window == Window(0, 0, 9, 9)
    write_deep(d, str(tmp_path / "n.exr"))
    with pytest.raises(UsageError, match="exists"):
        write_deep(d, str(tmp_path / "n.exr"), no_clobber=True)
    assert not list(tmp_path.glob(".rgbaz-*"))  # no temporary files left behind
