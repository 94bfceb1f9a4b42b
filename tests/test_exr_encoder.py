"""rgbaz's own flat EXR encoder (rgbaz/io/exrencode.py): every file it writes decodes bit-identically
with the reference library (the OpenEXR bindings) and with oiiotool (--diff against the bindings' own
file of the same pixels; skipped without oiiotool).

Each compression it encodes (NONE, RLE, ZIPS, ZIP) x half / float colour x a uint channel, odd widths,
1-pixel images, data windows off the origin and at negative origins, scan lines and tiles (tiles larger
than the image, and edge tiles), single- and multi-part; a hypothesis round trip of random layers.
"""
from __future__ import annotations

import os
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import oiiotool_path, run_rgbaz
from rgbaz.core.errors import UsageError
from rgbaz.io import exrencode as E
from rgbaz.io import exrheader as eh
from rgbaz.io.deep import rle_decode, undo_predictor_interleave
from rgbaz.io.exr import layer_channels, read_layer, write_layer, write_parts
from rgbaz.core.model import Layer, Window

COMPRESSIONS = E.ENCODED
SIZES = [(1, 1), (7, 5), (33, 17), (130, 37)]
ORIGINS = [(0, 0), (5, 3), (-7, -11)]
TILES = [None, (16, 8), (5, 3), (256, 256)]


@pytest.fixture(autouse=True)
def _default_level():
    """Each test starts at the default level (a CLI run in this process may have set another)."""
    E.set_compression_level(None)
    yield
    E.set_compression_level(None)


def native_oiiotool() -> str | None:
    """The native oiiotool of the OpenImageIO wheel (its launcher costs a Python start-up a call)."""
    try:
        import OpenImageIO

        exe = Path(OpenImageIO.__file__).parent / "bin" / "oiiotool"
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    return oiiotool_path()


@pytest.fixture
def oiio_exe():
    exe = native_oiiotool()
    if not exe:
        pytest.skip("oiiotool not available")
    return exe


def make_layer(w: int, h: int, x0: int = 0, y0: int = 0, colour: str = "half", seed: int = 0,
               wild: bool = False) -> Layer:
    """A layer of mixed content (smooth ramps, flat stretches, noise; ``wild``: any bit pattern,
    NaN and inf included) with colour in ``colour``, float Z and a uint ``id`` channel."""
    rng = np.random.default_rng(seed)
    dt = np.float16 if colour == "half" else np.float32
    if wild:
        bits = rng.integers(0, 2**32, (h, w, 4), dtype=np.uint64).astype(np.uint32)
        rgba = (bits.astype(np.uint16) if dt == np.float16 else bits).view(dt)
        z = rng.integers(0, 2**32, (h, w), dtype=np.uint64).astype(np.uint32).view(np.float32)
    else:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        rgba = np.empty((h, w, 4), np.float32)
        rgba[..., 0] = xx / max(w, 1)
        rgba[..., 1] = 0.5  # a flat channel: RLE runs, tiny deflate
        rgba[..., 2] = rng.random((h, w))
        rgba[..., 3] = (xx + yy) % 3 == 0
        rgba = rgba.astype(dt)
        z = (10.0 + xx * 0.25 + yy).astype(np.float32)
    ids = rng.integers(0, 2**32, (h, w), dtype=np.uint64).astype(np.uint32)
    ids[: h // 2] = 7  # runs of a repeated 4-byte value
    win = Window(x0, y0, x0 + w - 1, y0 + h - 1)
    disp = Window(0, 0, 63, 47)
    return Layer(rgba=rgba, z=z, data_window=win, display_window=disp, extra={"id": ids},
                 channel_types={**{c: colour for c in "RGBA"}, "Z": "float", "id": "uint"})


def write_own(layer: Layer, path, compression: str, tile=None, level=None):
    """``layer`` written by rgbaz's encoder whatever the compression (``write_layer`` gives NONE and RLE
    to the bindings), checked and renamed into place as ``write_layer`` does."""
    from rgbaz.io.atomic import atomic_write
    from rgbaz.io.exr import _own_part
    from rgbaz.io.exrwrite import write_file
    from rgbaz.io.metadata import output_records
    from rgbaz.io.validate import check_written

    part = _own_part(layer, compression, None, None, tile, level, output_records(layer.attributes))
    atomic_write(str(path), lambda tmp: write_file(tmp, [part]), check=check_written)


def bindings_channels(path, part: int = 0) -> tuple[dict, dict]:
    """(name -> pixels, header) of one part as the OpenEXR bindings decode it."""
    import OpenEXR

    f = OpenEXR.File(str(path), separate_channels=True)
    p = f.parts[part]
    return {n: c.pixels for n, c in p.channels.items()}, p.header


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.shape == b.shape and a.dtype.itemsize == b.dtype.itemsize and a.tobytes() == b.tobytes()


def assert_decodes(path, layer: Layer, part: int = 0):
    """The bindings decode every channel of ``layer`` bit for bit, with its data window."""
    got, header = bindings_channels(path, part)
    want = layer_channels(layer)
    assert sorted(got) == sorted(want)
    for n, a in want.items():
        assert same_bits(got[n], a), n
    lo, hi = header["dataWindow"]
    dw = layer.data_window
    assert (int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])) == (dw.x0, dw.y0, dw.x1, dw.y1)


def bindings_reference(layer: Layer, path, compression: str, tile=None):
    """The same pixels written by the OpenEXR bindings (what oiiotool --diff compares against)."""
    import OpenEXR

    dw = layer.data_window
    hdr = {"compression": getattr(OpenEXR, {"none": "NO", "rle": "RLE", "zips": "ZIPS", "zip": "ZIP"}[compression]
                                  + "_COMPRESSION"),
           "dataWindow": (np.array([dw.x0, dw.y0], np.int32), np.array([dw.x1, dw.y1], np.int32)),
           "displayWindow": (np.array([0, 0], np.int32), np.array([63, 47], np.int32)),
           "type": OpenEXR.scanlineimage}
    if tile:
        td = OpenEXR.TileDescription()
        td.xSize, td.ySize, td.mode = tile[0], tile[1], OpenEXR.ONE_LEVEL
        hdr.update(type=OpenEXR.tiledimage, tiles=td)
    OpenEXR.File(hdr, layer_channels(layer)).write(str(path))


def oiiotool_same(exe: str, a, b):
    p = subprocess.run([exe, "--fail", "0", "--failpercent", "0", "--warn", "0", str(a), str(b), "--diff"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "PASS" in p.stdout, p.stdout + p.stderr


# --------------------------------------------------------------------------- the byte codecs

@given(st.binary(min_size=0, max_size=3000), st.integers(0, 3))
@settings(max_examples=150, deadline=None)
def test_rle_and_predictor_round_trip(data, runs):
    raw = np.frombuffer(data, np.uint8)
    if runs and raw.size:  # long runs, longer than one RLE token holds
        raw = np.repeat(raw, np.resize([1, 2, 3, 130, 300], raw.size)[: raw.size] if runs > 1 else 129)
    assert np.array_equal(rle_decode(E.rle(raw), raw.size, "x"), raw)
    assert np.array_equal(undo_predictor_interleave(E.predict(raw)), raw)


def test_rle_token_limits():
    """Runs are cut at 128 bytes, literal groups at 127 (OpenEXR's signed count byte)."""
    raw = np.concatenate([np.full(300, 9, np.uint8), np.arange(200, dtype=np.uint8)])
    packed = np.frombuffer(E.rle(raw), np.uint8)
    assert packed[:4].tolist() == [127, 9, 127, 9]  # two runs of 128
    assert np.array_equal(rle_decode(packed.tobytes(), raw.size, "x"), raw)


def test_incompressible_block_is_stored_raw():
    raw = np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8)
    for comp in ("zip", "rle"):
        assert E.pack(raw, comp, 3) == raw.tobytes()


# --------------------------------------------------------------------------- every layout

@pytest.mark.parametrize("compression", COMPRESSIONS)
@pytest.mark.parametrize("colour", ["half", "float"])
@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("origin", ORIGINS)
@pytest.mark.parametrize("tile", TILES)
def test_bindings_decode_every_layout(tmp_path, compression, colour, size, origin, tile):
    layer = make_layer(*size, *origin, colour=colour, seed=size[0])
    out = tmp_path / "ours.exr"
    write_own(layer, out, compression, tile)
    part = eh.parse_file(str(out)).parts[0]
    assert part.compression == compression and part.storage == ("tiledimage" if tile else "scanlineimage")
    assert_decodes(out, layer)
    back = read_layer(str(out), extra=("id",))  # and rgbaz's own reader
    assert same_bits(back.rgba, layer.rgba) and same_bits(back.extra["id"], layer.extra["id"])


@pytest.mark.parametrize("compression", COMPRESSIONS)
@pytest.mark.parametrize("colour", ["half", "float"])
@pytest.mark.parametrize("case", [((1, 1), (0, 0), None), ((33, 17), (-7, -11), None), ((130, 37), (5, 3), None),
                                  ((33, 17), (-7, -11), (16, 8)), ((130, 37), (5, 3), (5, 3)),
                                  ((1, 1), (3, 2), (64, 64))])
def test_oiiotool_diff_against_the_bindings(tmp_path, oiio_exe, compression, colour, case):
    size, origin, tile = case
    layer = make_layer(*size, *origin, colour=colour, seed=3, wild=False)
    ours, ref = tmp_path / "ours.exr", tmp_path / "ref.exr"
    write_own(layer, ours, compression, tile)
    bindings_reference(layer, ref, compression, tile)
    oiiotool_same(oiio_exe, ours, ref)
    p = subprocess.run([oiio_exe, "--stats", str(ours)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "Stats" in p.stdout, p.stdout + p.stderr


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_any_bit_pattern_survives(tmp_path, compression):
    """NaN payloads, infinities, denormals: stored bytes are what comes back."""
    for colour in ("half", "float"):
        layer = make_layer(57, 9, -3, 4, colour=colour, seed=11, wild=True)
        out = tmp_path / f"{colour}.exr"
        write_own(layer, out, compression)
        assert_decodes(out, layer)


@pytest.mark.parametrize("compression", COMPRESSIONS)
@pytest.mark.parametrize("tile", [None, (16, 16)])
def test_multi_part_flat_and_deep(tmp_path, compression, tile, oiio_exe):
    from rgbaz.core.model import DeepLayer

    a = make_layer(33, 17, -4, 2, colour="half", seed=1)
    b = make_layer(20, 30, 10, 5, colour="float", seed=2)
    n = 3 * 4
    deep = DeepLayer(offsets=np.arange(0, 2 * n + 1, 2, dtype=np.int64), rgba=np.full((2 * n, 4), 0.25, np.float32),
                     z=np.linspace(1, 9, 2 * n).astype(np.float32), zback=np.linspace(1, 9, 2 * n).astype(np.float32),
                     data_window=Window(1, 1, 4, 3), display_window=Window(0, 0, 63, 47), has_zback=False)
    out = tmp_path / "multi.exr"
    write_parts([a, b, deep], str(out), names=["a", "b", "d"], compression=compression, tile=tile)
    f = eh.parse_file(str(out))
    assert [p.storage for p in f.parts] == (["tiledimage", "tiledimage", "deeptile"] if tile
                                            else ["scanlineimage", "scanlineimage", "deepscanline"])
    assert [p.compression for p in f.parts[:2]] == [compression, compression]
    for k, layer in enumerate((a, b)):
        # the bindings do not read files with deep parts: each flat part through OpenImageIO, bit for bit
        import OpenImageIO as oiio

        inp = oiio.ImageInput.open(str(out))
        assert inp.seek_subimage(k, 0)
        spec = inp.spec()
        got = {name: inp.read_image(k, 0, i, i + 1, spec.channelformat(i))[..., 0]
               for i, name in enumerate(spec.channelnames)}
        inp.close()
        for name, arr in layer_channels(layer).items():
            assert same_bits(got[name], arr), (k, name)
        back = read_layer(f"{out}:{'ab'[k]}")
        assert same_bits(back.z, layer.z) and back.data_window == layer.data_window
    p = subprocess.run([oiio_exe, "--stats", str(out)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stdout + p.stderr


@pytest.mark.parametrize("tile", [None, (8, 8)])
def test_multi_part_flat_decoded_by_the_bindings(tmp_path, tile):
    a = make_layer(31, 9, -5, -6, colour="half", seed=4)
    b = make_layer(31, 9, -5, -6, colour="float", seed=5)
    out = tmp_path / "flat-multi.exr"
    write_parts([a, b], str(out), names=["left", "right"], views=["left", "right"], compression="zip", tile=tile)
    for k, layer in enumerate((a, b)):
        assert_decodes(out, layer, part=k)
        _, header = bindings_channels(out, k)
        assert header["name"] == ("left", "right")[k] and header["view"] == ("left", "right")[k]


@pytest.mark.parametrize("compression", ["none", "rle", "zips", "zip", "piz", "dwaa"])
def test_write_layer_routes_each_compression(tmp_path, compression):
    """write_layer encodes ZIPS and ZIP itself (a level makes it say so) and the rest with the
    bindings; either way the file decodes (lossless ones bit for bit)."""
    layer = make_layer(45, 21, -3, 2, colour="float")
    out = tmp_path / "w.exr"
    write_layer(layer, str(out), compression=compression, compression_level=1)
    part = eh.parse_file(str(out)).parts[0]
    assert part.compression == compression
    assert ("zipCompressionLevel" in part.attributes) == (compression in ("zips", "zip"))
    if compression != "dwaa":
        assert_decodes(out, layer)


@pytest.mark.parametrize("compression", ["zip", "zips"])
def test_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch, compression):
    """The checked atomic write stays: a disk that fills half way leaves the old output as it was."""
    from rgbaz.core.errors import WorkError
    from rgbaz.io import exr as X

    out = tmp_path / "out.exr"
    out.write_bytes(b"old frame")

    def half_then_full(path, parts):
        with open(path, "wb") as fh:
            fh.write(b"half a frame")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(X, "write_file", half_then_full)
    with pytest.raises(WorkError, match="No space left"):
        write_layer(make_layer(30, 20), str(out), compression=compression)
    assert out.read_bytes() == b"old frame"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.exr"]


def test_truncated_output_is_caught_by_the_check(tmp_path, monkeypatch):
    """A writer that stops short without an error (a full disk some file systems do not report)
    fails the structure check and the old output stays."""
    from rgbaz.core.errors import WorkError
    from rgbaz.io import exr as X
    from rgbaz.io.exrwrite import write_file

    out = tmp_path / "out.exr"
    out.write_bytes(b"old frame")

    def short(path, parts):
        write_file(path, parts)
        os.truncate(path, os.path.getsize(path) - 100)

    monkeypatch.setattr(X, "write_file", short)
    with pytest.raises(WorkError, match="incomplete"):
        write_layer(make_layer(30, 20), str(out), compression="zip")
    assert out.read_bytes() == b"old frame"


def test_concurrent_writes_share_the_pool(tmp_path):
    """Writers on several threads at once (the shot pipeline writes behind on its own thread), with a
    busy loop beside them and the pool re-made half way: every file is the bytes a lone write gives."""
    import threading

    from rgbaz.core import threads as T

    layers = [make_layer(300, 90 + k, -k, k, colour=("half", "float")[k % 2], seed=k) for k in range(6)]
    alone = []
    for k, layer in enumerate(layers):
        write_layer(layer, str(tmp_path / f"alone{k}.exr"), compression=("zip", "zips")[k % 2])
        alone.append(exr_bytes(tmp_path / f"alone{k}.exr"))
    stop = threading.Event()

    def busy():
        while not stop.is_set():
            sum(range(10000))

    spinner = threading.Thread(target=busy)
    spinner.start()
    errors = []

    def writer(k, rnd):
        try:
            write_layer(layers[k], str(tmp_path / f"c{rnd}-{k}.exr"), compression=("zip", "zips")[k % 2])
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    saved = T._configured
    try:
        for rnd in range(3):
            if rnd == 1:
                T._configured = 3  # a new thread count: the pool is made again while others may use it
            ts = [threading.Thread(target=writer, args=(k, rnd)) for k in range(len(layers))]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
    finally:
        T._configured = saved
        stop.set()
        spinner.join()
    assert errors == []
    for rnd in range(3):
        for k in range(len(layers)):
            assert exr_bytes(tmp_path / f"c{rnd}-{k}.exr") == alone[k], (rnd, k)


def exr_bytes(path) -> bytes:
    from conftest import exr_content

    return exr_content(path)


def test_empty_layer_is_one_empty_pixel(tmp_path):
    empty = Layer(rgba=np.zeros((0, 0, 4), np.float16), z=np.zeros((0, 0), np.float32),
                  data_window=Window(0, 0, -1, -1), display_window=Window(2, 3, 9, 9))
    out = tmp_path / "empty.exr"
    write_layer(empty, str(out), compression="zip")
    got, header = bindings_channels(out)
    lo, hi = header["dataWindow"]
    assert (lo.tolist(), hi.tolist()) == ([2, 3], [2, 3])
    assert got["A"].tolist() == [[0.0]] and np.isinf(got["Z"]).all()


# --------------------------------------------------------------------------- the level

def test_level_changes_size_and_is_recorded(tmp_path):
    layer = make_layer(200, 64, colour="half", seed=8)
    sizes = {}
    for level in (0, 1, 3, 9):
        out = tmp_path / f"l{level}.exr"
        write_layer(layer, str(out), compression="zip", compression_level=level)
        assert_decodes(out, layer)
        sizes[level] = os.path.getsize(out)
        _, header = bindings_channels(out)
        assert header["zipCompressionLevel"] == level
    assert sizes[0] > sizes[1] >= sizes[3] >= sizes[9]
    # the environment and the process setting (--compression-level) choose it when the call does not
    os.environ[E.ENV_LEVEL] = "1"
    try:
        write_layer(layer, str(tmp_path / "env.exr"), compression="zip")
        assert os.path.getsize(tmp_path / "env.exr") == sizes[1]
        E.set_compression_level(9)
        write_layer(layer, str(tmp_path / "set.exr"), compression="zip")
        assert os.path.getsize(tmp_path / "set.exr") == sizes[9]
    finally:
        del os.environ[E.ENV_LEVEL]


def test_zlib_fallback(tmp_path, monkeypatch):
    """Without libdeflate the standard library's zlib deflates (levels above 9 are 9)."""
    import zlib

    monkeypatch.setattr(E, "_deflate", ("zlib", zlib.compress, 9))
    layer = make_layer(70, 33, -1, -2, colour="float")
    for level in (1, 12):
        out = tmp_path / f"z{level}.exr"
        write_own(layer, out, "zip", level=level)
        assert_decodes(out, layer)
        assert bindings_channels(out)[1]["zipCompressionLevel"] == min(level, 9)


def test_bad_level_is_a_usage_error(monkeypatch):
    with pytest.raises(UsageError):
        E.set_compression_level(13)
    monkeypatch.setenv(E.ENV_LEVEL, "fast")
    with pytest.raises(UsageError, match=E.ENV_LEVEL):
        E.compression_level()


def test_no_level_attribute_without_deflate(tmp_path):
    layer = make_layer(9, 9)
    for comp in ("none", "rle", "piz"):
        write_layer(layer, str(tmp_path / f"{comp}.exr"), compression=comp)
        assert "zipCompressionLevel" not in eh.parse_file(str(tmp_path / f"{comp}.exr")).parts[0].attributes


def test_cli_compression_level(tmp_path):
    src = tmp_path / "in.exr"
    write_layer(make_layer(64, 32, seed=2), str(src), compression="none")
    for args, env, want in ((["--compression-level", "1"], None, 1), ([], {"RGBAZ_COMPRESSION_LEVEL": "7"}, 7),
                            ([], None, None)):
        out = tmp_path / f"out{want}.exr"
        p = run_rgbaz("over", src, src, "-o", out, *args, env=env)
        assert p.returncode == 0, p.stderr
        assert eh.parse_file(str(out)).parts[0].attributes.get("zipCompressionLevel") == want
    p = run_rgbaz("over", src, src, "-o", tmp_path / "bad.exr", "--compression-level", "13")
    assert p.returncode == 2 and "compression-level" in p.stderr


def test_parallel_workers_write_at_the_level_asked_for(tmp_path):
    """--parallel's worker processes start fresh: the level reaches them all the same."""
    for f in (1, 2, 3):
        write_layer(make_layer(40, 20, seed=f), str(tmp_path / f"a.{f:04d}.exr"), compression="none")
    p = run_rgbaz("over", tmp_path / "a.####.exr", tmp_path / "a.####.exr", "--parallel", "2",
                  "--compression-level", "1", "-o", tmp_path / "o.####.exr")
    assert p.returncode == 0, p.stderr
    for f in (1, 2, 3):
        assert eh.parse_file(str(tmp_path / f"o.{f:04d}.exr")).parts[0].attributes["zipCompressionLevel"] == 1


def test_same_attributes_same_bytes(tmp_path):
    """A layer carrying the default viewing attributes from its input and one without them write the
    same file (an empty frame over a background is the background: tests/test_shot.py)."""
    from rgbaz.io.metadata import tag

    plain = make_layer(20, 10)
    carried = make_layer(20, 10)
    carried.attributes = {"pixelAspectRatio": tag(1.0, "float", struct.pack("<f", 1.0)),
                          "screenWindowWidth": tag(1.0, "float", struct.pack("<f", 1.0))}
    write_layer(plain, str(tmp_path / "a.exr"))
    write_layer(carried, str(tmp_path / "b.exr"))
    assert (tmp_path / "a.exr").read_bytes() == (tmp_path / "b.exr").read_bytes()


def test_header_matches_what_the_bindings_write(tmp_path):
    """The same required attributes, types and values as the bindings' own file, and at the default
    level no others but the Software stamp."""
    layer = make_layer(40, 20, -2, 3)
    ours, ref = tmp_path / "ours.exr", tmp_path / "ref.exr"
    write_layer(layer, str(ours), compression="zip")
    bindings_reference(layer, ref, "zip")
    a, b = eh.parse_file(str(ours)).parts[0], eh.parse_file(str(ref)).parts[0]
    for name in ("channels", "compression", "dataWindow", "displayWindow", "lineOrder", "pixelAspectRatio",
                 "screenWindowCenter", "screenWindowWidth", "type"):
        assert a.attr_types[name] == b.attr_types[name] and a.raw_attributes[name] == b.raw_attributes[name], name
    assert set(a.attributes) - set(b.attributes) == {"Software"}
    write_layer(layer, str(ours), compression="zip", compression_level=5)
    assert struct.unpack("<i", eh.parse_file(str(ours)).parts[0].raw_attributes["zipCompressionLevel"]) == (5,)


# --------------------------------------------------------------------------- random layers

@given(w=st.integers(1, 40), h=st.integers(1, 40), x0=st.integers(-50, 50), y0=st.integers(-50, 50),
       colour=st.sampled_from(["half", "float"]), compression=st.sampled_from(COMPRESSIONS),
       tile=st.one_of(st.none(), st.tuples(st.integers(1, 48), st.integers(1, 48))),
       wild=st.booleans(), seed=st.integers(0, 2**16))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_random_layers_round_trip(tmp_path, w, h, x0, y0, colour, compression, tile, wild, seed):
    layer = make_layer(w, h, x0, y0, colour=colour, seed=seed, wild=wild)
    out = tmp_path / "r.exr"
    write_own(layer, out, compression, tile)
    assert_decodes(out, layer)
