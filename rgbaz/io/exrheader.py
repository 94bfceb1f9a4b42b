"""OpenEXR headers and chunk offset tables, parsed in pure Python.

The one parser of the file structure: the deep reader (:mod:`rgbaz.io.deep`)
uses it, and so does :func:`rgbaz.io.validate.check_file`, which every file
open runs first, adding checks of the chunks themselves.  No OpenImageIO,
OpenEXR bindings or numba.  Layout as in "OpenEXR File Layout" (openexr.com):

* magic ``76 2f 31 01``, then a 4-byte version field: version 2 in the low
  byte, flags 0x200 single-part tiled, 0x400 long names, 0x800 non-image
  (deep) data, 0x1000 multi-part;
* one header (single part) or a list of headers each ended by a NUL, the
  list ended by an empty header (multi-part); a header is a sequence of
  ``name\\0 type\\0 int32 size value`` attributes ended by a NUL;
* one uint64 offset table per part (``chunkCount`` entries; for old
  single-part files the count follows from the data window and the
  compression's lines per chunk, or the tile grid).

Anything the layout (or OpenEXR's ``Header::sanityCheck``) forbids raises
:class:`~rgbaz.core.errors.InputError` naming the file with a precise reason:
bad magic, version or flag bits; names, type names or sizes that run out of
the file; required attributes missing or of the wrong type; channel lists
with unknown pixel types, sampling < 1 or repeated names; windows with
coordinates beyond +-2^30 or no pixels; tile sizes, compression, line order;
a chunk count that disagrees with the windows; an offset table past the end.

>>> parse_file("beauty.exr").parts[0].data_window  # doctest: +SKIP
Window(x0=0, y0=0, x1=1919, y1=1079)
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError
from ..core.model import Window

MAGIC = b"\x76\x2f\x31\x01"

FLAG_TILED = 0x200
FLAG_LONG_NAMES = 0x400
FLAG_NON_IMAGE = 0x800
FLAG_MULTIPART = 0x1000

#: by compression code (OpenEXR ImfCompression.h); 10/11 are HTJ2K (OpenEXR 3.4)
COMPRESSION_NAMES = ("none", "rle", "zips", "zip", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab",
                     "htj2k256", "htj2k32")
#: scan lines per chunk of each compression (OpenEXR's ``getCompressionNumScanlines``)
LINES_PER_CHUNK = {"none": 1, "rle": 1, "zips": 1, "zip": 16, "piz": 32, "pxr24": 16, "b44": 32,
                   "b44a": 32, "dwaa": 32, "dwab": 256, "htj2k256": 256, "htj2k32": 32}

PIXEL_TYPES = {0: "uint", 1: "half", 2: "float"}
PIXEL_CODES = {name: code for code, name in PIXEL_TYPES.items()}
PIXEL_SIZE = {"uint": 4, "half": 2, "float": 4}
PIXEL_DTYPE = {"uint": np.dtype("<u4"), "half": np.dtype("<f2"), "float": np.dtype("<f4")}

PART_TYPES = ("scanlineimage", "tiledimage", "deepscanline", "deeptile")
DEEP_IMAGE_STATES = ("messy", "sorted", "non_overlapping", "tidy")
LEVEL_MODES = ("one", "mipmap", "ripmap")

#: OpenEXR rejects windows with coordinates beyond this (ImfHeader.cpp sanityCheck)
MAX_COORD = 1 << 30
#: header bytes we are willing to parse (real headers are kilobytes; previews can be larger)
MAX_HEADER_BYTES = 64 << 20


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
    round_up: bool = False  # level sizes round up (else down)
    chunk_count: int = 0
    chunk_offsets: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint64))
    #: name -> the value's bytes exactly as stored (what rgbaz.io.metadata carries to outputs
    #: and rgbaz.io.exrwrite copies a part's header from)
    raw_attributes: dict = field(default_factory=dict, repr=False)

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
    data_start: int = 0  # first byte after the headers and offset tables, where chunks may begin

    @property
    def multipart(self) -> bool:
        return bool(self.flags & FLAG_MULTIPART)


# --------------------------------------------------------------------------- primitives

def _printable(name: bytes) -> str:
    """A name from the file as one printable line (damaged files hold arbitrary bytes)."""
    text = name.decode("latin-1")
    if name.isascii() and text.isprintable():
        return text
    return "".join(ch if ch.isprintable() and ord(ch) < 127 else f"\\x{ord(ch):02x}"
                   for ch in text)


class _Reader:
    """A bounds-checked cursor over the file's bytes (``bytes`` or an ``mmap``)."""

    def __init__(self, buf, path: str, pos: int = 0):
        self.buf = buf
        self.path = path
        self.pos = pos
        self.end = len(buf)

    def fail(self, msg: str):
        raise InputError(f"damaged EXR file: {msg}", self.path)

    def take(self, n: int, what: str) -> bytes:
        if self.pos + n > self.end:
            self.fail(f"file ends inside {what} (truncated?)")
        b = self.buf[self.pos:self.pos + n]
        self.pos += n
        return b

    def cstring(self, limit: int, what: str) -> bytes:
        """A NUL-terminated string of at most ``limit`` bytes."""
        window = self.buf[self.pos:self.pos + limit + 1]
        i = window.find(b"\x00")
        if i < 0:
            self.fail(f"file ends inside {what} (truncated?)" if len(window) <= limit
                      else f"{what} longer than {limit} bytes")
        self.pos += i + 1
        return window[:i]


def _decode_chlist(r: _Reader, data: bytes, part: int) -> list:
    out, pos = [], 0
    while True:
        end = data.find(b"\x00", pos)
        if end < 0:
            r.fail(f"part {part}: channel list is not terminated")
        if end == pos:
            break
        name = data[pos:end]
        pos = end + 1
        if pos + 16 > len(data):
            r.fail(f"part {part}: channel list entry '{_printable(name)}' is cut short")
        ptype, linear, xs, ys = struct.unpack_from("<iB3xii", data, pos)
        pos += 16
        if ptype not in PIXEL_TYPES:
            r.fail(f"part {part}: channel '{_printable(name)}' has unknown pixel type {ptype}")
        if xs < 1 or ys < 1:
            r.fail(f"part {part}: channel '{_printable(name)}' has sampling {xs}x{ys} (must be >= 1)")
        out.append(Channel(name.decode("latin-1"), PIXEL_TYPES[ptype], xs, ys, bool(linear)))
    if not out:
        r.fail(f"part {part}: channel list is empty")
    if len({c.name for c in out}) != len(out):
        r.fail(f"part {part}: duplicate channel names")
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
        if typ == "v2d" and n == 16:
            return struct.unpack("<2d", data)
        if typ == "v3i" and n == 12:
            return struct.unpack("<3i", data)
        if typ == "v3f" and n == 12:
            return struct.unpack("<3f", data)
        if typ == "v3d" and n == 24:
            return struct.unpack("<3d", data)
        if typ == "m33f" and n == 36:
            return np.frombuffer(data, "<f4").astype(np.float64).reshape(3, 3)
        if typ == "m33d" and n == 72:
            return np.frombuffer(data, "<f8").reshape(3, 3).copy()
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
        if typ == "floatvector" and n % 4 == 0:
            return struct.unpack(f"<{n // 4}f", data)
        if typ == "timecode" and n == 8:  # (timeAndFlags, userData), SMPTE 12M packed
            return struct.unpack("<2I", data)
        if typ == "keycode" and n == 28:  # mfc code, film type, prefix, count, perf offset, perfs/frame, perfs/count
            return struct.unpack("<7i", data)
        if typ == "envmap" and n == 1:
            return data[0]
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

#: attributes every header has, with their types (OpenEXR "File Layout", required attributes)
REQUIRED = {"channels": "chlist", "compression": "compression", "dataWindow": "box2i",
            "displayWindow": "box2i", "lineOrder": "lineOrder"}


def _read_header(r: _Reader, index: int, long_names: bool) -> Part | None:
    """One header; None when it is the empty header that ends a multi-part list."""
    limit = 255 if long_names else 31
    raw: dict = {}
    types: dict = {}
    while True:
        if r.pos > MAX_HEADER_BYTES:
            r.fail(f"part {index}: header larger than {MAX_HEADER_BYTES >> 20} MiB")
        name = r.cstring(limit, f"part {index}: attribute name")
        if not name:
            if not raw:
                return None
            break
        n = _printable(name)
        typ = r.cstring(limit, f"part {index} attribute type of '{n}'").decode("latin-1")
        (size,) = struct.unpack("<i", r.take(4, "attribute size"))
        if size < 0 or r.pos + size > r.end:
            r.fail(f"part {index}: attribute '{n}' claims {size} bytes, beyond the end of the file")
        if r.pos + size > MAX_HEADER_BYTES:
            r.fail(f"part {index}: header larger than {MAX_HEADER_BYTES >> 20} MiB")
        key = name.decode("latin-1")
        raw[key] = r.take(size, f"attribute '{n}'")
        types[key] = typ
    return _interpret(r, index, raw, types)


def _window(r: _Reader, data: bytes, what: str, part: int) -> Window:
    if len(data) != 16:
        r.fail(f"part {part}: {what} has size {len(data)}, not 16")
    w = Window(*struct.unpack("<4i", data))
    if any(abs(v) > MAX_COORD for v in (w.x0, w.y0, w.x1, w.y1)):
        r.fail(f"part {part}: {what} {_box(w)} is out of range")
    if w.x1 < w.x0 - 1 or w.y1 < w.y0 - 1:
        r.fail(f"part {part}: {what} {_box(w)} has negative size")
    return w


def _box(w: Window) -> str:
    return f"({w.x0},{w.y0})-({w.x1},{w.y1})"


def _require_type(r: _Reader, index: int, name: str, typ: str, want: str):
    if typ != want:
        r.fail(f"part {index}: attribute '{name}' has type '{_printable(typ.encode('latin-1'))}', not '{want}'")


def _interpret(r: _Reader, index: int, raw: dict, types: dict) -> Part:
    """The structural attributes of one header, decoded and checked."""
    for name, typ in REQUIRED.items():
        if name not in raw:
            r.fail(f"part {index}: required attribute '{name}' is missing")
        _require_type(r, index, name, types[name], typ)
    channels = _decode_chlist(r, raw["channels"], index)
    comp = raw["compression"]
    if len(comp) != 1 or comp[0] >= len(COMPRESSION_NAMES):
        r.fail(f"part {index}: unknown compression {comp[0] if comp else '(empty)'}")
    lo = raw["lineOrder"]
    if len(lo) != 1 or lo[0] > 2:
        r.fail(f"part {index}: unknown line order")
    data_window = _window(r, raw["dataWindow"], "data window", index)
    display_window = _window(r, raw["displayWindow"], "display window", index)
    # OpenEXR's Header::sanityCheck: both windows hold at least one pixel
    for what, w in (("data window", data_window), ("display window", display_window)):
        if w.x1 < w.x0 or w.y1 < w.y0:
            r.fail(f"part {index}: {what} {_box(w)} is empty")
    storage = ""
    if "type" in raw:
        _require_type(r, index, "type", types["type"], "string")
        storage = raw["type"].rstrip(b"\0").decode("latin-1")  # NUL padding tolerated: the name is what counts
        if storage not in PART_TYPES:
            r.fail(f"part {index}: unknown part type '{_printable(raw['type'])}'")
    attrs = {name: _decode_value(types[name], data) for name, data in raw.items()}
    tile_size, level_mode, round_up = None, "one", False
    if "tiles" in raw:
        if types["tiles"] != "tiledesc" or len(raw["tiles"]) != 9:
            r.fail(f"part {index}: 'tiles' attribute is malformed")
        xs, ys, mode = struct.unpack("<IIB", raw["tiles"])
        if xs < 1 or ys < 1 or xs > MAX_COORD or ys > MAX_COORD:
            r.fail(f"part {index}: tile size {xs}x{ys} is invalid")
        if (mode & 0x0F) > 2 or (mode >> 4) > 1:
            r.fail(f"part {index}: unknown tile level or rounding mode")
        tile_size, level_mode, round_up = (xs, ys), LEVEL_MODES[mode & 0x0F], bool(mode >> 4)
        attrs["tiles"] = (xs, ys, level_mode, "up" if round_up else "down")
    chunk_count = 0
    if "chunkCount" in raw:
        if types["chunkCount"] != "int" or len(raw["chunkCount"]) != 4:
            r.fail(f"part {index}: 'chunkCount' attribute is malformed")
        chunk_count = attrs["chunkCount"]
        if chunk_count < 0:
            r.fail(f"part {index}: negative chunk count")
    return Part(index=index, attributes=attrs, attr_types=types, channels=channels,
                compression=COMPRESSION_NAMES[comp[0]], data_window=data_window,
                display_window=display_window, storage=storage, line_order=lo[0], tile_size=tile_size,
                level_mode=level_mode, round_up=round_up, chunk_count=chunk_count,
                raw_attributes={k: bytes(v) for k, v in raw.items()})


# --------------------------------------------------------------------------- chunk counts

def _round_log2(n: int, round_up: bool) -> int:
    """floor(log2 n), or ceil(log2 n) when rounding up, as OpenEXR's ``roundLog2``."""
    f = n.bit_length() - 1
    return f + 1 if round_up and n != 1 << f else f


def level_size(n: int, level: int, round_up: bool) -> int:
    """Pixels along one axis at a mip/rip level (OpenEXR ImfTiledMisc ``levelSize``)."""
    d = 1 << level
    return max(1, (n + d - 1) // d if round_up else n // d)


def expected_chunk_count(part: Part) -> int | None:
    """Chunks a part has by its geometry (OpenEXR ImfTiledMisc), None for deep scan lines.

    A deep scan-line part must state its ``chunkCount``; every other part's
    count follows from the data window and the lines per chunk or the tile
    grid and levels.

    >>> expected_chunk_count(parse_file("rgb_zip_40x23.exr").parts[0])  # doctest: +SKIP
    2
    """
    w, h = part.data_window.width, part.data_window.height
    if not part.tiled:
        lpc = part.lines_per_chunk
        return None if part.deep else (h + lpc - 1) // lpc
    (xs, ys), up = part.tile_size, part.round_up

    def tiles(n, size):
        return (n + size - 1) // size

    if part.level_mode == "one":
        return tiles(w, xs) * tiles(h, ys)
    if part.level_mode == "mipmap":  # x and y halve together
        nl = _round_log2(max(w, h), up) + 1
        return sum(tiles(level_size(w, lev, up), xs) * tiles(level_size(h, lev, up), ys) for lev in range(nl))
    nx, ny = _round_log2(w, up) + 1, _round_log2(h, up) + 1  # ripmap
    return (sum(tiles(level_size(w, lev, up), xs) for lev in range(nx))
            * sum(tiles(level_size(h, lev, up), ys) for lev in range(ny)))


# --------------------------------------------------------------------------- files

def parse(buf, path: str) -> ExrFile:
    """Parse the headers and offset tables of the EXR file held in ``buf`` (bytes or mmap)."""
    try:
        return _parse(buf, path)
    except (struct.error, ValueError, OverflowError) as e:  # a field no valid file can hold
        raise InputError(f"damaged EXR file: header cannot be parsed ({e})", path) from None


def _parse(buf, path: str) -> ExrFile:
    size = len(buf)
    head = buf[:8]
    if not head:
        raise InputError("is empty (0 bytes), not an OpenEXR file", path)
    if not MAGIC.startswith(head[:4]):
        raise InputError("not an OpenEXR file (bad magic number)", path)
    r = _Reader(buf, path, 8)
    if size < 8:
        r.fail("file ends inside the file header (truncated?)")
    (vfield,) = struct.unpack_from("<I", head, 4)
    version, flags = vfield & 0xFF, vfield & ~0xFF
    if version != 2:
        r.fail(f"unsupported file format version {version}")
    if flags & ~(FLAG_TILED | FLAG_LONG_NAMES | FLAG_NON_IMAGE | FLAG_MULTIPART):
        r.fail(f"unknown flags 0x{flags:x} in the version field")
    multipart = bool(flags & FLAG_MULTIPART)
    long_names = bool(flags & FLAG_LONG_NAMES)
    parts: list[Part] = []
    while True:
        p = _read_header(r, len(parts), long_names)
        if p is None:
            if not multipart or not parts:
                r.fail("empty header")
            break
        if not multipart and flags & FLAG_TILED:
            if p.tile_size is None:
                r.fail("tiled file without a 'tiles' attribute")
            p.storage = p.storage or "tiledimage"
        p.storage = p.storage or "scanlineimage"
        if p.tiled and p.tile_size is None:
            r.fail(f"part {p.index}: tiled part without a 'tiles' attribute")
        parts.append(p)
        if not multipart:
            break
        if len(parts) > 100000:
            r.fail("too many parts")
    for p in parts:
        if multipart or flags & FLAG_NON_IMAGE:
            if "chunkCount" not in p.attributes or "type" not in p.attributes:
                r.fail(f"part {p.index}: multi-part or deep file without 'chunkCount' and 'type'")
            if multipart and "name" not in p.attributes:
                r.fail(f"part {p.index}: part of a multi-part file without a name")
    for p in parts:
        want = expected_chunk_count(p)
        if "chunkCount" not in p.attributes:
            if want is None:
                r.fail(f"part {p.index}: chunk count unknown")
            p.chunk_count = want
        elif want is not None and p.chunk_count != want:
            r.fail(f"part {p.index}: chunk count {p.chunk_count} does not match the {want} chunks its windows need")
        n = p.chunk_count
        if r.pos + 8 * n > size:
            r.fail(f"part {p.index}: chunk offset table ({n} entries) runs past the end of the file")
        p.chunk_offsets = np.frombuffer(r.take(8 * n, "chunk offset table"), dtype="<u8")
    return ExrFile(path=path, size=size, version=version, flags=flags, parts=parts, data_start=r.pos)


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
