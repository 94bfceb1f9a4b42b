"""Header attributes pass through every command (issue 14, part 1).

The inputs are made here with a small header writer of the test's own
(:func:`add_attributes` splices raw attribute records into an existing
single-part file and moves its offset table), so every EXR attribute type is
covered, including the ones the OpenEXR and OpenImageIO bindings cannot
express (``bytes``, ``envmap``, an opaque studio type).  Outputs are read
back with :func:`attributes_of`, a header walker of the test's own, and
compared byte for byte.
"""
from __future__ import annotations

import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import SAMPLES, exr_images, run_rgbaz
from rgbaz import __version__
from rgbaz.io import read_attributes, read_deep, read_layer, write_deep, write_layer, write_parts
from rgbaz.io.metadata import (COMMAND_LINE, RESERVED, RawAttribute, encode, is_carried, merge_source,
                               output_records)
from rgbaz.core.model import DeepLayer, Window


def _s(x: str) -> bytes:
    return x.encode()


#: one attribute of every EXR attribute type, standard names included: name -> (type, bytes)
EVERY = {
    "aBox2i": ("box2i", struct.pack("<4i", -1, 2, 3, 4)),
    "aBox2f": ("box2f", struct.pack("<4f", -1.5, 2, 3, 4.25)),
    "aBytes": ("bytes", struct.pack("<i", 4) + b"blob" + b"\x00\x01\x02\xff"),
    "chromaticities": ("chromaticities", struct.pack("<8f", 0.713, 0.293, 0.165, 0.830, 0.128, 0.044,
                                                     0.32168, 0.33767)),
    "aDouble": ("double", struct.pack("<d", 1 / 3)),
    "envmap": ("envmap", bytes([1])),
    "aFloat": ("float", struct.pack("<f", 0.1)),
    "aFloatVector": ("floatvector", struct.pack("<3f", 1, 2, 3.5)),
    "aInt": ("int", struct.pack("<i", -7)),
    "keyCode": ("keycode", struct.pack("<7i", 1, 2, 3, 4, 5, 4, 64)),
    "aM33f": ("m33f", struct.pack("<9f", *range(9))),
    "aM33d": ("m33d", struct.pack("<9d", *[x / 3 for x in range(9)])),
    "aM44f": ("m44f", struct.pack("<16f", *range(16))),
    "aM44d": ("m44d", struct.pack("<16d", *[x / 7 for x in range(16)])),
    "framesPerSecond": ("rational", struct.pack("<iI", 24000, 1001)),
    "owner": ("string", _s("Studio")),
    "comments": ("string", _s("a comment")),
    "capDate": ("string", _s("2024:01:02 03:04:05")),
    "utcOffset": ("float", struct.pack("<f", -3600)),
    "whiteLuminance": ("float", struct.pack("<f", 100)),
    "pixelAspectRatio": ("float", struct.pack("<f", 2.0)),
    "screenWindowCenter": ("v2f", struct.pack("<2f", 0.25, -0.5)),
    "screenWindowWidth": ("float", struct.pack("<f", 1.5)),
    "aStringVector": ("stringvector", b"".join(struct.pack("<i", len(x)) + _s(x) for x in ["one", "two", ""])),
    "timeCode": ("timecode", struct.pack("<II", 0x01020304, 0x0A0B0C0D)),
    "aV2i": ("v2i", struct.pack("<2i", 1, -2)),
    "aV2f": ("v2f", struct.pack("<2f", 1.5, -2)),
    "aV2d": ("v2d", struct.pack("<2d", 1 / 3, -2)),
    "aV3i": ("v3i", struct.pack("<3i", 1, 2, 3)),
    "aV3f": ("v3f", struct.pack("<3f", 1, 2, 3.5)),
    "aV3d": ("v3d", struct.pack("<3d", 1 / 3, 2, 3)),
    "aOpaque": ("myStudioType", b"\x00opaque\xffbytes"),
    "renderer:version": ("string", _s("x1")),
    "aLongAttributeNameThatNeedsTheLongNamesFlag": ("string", _s("long")),
}
#: attributes every output writes itself (the layout), never carried
LAYOUT = {"channels", "compression", "dataWindow", "displayWindow", "lineOrder", "type", "chunkCount",
          "version", "tiles", "maxSamplesPerPixel", "deepImageState"}
_LINES = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 32, 8: 32, 9: 256}


# --------------------------------------------------------------------------- the test's own header code

def _walk(buf: bytes, pos: int):
    """``(name, type, data, start, end)`` of each attribute of the header at ``pos``, and its end."""
    out = []
    while buf[pos] != 0:
        n_end = buf.index(b"\0", pos)
        t_end = buf.index(b"\0", n_end + 1)
        (size,) = struct.unpack_from("<i", buf, t_end + 1)
        end = t_end + 5 + size
        out.append((buf[pos:n_end].decode(), buf[n_end + 1:t_end].decode(), bytes(buf[t_end + 5:end]), pos, end))
        pos = end
    return out, pos + 1


def attributes_of(path) -> list[dict]:
    """Each part's attributes, name -> (type, bytes), read with the test's own walker."""
    buf = Path(path).read_bytes()
    assert buf[:4] == b"\x76\x2f\x31\x01", f"{path} is not an EXR file"
    multipart = struct.unpack_from("<I", buf, 4)[0] & 0x1000
    pos, parts = 8, []
    while True:
        attrs, pos = _walk(buf, pos)
        parts.append({n: (t, d) for n, t, d, _, _ in attrs})
        if not multipart or buf[pos] == 0:
            return parts


def _record(name: str, typ: str, data: bytes) -> bytes:
    return name.encode() + b"\0" + typ.encode() + b"\0" + struct.pack("<i", len(data)) + data


def add_attributes(src, dst, records: dict, drop=()):
    """Copy the single-part EXR ``src`` to ``dst`` with ``records`` (name -> (type, bytes)) in its
    header, in place of same-named ones, less the names in ``drop``; the offset table is moved."""
    buf = Path(src).read_bytes()
    flags = struct.unpack_from("<I", buf, 4)[0]
    assert not flags & 0x1000
    attrs, end = _walk(buf, 8)
    by_name = {n: (t, d) for n, t, d, _, _ in attrs}
    if "chunkCount" in by_name:
        nchunks = struct.unpack("<i", by_name["chunkCount"][1])[0]
    else:
        y0, y1 = struct.unpack("<4i", by_name["dataWindow"][1])[1::2]
        lines = _LINES[by_name["compression"][1][0]]
        nchunks = (y1 - y0 + lines) // lines
    keep = {n: v for n, v in by_name.items() if n not in records and n not in drop}
    head = b"".join(_record(n, t, d) for n, (t, d) in {**keep, **records}.items()) + b"\0"
    if any(len(n) > 31 for n in records):
        flags |= 0x400
    old_table = np.frombuffer(buf[end:end + 8 * nchunks], "<u8")
    new_start = 8 + len(head)
    table = old_table + np.uint64(new_start - end)
    Path(dst).write_bytes(buf[:4] + struct.pack("<I", flags) + head + table.astype("<u8").tobytes()
                          + buf[end + 8 * nchunks:])


def carried_exactly(out_attrs: dict, records: dict) -> list[str]:
    """The names of ``records`` that ``out_attrs`` does not hold with the same type and bytes."""
    return [n for n, v in records.items() if out_attrs.get(n) != v]


@pytest.fixture(scope="module")
def every(tmp_path_factory):
    """sample_layers/crossing_planes layer0 with every attribute type added."""
    d = tmp_path_factory.mktemp("every")
    p = d / "layer0.exr"
    add_attributes(SAMPLES / "crossing_planes" / "layer0.exr", p, EVERY)
    return p


# --------------------------------------------------------------------------- reading

def test_the_inputs_are_valid_exr_files(every):
    """The spliced file reads in OpenEXR (every attribute, opaque ones too) and OpenImageIO."""
    import OpenEXR
    import OpenImageIO as oiio

    hdr = OpenEXR.File(str(every)).header()
    assert set(EVERY) <= set(hdr)
    inp = oiio.ImageInput.open(str(every))
    assert inp is not None and inp.spec().getattribute("renderer:version") == "x1"
    inp.close()


def test_read_layer_keeps_every_attribute_with_its_value(every):
    attrs = read_layer(str(every)).attributes
    assert set(EVERY) <= set(attrs)
    assert all(is_carried(v) for v in attrs.values())
    assert not LAYOUT & set(attrs)
    assert attrs["owner"] == "Studio" and attrs["framesPerSecond"] == (24000, 1001)
    assert attrs["pixelAspectRatio"] == 2.0 and attrs["aStringVector"] == ("one", "two", "")
    assert np.allclose(attrs["aM44f"], np.arange(16).reshape(4, 4))
    assert attrs["aOpaque"] == RawAttribute("myStudioType", EVERY["aOpaque"][1])
    # the camera the operations read is the file's
    cam = attributes_of(SAMPLES / "crossing_planes" / "layer0.exr")[0]["worldToCamera"]
    assert np.array_equal(np.asarray(attrs["worldToCamera"], np.float32).ravel(), np.frombuffer(cam[1], "<f4"))


# --------------------------------------------------------------------------- writing

def test_write_layer_carries_every_type_byte_for_byte(every, tmp_path):
    out = tmp_path / "out.exr"
    write_layer(read_layer(str(every)), str(out), command_line="rgbaz test")
    got = attributes_of(out)[0]
    assert carried_exactly(got, EVERY) == []
    assert got["Software"] == ("string", f"rgbaz {__version__}".encode())
    assert got[COMMAND_LINE] == ("string", b"rgbaz test")
    assert RESERVED not in got
    assert struct.unpack_from("<I", out.read_bytes(), 4)[0] & 0x400  # a name longer than 31 bytes


def test_written_file_reads_back_in_openexr_and_oiio(every, tmp_path):
    import OpenEXR
    import OpenImageIO as oiio

    out = tmp_path / "out.exr"
    layer = read_layer(str(every))
    write_layer(layer, str(out))
    hdr = OpenEXR.File(str(out)).header()
    assert hdr["owner"] == "Studio" and float(hdr["pixelAspectRatio"]) == 2.0
    back = read_layer(str(out))
    assert np.array_equal(back.rgba, layer.rgba)
    inp = oiio.ImageInput.open(str(out))
    assert inp.spec().getattribute("framesPerSecond") is not None
    inp.close()


def test_issue_example_over_keeps_what_oiiotool_keeps(tmp_path, oiiotool):
    """The issue's test: attributes set with oiiotool --attrib survive rgbaz over."""
    layer0, layer1 = SAMPLES / "crossing_planes" / "layer0.exr", SAMPLES / "crossing_planes" / "layer1.exr"
    m0 = tmp_path / "m0.exr"
    subprocess.run([oiiotool, str(layer0), "--attrib", "framesPerSecond", "24", "--attrib", "pixelAspectRatio",
                    "2.0", "--attrib", "owner", "Studio", "--attrib", "renderer:version", "x1",
                    "-o", str(m0)], check=True)
    r = run_rgbaz("over", m0, layer1, "-o", tmp_path / "r.exr")
    assert r.returncode == 0, r.stderr
    subprocess.run([oiiotool, str(m0), str(layer1), "--over", "-o", str(tmp_path / "o.exr")], check=True)
    ours, theirs = attributes_of(tmp_path / "r.exr")[0], attributes_of(tmp_path / "o.exr")[0]
    for name in ("framesPerSecond", "pixelAspectRatio", "owner", "renderer:version", "worldToCamera",
                 "worldToNDC", "capDate"):
        assert ours[name] == theirs[name], name
    assert ours["Software"][1].startswith(b"rgbaz ")
    assert ours[COMMAND_LINE][1].startswith(b"rgbaz over ")


def test_every_type_matches_oiiotool_over(every, tmp_path, oiiotool):
    """What oiiotool --over keeps, rgbaz over keeps identically; what it drops or changes
    (bytes, envmap, opaque types; floatvector becomes v3f), rgbaz keeps as the input had it."""
    r = run_rgbaz("over", every, every, "-o", tmp_path / "r.exr")
    assert r.returncode == 0, r.stderr
    subprocess.run([oiiotool, str(every), str(every), "--over", "-o", str(tmp_path / "o.exr")], check=True)
    ours, theirs = attributes_of(tmp_path / "r.exr")[0], attributes_of(tmp_path / "o.exr")[0]
    source = attributes_of(every)[0]
    for name, value in theirs.items():
        if name in LAYOUT or name == "Software":
            continue
        if value == source.get(name):
            assert ours.get(name) == value, name
    assert carried_exactly(ours, EVERY) == []
    assert set(ours) - set(source) - LAYOUT == {"Software", COMMAND_LINE}


COMMANDS = {
    "over": lambda d, a: ["over", a, SAMPLES / "crossing_planes" / "layer1.exr"],
    "zmin": lambda d, a: ["zmin", a, SAMPLES / "crossing_planes" / "layer1.exr"],
    "comp": lambda d, a: ["comp", a, SAMPLES / "crossing_planes" / "layer1.exr"],
    "blur": lambda d, a: ["blur", a, SAMPLES / "crossing_planes" / "layer1.exr"],
}


def _every_but_camera():
    return {k: v for k, v in EVERY.items() if k not in ("worldToCamera", "worldToNDC")}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_flat_command_carries_the_first_input(command, every, tmp_path):
    out = tmp_path / "out.exr"
    r = run_rgbaz(*COMMANDS[command](tmp_path, every), "-o", out)
    assert r.returncode == 0, r.stderr
    got = attributes_of(out)[0]
    assert carried_exactly(got, EVERY) == []
    assert got[COMMAND_LINE][1].decode().startswith(f"rgbaz {command} ")


def test_shadow_carries_the_caster_and_its_camera(tmp_path):
    caster = tmp_path / "caster.exr"
    extra = _every_but_camera()
    add_attributes(SAMPLES / "shadow_sphere" / "caster.exr", caster, extra)
    out = tmp_path / "shadow.exr"
    r = run_rgbaz("shadow", caster, "--light-dir", "0,-1,0", "-o", out)
    assert r.returncode == 0, r.stderr
    got = attributes_of(out)[0]
    assert carried_exactly(got, extra) == []
    src = attributes_of(caster)[0]
    assert got["worldToCamera"] == src["worldToCamera"] and got["worldToNDC"] == src["worldToNDC"]


def _deep_file(path, attrs=None):
    d = DeepLayer(offsets=np.array([0, 2, 2, 3, 4], np.int64),
                  rgba=np.array([[0.1, 0.1, 0.1, 0.5], [0.2, 0.0, 0.0, 0.5], [0, 0.3, 0, 1], [0, 0, 0.4, 1]],
                                np.float32),
                  z=np.array([1, 2, 3, 4], np.float32), zback=np.array([1, 2, 3, 4], np.float32),
                  data_window=Window(0, 0, 1, 1), display_window=Window(0, 0, 1, 1))
    tmp = Path(str(path) + ".plain.exr")
    write_deep(d, str(tmp))
    add_attributes(tmp, path, attrs or {})


@pytest.mark.parametrize("command", ["merge", "flatten"])
def test_deep_commands_carry_every_type(command, tmp_path):
    src = tmp_path / "deep.exr"
    _deep_file(src, EVERY)
    out = tmp_path / "out.exr"
    args = ["merge", src, src] if command == "merge" else ["flatten", src]
    r = run_rgbaz(*args, "-o", out)
    assert r.returncode == 0, r.stderr
    got = attributes_of(out)[0]
    assert carried_exactly(got, EVERY) == []
    assert got[COMMAND_LINE][1].decode().startswith(f"rgbaz {command} ")
    if command == "merge":
        assert got["type"] == ("string", b"deepscanline")


def test_write_deep_round_trip_keeps_every_type(tmp_path):
    src = tmp_path / "deep.exr"
    _deep_file(src, EVERY)
    out = tmp_path / "again.exr"
    write_deep(read_deep(str(src)), str(out))
    assert carried_exactly(attributes_of(out)[0], EVERY) == []


def test_multipart_output_carries_each_parts_attributes(every, tmp_path):
    a = read_layer(str(every))
    b = read_layer(str(SAMPLES / "crossing_planes" / "layer1.exr"))
    out = tmp_path / "multi.exr"
    write_parts([a, b], str(out), names=["fg", "bg"], command_line="rgbaz x")
    fg, bg = attributes_of(out)
    assert carried_exactly(fg, EVERY) == []
    assert fg["name"] == ("string", b"fg") and bg["name"] == ("string", b"bg")
    assert "owner" not in bg and bg[COMMAND_LINE] == ("string", b"rgbaz x")
    assert read_layer(f"{out}:fg").attributes["owner"] == "Studio"


# --------------------------------------------------------------------------- choosing and dropping

def test_metadata_from_names_the_input(every, tmp_path):
    plain = SAMPLES / "crossing_planes" / "layer1.exr"
    out = tmp_path / "out.exr"
    r = run_rgbaz("over", plain, every, "--metadata-from", "1", "-o", out)
    assert r.returncode == 0, r.stderr
    assert carried_exactly(attributes_of(out)[0], EVERY) == []
    r = run_rgbaz("over", every, plain, "--metadata-from", "1", "-o", out)
    assert r.returncode == 0, r.stderr
    got = attributes_of(out)[0]
    assert "owner" not in got and "aOpaque" not in got
    r = run_rgbaz("over", every, plain, "--metadata-from", "2", "-o", tmp_path / "never.exr")
    assert r.returncode == 2 and "--metadata-from 2: no such input" in r.stderr
    assert not (tmp_path / "never.exr").exists()


def test_metadata_from_keeps_what_the_operation_set(every):
    own = read_attributes(str(SAMPLES / "crossing_planes" / "layer1.exr"))
    layer_attrs = dict(own, worldToNDC=np.eye(4))  # as an operation sets it: untagged
    source = read_attributes(str(every))
    merged = merge_source(layer_attrs, source)
    assert np.array_equal(merged["worldToNDC"], np.eye(4))  # the operation's value wins
    assert merged["owner"] == "Studio" and merged["worldToCamera"] is source["worldToCamera"]
    assert merged["aOpaque"] == source["aOpaque"]


def test_attributes_that_describe_another_file_are_dropped(tmp_path):
    src = tmp_path / "stale.exr"
    stale = {
        "preview": ("preview", struct.pack("<II", 1, 1) + b"\xff\x00\x00\xff"),
        "dwaCompressionLevel": ("float", struct.pack("<f", 45.0)),
        "name": ("string", b"beauty"),
        "Software": ("string", b"SomeRenderer 1.0"),
        COMMAND_LINE: ("string", b"rgbaz an earlier step"),
        "maxSamplesPerPixel": ("int", struct.pack("<i", 9)),
        "oiio:ColorSpace": ("string", b"srgb"),
    }
    add_attributes(SAMPLES / "crossing_planes" / "layer0.exr", src, stale)
    out = tmp_path / "out.exr"
    r = run_rgbaz("over", src, "-o", out)
    assert r.returncode == 0, r.stderr
    got = attributes_of(out)[0]
    for name in ("preview", "dwaCompressionLevel", "name", "maxSamplesPerPixel", "oiio:ColorSpace"):
        assert name not in got, name
    assert got["Software"] == ("string", f"rgbaz {__version__}".encode())
    assert got[COMMAND_LINE][1].startswith(b"rgbaz over ")


def test_multiview_is_rewritten_to_the_view_read(tmp_path):
    """A view read from a single-part multi-view file is written as a file of that one view."""
    import OpenEXR

    h, w = 2, 3
    chans = {c: np.full((h, w), 0.5, np.float16) for c in ("R", "G", "B", "A", "left.R", "left.G",
                                                            "left.B", "left.A")}
    src = tmp_path / "stereo.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                  "multiView": ["right", "left"]}, chans).write(str(src))
    for view in ("right", "left"):
        out = tmp_path / f"{view}.exr"
        r = run_rgbaz("over", f"{src}:{view}", "-o", out)
        assert r.returncode == 0, r.stderr
        assert attributes_of(out)[0]["multiView"] == ("stringvector", struct.pack("<i", len(view)) + view.encode())


# --------------------------------------------------------------------------- encoding values an operation sets

def test_values_an_operation_sets_get_their_standard_type():
    recs = {n: (t, d) for n, t, d in output_records({"worldToCamera": np.eye(4, dtype=np.float64),
                                                      "framesPerSecond": 25.0, "owner": "me",
                                                      "custom": np.array([1.0, 2.0, 3.0]),
                                                      "flag": True})}
    assert recs["worldToCamera"][0] == "m44f" and recs["framesPerSecond"] == ("rational", struct.pack("<iI", 25, 1))
    assert recs["custom"][0] == "v3f" and "flag" not in recs
    assert encode("owner", 3) is None or encode("owner", 3)[0] == "int"


def test_a_carried_matrix_edited_in_place_is_written_as_edited(every, tmp_path):
    layer = read_layer(str(every))
    m = layer.attributes["aM44d"]
    m[0, 0] = 42.0
    out = tmp_path / "edited.exr"
    write_layer(layer, str(out))
    typ, data = attributes_of(out)[0]["aM44d"]
    assert typ == "m44d" and np.frombuffer(data, "<f8")[0] == 42.0


def test_real_multiview_file_view_attributes(tmp_path):
    src = exr_images("Beachball", "singlepart.0001.exr")
    out = tmp_path / "right.exr"
    r = run_rgbaz("over", f"{src}:right", "-o", out)
    assert r.returncode == 0, r.stderr
    got = attributes_of(out)[0]
    assert got["multiView"][1] == struct.pack("<i", 5) + b"right"
    assert "name" not in got  # the input part's name 'rgba' does not name a single-part output


# --------------------------------------------------------------------------- layouts, shots, cards

def test_merge_with_flat_and_tiles_carries_every_type_in_both_parts(tmp_path):
    """merge --with-flat --tile writes a multi-part file of a tiled deep and a tiled flat part
    (rgbaz.io.exrwrite): both carry the input's attributes, and the flat part's from the
    OpenEXR-encoded scratch file survive being copied into the multi-part file."""
    src = tmp_path / "deep.exr"
    _deep_file(src, EVERY)
    out = tmp_path / "out.exr"
    r = run_rgbaz("merge", src, src, "--with-flat", "--tile", "2,2", "-o", out)
    assert r.returncode == 0, r.stderr
    parts = attributes_of(out)
    assert [p["type"][1] for p in parts] == [b"deeptile", b"tiledimage"]
    for p in parts:
        assert carried_exactly(p, EVERY) == [], p["name"]
        assert p[COMMAND_LINE][1].decode().startswith("rgbaz merge ")
        assert p["tiles"][1][:8] == struct.pack("<II", 2, 2)
        assert "multiView" not in p and RESERVED not in p


def test_tiled_flat_write_carries_every_type(every, tmp_path):
    out = tmp_path / "tiled.exr"
    write_layer(read_layer(str(every)), str(out), tile=(16, 16))
    (got,) = attributes_of(out)
    assert got["type"] == ("string", b"tiledimage") and carried_exactly(got, EVERY) == []


def test_each_frame_carries_its_own_inputs_attributes(tmp_path):
    """A shot writes each frame with that frame's input attributes, --metadata-from included."""
    src = SAMPLES / "crossing_planes"
    for f in (1, 2):
        add_attributes(src / "layer0.exr", tmp_path / f"a.{f:04d}.exr", {"owner": ("string", _s(f"a{f}"))})
        add_attributes(src / "layer1.exr", tmp_path / f"b.{f:04d}.exr", {"owner": ("string", _s(f"b{f}"))})
    a, b = tmp_path / "a.####.exr", tmp_path / "b.####.exr"
    r = run_rgbaz("over", a, b, "-o", tmp_path / "o.####.exr")
    assert r.returncode == 0, r.stderr
    r = run_rgbaz("over", a, b, "--metadata-from", "1", "-o", tmp_path / "m.####.exr")
    assert r.returncode == 0, r.stderr
    for f in (1, 2):
        assert attributes_of(tmp_path / f"o.{f:04d}.exr")[0]["owner"] == ("string", _s(f"a{f}"))
        assert attributes_of(tmp_path / f"m.{f:04d}.exr")[0]["owner"] == ("string", _s(f"b{f}"))
    r = run_rgbaz("over", a, b, "--metadata-from", "2", "-o", tmp_path / "n.####.exr")
    assert r.returncode == 2 and "--metadata-from 2: no such input" in r.stderr
    assert not list(tmp_path.glob("n.*.exr"))


def test_cards_carry_the_reference_attributes(every, tmp_path):
    import OpenImageIO as oiio

    png = tmp_path / "a.png"
    assert oiio.ImageBuf(np.full((4, 4, 4), 200, np.uint8)).write(str(png))
    out = tmp_path / "card.exr"
    r = run_rgbaz("card", png, "--like", every, "--at", "0,0,0", "--size", "1", "-o", out)
    assert r.returncode == 0, r.stderr
    (got,) = attributes_of(out)
    assert carried_exactly(got, _every_but_camera()) == []
    src = attributes_of(every)[0]
    assert got["worldToCamera"] == src["worldToCamera"] and got["worldToNDC"] == src["worldToNDC"]
    assert got[COMMAND_LINE][1].decode().startswith("rgbaz card ")
