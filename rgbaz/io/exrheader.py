"""OpenEXR headers and chunk offset tables, parsed in pure Python.

Used by the deep reader (:mod:`rgbaz.io.deep`) and by anything that wants
header facts or deep sample counts without OpenImageIO, the OpenEXR
bindings or numba.  Layout as in "OpenEXR File Layout" (openexr.com):

* magic ``76 2f 31 01``, then a 4-byte version field: version 2 in the low
  byte, flags 0x200 single-part tiled, 0x400 long names, 0x800 non-image
  (deep) data, 0x1000 multi-part;
* one header (single part) or a list of headers each ended by a NUL, the
  list ended by an empty header (multi-part); a header is a sequence of
  ``name\\0 type\\0 int32 size value`` attributes ended by a NUL;
* one uint64 offset table per part (``chunkCount`` entries; for old
  single-part files the count follows from the data window and the
  compression's lines per chunk, or the tile grid).

Every offset and size is bounds-checked against the file; anything
inconsistent raises :class:`~rgbaz.errors.InputError` naming the file.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..model import Window

MAGIC = b"\x76\x2f\x31\x01"

FLAG_TILED = 0x200
FLAG_LONG_NAMES = 0x400
FLAG_NON_IMAGE = 0x800
FLAG_MULTIPART = 0x1000

COMPRESSION_NAMES = ("none", "rle", "zips", "zip", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab",
                     "htj2k256", "htj2k32")
#: scan lines per chunk of each compression (OpenEXR's ``getCompressionNumScanlines``)
LINES_PER_CHUNK = {"none": 1, "rle": 1, "zips": 1, "zip": 16, "piz": 32, "pxr24": 16, "b44": 32,
                   "b44a": 32, "dwaa": 32, "dwab": 256, "htj2k256": 256, "htj2k32": 32}
#: the only compressions deep data may use
DEEP_COMPRESSIONS = ("none", "rle", "zips", "zip")

PIXEL_TYPES = {0: "uint", 1: "half", 2: "float"}
PIXEL_SIZE = {"uint": 4, "half": 2, "float": 4}
PIXEL_DTYPE = {"uint": np.dtype("<u4"), "half": np.dtype("<f2"), "float": np.dtype("<f4")}

DEEP_IMAGE_STATES = ("messy", "sorted", "non_overlapping", "tidy")
LEVEL_MODES = ("one", "mipmap", "ripmap")

#: no EXR in practice comes near this; a header claiming more is damaged
MAX_ATTRIBUTE_BYTES = 1 << 28


@dataclass
class Channel:
    name: str
    type: str  # "uint" | "half" | "float"
    x_sampling: int = 1
    y_sampling: int = 1
    linear: bool = False

    @property
    def size(self) -> int:
        return PIXEL_SIZE[self.type]


@dataclass
class Part:
    """One part's header: the structural attributes decoded, the rest kept as values."""

    index: int
    attributes: dict  # name -> decoded value (see _decode_value)
    attr_types: dict  # name -> EXR attribute type name
    channels: list
    compression: str
    data_window: Window
    display_window: Window
    storage: str  # "scanlineimage" | "tiledimage" | "deepscanline" | "deeptile"
    line_order: int = 0
    tile_size: tuple | None = None  # (xSize, ySize)
    level_mode: str = "one"
    chunk_count: int = 0
    chunk_offsets: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint64))

    @property
    def name(self) -> str | None:
        return self.attributes.get("name")

    @property
    def deep(self) -> bool:
        return self.storage in ("deepscanline", "deeptile")

    @property
    def tiled(self) -> bool:
        return self.storage in ("tiledimage", "deeptile")

    @property
    def lines_per_chunk(self) -> int:
        return LINES_PER_CHUNK.get(self.compression, 1)

    @property
    def deep_image_state(self) -> str | None:
        v = self.attributes.get("deepImageState")
        return v if isinstance(v, str) else None


@dataclass
class ExrFile:
    path: str
    size: int
    version: int
    flags: int
    parts: list

    @property
    def multipart(self) -> bool:
        return bool(self.flags & FLAG_MULTIPART)


# --------------------------------------------------------------------------- primitives

class _Reader:
    """A bounds-checked cursor over the file's bytes."""

    def __init__(self, buf, path: str, pos: int = 0):
        self.buf = buf
        self.path = path
        self.pos = pos
        self.end = len(buf)

    def fail(self, msg: str):
        raise InputError(f"damaged EXR header: {msg}", self.path)

    def need(self, n: int):
        if n < 0 or self.pos + n > self.end:
            self.fail("unexpected end of file")

    def cstring(self, limit: int) -> str:
        start = self.pos
        stop = min(self.end, start + limit + 1)
        i = bytes(self.buf[start:stop]).find(b"\x00")
        if i < 0:
            self.fail("unterminated or over-long name")
        self.pos = start + i + 1
        return bytes(self.buf[start:start + i]).decode("latin-1")

    def unpack(self, fmt: str):
        n = struct.calcsize(fmt)
        self.need(n)
        v = struct.unpack_from(fmt, self.buf, self.pos)
        self.pos += n
        return v

    def take(self, n: int) -> bytes:
        self.need(n)
        b = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return b


def _decode_chlist(data: bytes, path: str) -> list:
    out = []
    pos = 0
    while True:
        if pos >= len(data):
            raise InputError("damaged EXR header: channel list not terminated", path)
        if data[pos] == 0:
            break
        end = data.find(b"\x00", pos)
        if end < 0 or end + 17 > len(data):
            raise InputError("damaged EXR header: truncated channel list", path)
        name = data[pos:end].decode("latin-1")
        ptype, linear, xs, ys = struct.unpack_from("<iB3xii", data, end + 1)
        if ptype not in PIXEL_TYPES:
            raise InputError(f"damaged EXR header: channel '{name}' has unknown pixel type {ptype}", path)
        if xs < 1 or ys < 1:
            raise InputError(f"damaged EXR header: channel '{name}' has sampling {xs}x{ys}", path)
        out.append(Channel(name, PIXEL_TYPES[ptype], xs, ys, bool(linear)))
        pos = end + 17
    if not out:
        raise InputError("damaged EXR header: no channels", path)
    return out


def _decode_value(typ: str, data: bytes):
    """Decode common attribute types; unknown types stay raw ``bytes``."""
    n = len(data)
    try:
        if typ == "string":
            return data.decode("utf-8", "replace")
        if typ == "int" and n == 4:
            return struct.unpack("<i", data)[0]
        if typ == "float" and n == 4:
            return struct.unpack("<f", data)[0]
        if typ == "double" and n == 8:
            return struct.unpack("<d", data)[0]
        if typ == "box2i" and n == 16:
            return struct.unpack("<4i", data)
        if typ == "box2f" and n == 16:
            return struct.unpack("<4f", data)
        if typ == "v2i" and n == 8:
            return struct.unpack("<2i", data)
        if typ == "v2f" and n == 8:
            return struct.unpack("<2f", data)
        if typ == "v3i" and n == 12:
            return struct.unpack("<3i", data)
        if typ == "v3f" and n == 12:
            return struct.unpack("<3f", data)
        if typ == "m33f" and n == 36:
            return np.frombuffer(data, "<f4").astype(np.float64).reshape(3, 3)
        if typ == "m44f" and n == 64:
            return np.frombuffer(data, "<f4").astype(np.float64).reshape(4, 4)
        if typ == "m44d" and n == 128:
            return np.frombuffer(data, "<f8").reshape(4, 4).copy()
        if typ == "compression" and n == 1:
            return COMPRESSION_NAMES[data[0]] if data[0] < len(COMPRESSION_NAMES) else data[0]
        if typ == "lineOrder" and n == 1:
            return data[0]
        if typ == "deepImageState" and n == 1:
            return DEEP_IMAGE_STATES[data[0]] if data[0] < 4 else data[0]
        if typ == "rational" and n == 8:
            num, den = struct.unpack("<iI", data)
            return (num, den)
        if typ == "chromaticities" and n == 32:
            return struct.unpack("<8f", data)
        if typ == "stringvector":
            out, pos = [], 0
            while pos + 4 <= n:
                (k,) = struct.unpack_from("<i", data, pos)
                if k < 0 or pos + 4 + k > n:
                    return data
                out.append(data[pos + 4:pos + 4 + k].decode("utf-8", "replace"))
                pos += 4 + k
            return out
    except (struct.error, ValueError, IndexError):
        return data
    return data


# --------------------------------------------------------------------------- headers

def _read_header(r: _Reader, index: int, long_names: bool) -> Part | None:
    """One header; None when it is the empty header that ends a multi-part list."""
    limit = 255 if long_names else 31
    attrs: dict = {}
    types: dict = {}
    raw: dict = {}
    first = True
    while True:
        r.need(1)
        if r.buf[r.pos] == 0:
            r.pos += 1
            if first:
                return None
            break
        first = False
        name = r.cstring(limit)
        typ = r.cstring(limit)
        (size,) = r.unpack("<i")
        if size < 0 or size > MAX_ATTRIBUTE_BYTES:
            r.fail(f"attribute '{name}' has size {size}")
        data = r.take(size)
        raw[name] = data
        types[name] = typ
        attrs[name] = _decode_value(typ, data)
    path = r.path
    for req, typ in (("channels", "chlist"), ("compression", "compression"),
                     ("dataWindow", "box2i"), ("displayWindow", "box2i")):
        if req not in raw:
            r.fail(f"missing required attribute '{req}'")
        if types[req] != typ:
            r.fail(f"attribute '{req}' has type '{types[req]}', not '{typ}'")
    channels = _decode_chlist(raw["channels"], path)
    comp = attrs["compression"]
    if not isinstance(comp, str):
        r.fail(f"unknown compression {comp}")
    dw, disp = attrs["dataWindow"], attrs["displayWindow"]
    if not isinstance(dw, tuple) or not isinstance(disp, tuple):
        r.fail("bad data or display window")
    data_window = Window(*dw)
    display_window = Window(*disp)
    if data_window.x1 < data_window.x0 or data_window.y1 < data_window.y0:
        r.fail(f"empty or inverted data window {list(dw)}")
    if display_window.x1 < display_window.x0 or display_window.y1 < display_window.y0:
        r.fail(f"empty or inverted display window {list(disp)}")
    # windows whose width or height overflows 32-bit arithmetic are damage, not images
    if (data_window.x1 - data_window.x0 >= 2**31 - 1) or (data_window.y1 - data_window.y0 >= 2**31 - 1):
        r.fail("data window too large")
    storage = attrs.get("type")
    tile_size = None
    level_mode = "one"
    if "tiles" in raw:
        if types["tiles"] != "tiledesc" or len(raw["tiles"]) != 9:
            r.fail("bad tile description")
        xs, ys, mode = struct.unpack("<IIB", raw["tiles"])
        if xs < 1 or ys < 1 or xs > 2**31 - 1 or ys > 2**31 - 1:
            r.fail(f"bad tile size {xs}x{ys}")
        if (mode & 0xF) > 2:
            r.fail(f"bad tile level mode {mode & 0xF}")
        tile_size = (xs, ys)
        level_mode = LEVEL_MODES[mode & 0xF]
        attrs["tiles"] = (xs, ys, level_mode, "up" if mode >> 4 else "down")
    chunk_count = attrs.get("chunkCount", 0)
    if "chunkCount" in raw and (not isinstance(chunk_count, int) or chunk_count < 0):
        r.fail(f"bad chunkCount {chunk_count}")
    return Part(index=index, attributes=attrs, attr_types=types, channels=channels, compression=comp,
                data_window=data_window, display_window=display_window, storage=storage or "",
                line_order=attrs.get("lineOrder", 0) if isinstance(attrs.get("lineOrder", 0), int) else 0,
                tile_size=tile_size, level_mode=level_mode,
                chunk_count=chunk_count if "chunkCount" in raw else 0)


def _level_count(n: int, mode: str, rounding_up: bool) -> int:
    if mode == "one":
        return 1
    levels = int(math.floor(math.log2(max(n, 1)))) if not rounding_up else int(math.ceil(math.log2(max(n, 1))))
    return levels + 1


def _tiles_in(n: int, size: int) -> int:
    return (n + size - 1) // size


def expected_chunk_count(part: Part) -> int:
    """Chunks a part has by its geometry (used when ``chunkCount`` is absent)."""
    w, h = part.data_window.width, part.data_window.height
    if not part.tiled:
        return (h + part.lines_per_chunk - 1) // part.lines_per_chunk
    xs, ys = part.tile_size
    up = part.attributes.get("tiles", (0, 0, "one", "down"))[3] == "up"
    if part.level_mode == "one":
        return _tiles_in(w, xs) * _tiles_in(h, ys)

    def level_size(n, l):
        s = n >> l if not up else (n + (1 << l) - 1) >> l
        return max(s, 1)

    if part.level_mode == "mipmap":
        nl = _level_count(max(w, h), "mipmap", up)
        return sum(_tiles_in(level_size(w, l), xs) * _tiles_in(level_size(h, l), ys) for l in range(nl))
    nx, ny = _level_count(w, "ripmap", up), _level_count(h, "ripmap", up)
    return sum(_tiles_in(level_size(w, lx), xs) for lx in range(nx)) * \
        sum(_tiles_in(level_size(h, ly), ys) for ly in range(ny))


def parse(buf, path: str) -> ExrFile:
    """Parse the headers and offset tables of the EXR file held in ``buf`` (bytes or mmap)."""
    size = len(buf)
    if size < 8 or bytes(buf[:4]) != MAGIC:
        raise InputError("not an OpenEXR file (bad magic number)", path)
    (vfield,) = struct.unpack_from("<I", buf, 4)
    version, flags = vfield & 0xFF, vfield & ~0xFF
    if version != 2:
        raise InputError(f"unsupported OpenEXR file version {version}", path)
    if flags & ~(FLAG_TILED | FLAG_LONG_NAMES | FLAG_NON_IMAGE | FLAG_MULTIPART):
        raise InputError(f"damaged EXR header: unknown version flags 0x{flags:x}", path)
    r = _Reader(buf, path, 8)
    long_names = bool(flags & FLAG_LONG_NAMES)
    parts: list[Part] = []
    if flags & FLAG_MULTIPART:
        while True:
            if len(parts) > 100000:
                r.fail("too many parts")
            p = _read_header(r, len(parts), long_names)
            if p is None:
                break
            parts.append(p)
        if not parts:
            r.fail("multi-part file without parts")
    else:
        p = _read_header(r, 0, long_names)
        if p is None:
            r.fail("empty header")
        parts.append(p)
    for p in parts:
        if not p.storage:
            if flags & FLAG_MULTIPART:
                r.fail(f"part {p.index} has no 'type' attribute")
            p.storage = "tiledimage" if flags & FLAG_TILED else "scanlineimage"
        if p.storage not in ("scanlineimage", "tiledimage", "deepscanline", "deeptile"):
            r.fail(f"part {p.index} has unknown type '{p.storage}'")
        if p.tiled and p.tile_size is None:
            r.fail(f"tiled part {p.index} has no tile description")
        if (flags & FLAG_MULTIPART or p.deep) and "chunkCount" not in p.attributes:
            if flags & FLAG_MULTIPART:
                r.fail(f"part {p.index} has no chunkCount")
        if p.chunk_count == 0 and "chunkCount" not in p.attributes:
            p.chunk_count = expected_chunk_count(p)
    # offset tables
    for p in parts:
        n = p.chunk_count
        if n * 8 > size - r.pos:
            r.fail(f"chunk offset table of part {p.index} ({n} chunks) runs past the end of the file")
        p.chunk_offsets = np.frombuffer(buf, dtype="<u8", count=n, offset=r.pos).copy()
        r.pos += n * 8
    return ExrFile(path=path, size=size, version=version, flags=flags, parts=parts)


def read_file_bytes(path: str) -> bytes:
    """The whole file, with OS errors turned into :class:`InputError`."""
    import os

    if not os.path.exists(path):
        raise InputError("no such file", path)
    if os.path.isdir(path):
        raise InputError("is a folder, not an EXR file", path)
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except OSError as e:
        raise InputError(f"cannot be read: {e.strerror or e}", path) from None


def parse_file(path: str) -> ExrFile:
    """Parse the headers of the EXR file at ``path`` (reads the whole file)."""
    return parse(read_file_bytes(path), path)
