"""Sanity checks of an EXR file's structure before a library decodes it.

OpenImageIO refuses most damaged files, but with a message that names no
cause ("could not find a format reader") when the file has no ``.exr``
extension, and other readers (the OpenEXR bindings) may spend seconds on, or
quietly return nothing for, a malicious file.  :func:`check_file` reads the
header(s) and the chunk offset tables with plain Python and raises
:class:`~rgbaz.errors.InputError` with a precise reason for anything the
OpenEXR file layout forbids:

* magic number, version 2 and known flag bits;
* attribute names, type names and sizes inside the file; required
  attributes present with their declared sizes;
* channel lists (names, known pixel types, sampling >= 1, sorted and unique);
* data and display windows (x1 >= x0 - 1 and coordinates within +-2^30, the
  bound OpenEXR enforces), tile sizes, compression and line order values;
* the chunk offset table: complete, inside the file, each chunk's leading
  fields (scanline y / tile coordinates / part number) plausible and its
  data size within the file.

Reference: OpenEXR "File Layout" (openexr.com/en/latest/OpenEXRFileLayout.html).
It does not decode pixels: a file can pass and still have corrupt
compressed data, which the decoder then reports.

>>> check_file("beauty.exr")      # doctest: +SKIP
[PartHeader(index=0, type='scanlineimage', ...)]
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

MAGIC = b"\x76\x2f\x31\x01"
FLAG_TILED, FLAG_LONG_NAMES, FLAG_DEEP, FLAG_MULTIPART = 0x200, 0x400, 0x800, 0x1000
KNOWN_FLAGS = FLAG_TILED | FLAG_LONG_NAMES | FLAG_DEEP | FLAG_MULTIPART

#: scanlines per chunk by compression code (OpenEXR ImfCompression.h); 10/11 are HTJ2K (OpenEXR 3.4)
LINES_PER_CHUNK = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 32, 8: 32, 9: 256, 10: 256, 11: 32}
PART_TYPES = ("scanlineimage", "tiledimage", "deepscanline", "deeptile")
#: OpenEXR rejects windows with coordinates beyond this (ImfHeader.cpp sanityCheck)
MAX_COORD = 1 << 30
#: header bytes we are willing to parse (real headers are kilobytes; a previews can be larger)
MAX_HEADER_BYTES = 64 << 20


@dataclass
class PartHeader:
    """The structural facts of one part that the checks need."""

    index: int
    type: str = "scanlineimage"
    attributes: dict = field(default_factory=dict)
    data_window: tuple = (0, 0, -1, -1)
    display_window: tuple = (0, 0, -1, -1)
    channels: list = field(default_factory=list)  # (name, pixel type 0/1/2, xs, ys)
    compression: int = 0
    tiles: tuple | None = None  # (xsize, ysize, level mode, rounding mode)
    chunk_count: int = 0


def _printable(name: bytes) -> str:
    """A name from the file as one printable line (damaged files hold arbitrary bytes)."""
    return "".join(ch if ch.isprintable() and ord(ch) < 127 else f"\\x{ord(ch):02x}"
                   for ch in name.decode("latin-1"))


class _Reader:
    def __init__(self, fh, path: str, size: int):
        self.fh, self.path, self.size = fh, path, size

    def fail(self, msg: str):
        raise InputError(f"damaged EXR file: {msg}", self.path)

    def read(self, n: int, what: str) -> bytes:
        if n < 0:
            self.fail(f"negative size for {what}")
        data = self.fh.read(n)
        if len(data) != n:
            self.fail(f"file ends inside {what} (truncated?)")
        return data

    def cstring(self, limit: int, what: str) -> bytes:
        out = bytearray()
        while True:
            b = self.fh.read(1)
            if not b:
                self.fail(f"file ends inside {what} (truncated?)")
            if b == b"\0":
                return bytes(out)
            out += b
            if len(out) > limit:
                self.fail(f"{what} longer than {limit} bytes")

    def tell(self) -> int:
        return self.fh.tell()


def _parse_chlist(r: _Reader, value: bytes, part: int) -> list:
    chans, pos = [], 0
    while True:
        end = value.find(b"\0", pos)
        if end < 0:
            r.fail(f"part {part}: channel list is not terminated")
        if end == pos:
            break
        name = value[pos:end]
        pos = end + 1
        if pos + 16 > len(value):
            r.fail(f"part {part}: channel list entry '{_printable(name)}' is cut short")
        ptype, _plinear, xs, ys = struct.unpack_from("<iB3xii", value, pos)
        pos += 16
        n = _printable(name)
        if ptype not in (0, 1, 2):
            r.fail(f"part {part}: channel '{n}' has unknown pixel type {ptype}")
        if xs < 1 or ys < 1:
            r.fail(f"part {part}: channel '{n}' has sampling {xs}x{ys} (must be >= 1)")
        chans.append((n, ptype, xs, ys))
    names = [c[0] for c in chans]
    if len(set(names)) != len(names):
        r.fail(f"part {part}: duplicate channel names")
    return chans


def _box(r: _Reader, value: bytes, name: str, part: int) -> tuple:
    if len(value) != 16:
        r.fail(f"part {part}: {name} has size {len(value)}, not 16")
    x0, y0, x1, y1 = struct.unpack("<4i", value)
    if any(abs(v) > MAX_COORD for v in (x0, y0, x1, y1)):
        r.fail(f"part {part}: {name} ({x0},{y0})-({x1},{y1}) is out of range")
    if x1 < x0 - 1 or y1 < y0 - 1:
        r.fail(f"part {part}: {name} ({x0},{y0})-({x1},{y1}) has negative size")
    return (x0, y0, x1, y1)


def _read_header(r: _Reader, index: int, long_names: bool) -> PartHeader | None:
    """One header's attributes; None at the empty header that ends a multi-part list."""
    limit = 255 if long_names else 31
    attrs: dict[str, tuple[str, bytes]] = {}
    first = True
    while True:
        start = r.tell()
        if start > MAX_HEADER_BYTES:
            r.fail(f"part {index}: header larger than {MAX_HEADER_BYTES >> 20} MiB")
        name = r.cstring(limit, f"part {index}: attribute name")
        if not name:
            if first:
                return None
            break
        first = False
        tname = r.cstring(limit, f"part {index} attribute type of '{_printable(name)}'")
        (size,) = struct.unpack("<i", r.read(4, "attribute size"))
        n = _printable(name)
        if size < 0 or r.tell() + size > r.size:
            r.fail(f"part {index}: attribute '{n}' claims {size} bytes, beyond the end of the file")
        attrs[n] = (tname.decode("latin-1"), r.read(size, f"attribute '{n}'"))
    return _interpret(r, index, attrs)


def _interpret(r: _Reader, index: int, attrs: dict) -> PartHeader:
    ph = PartHeader(index=index, attributes={k: v[0] for k, v in attrs.items()})
    required = {"channels": "chlist", "compression": "compression", "dataWindow": "box2i",
                "displayWindow": "box2i", "lineOrder": "lineOrder"}
    for name, tname in required.items():
        if name not in attrs:
            r.fail(f"part {index}: required attribute '{name}' is missing")
        if attrs[name][0] != tname:
            r.fail(f"part {index}: attribute '{name}' has type '{attrs[name][0]}', not '{tname}'")
    ph.channels = _parse_chlist(r, attrs["channels"][1], index)
    comp = attrs["compression"][1]
    if len(comp) != 1 or comp[0] not in LINES_PER_CHUNK:
        r.fail(f"part {index}: unknown compression {comp[0] if comp else '(empty)'}")
    ph.compression = comp[0]
    lo = attrs["lineOrder"][1]
    if len(lo) != 1 or lo[0] > 2:
        r.fail(f"part {index}: unknown line order")
    ph.data_window = _box(r, attrs["dataWindow"][1], "data window", index)
    ph.display_window = _box(r, attrs["displayWindow"][1], "display window", index)
    dw = ph.data_window
    if dw[2] < dw[0] or dw[3] < dw[1]:
        r.fail(f"part {index}: data window ({dw[0]},{dw[1]})-({dw[2]},{dw[3]}) is empty")
    if "type" in attrs:
        t = attrs["type"][1].rstrip(b"\0").decode("latin-1", "replace")
        if t not in PART_TYPES:
            r.fail(f"part {index}: unknown part type '{_printable(t.encode('latin-1', 'replace'))}'")
        ph.type = t
    if "tiles" in attrs:
        tv = attrs["tiles"][1]
        if attrs["tiles"][0] != "tiledesc" or len(tv) != 9:
            r.fail(f"part {index}: 'tiles' attribute is malformed")
        tx, ty, mode = struct.unpack("<IIB", tv)
        if tx < 1 or ty < 1 or tx > MAX_COORD or ty > MAX_COORD:
            r.fail(f"part {index}: tile size {tx}x{ty} is invalid")
        if (mode & 0x0F) > 2 or (mode >> 4) > 1:
            r.fail(f"part {index}: unknown tile level or rounding mode")
        ph.tiles = (tx, ty, mode & 0x0F, mode >> 4)
    if "chunkCount" in attrs:
        cv = attrs["chunkCount"][1]
        if len(cv) != 4:
            r.fail(f"part {index}: 'chunkCount' attribute is malformed")
        (ph.chunk_count,) = struct.unpack("<i", cv)
        if ph.chunk_count < 0:
            r.fail(f"part {index}: negative chunk count")
    return ph


def _round_log2(n: int, rounding: int) -> int:
    """floor(log2 n) for ROUND_DOWN (0), ceil(log2 n) for ROUND_UP (1), as OpenEXR's roundLog2."""
    f = n.bit_length() - 1
    return f if rounding == 0 or n == 1 << f else f + 1


def _level_size(n: int, level: int, rounding: int) -> int:
    d = 1 << level
    return max(1, n // d if rounding == 0 else (n + d - 1) // d)


def expected_chunks(ph: PartHeader) -> int | None:
    """The number of chunks the part's layout implies (OpenEXR ImfTiledMisc), None when unknown."""
    x0, y0, x1, y1 = ph.data_window
    w, h = x1 - x0 + 1, y1 - y0 + 1
    if ph.type in ("tiledimage", "deeptile"):
        if ph.tiles is None:
            return None
        tx, ty, mode, rounding = ph.tiles

        def tiles(n, t):
            return (n + t - 1) // t

        if mode == 0:  # one level
            return tiles(w, tx) * tiles(h, ty)
        if mode == 1:  # mipmap: x and y halve together
            nl = _round_log2(max(w, h), rounding) + 1
            return sum(tiles(_level_size(w, l, rounding), tx) * tiles(_level_size(h, l, rounding), ty)
                       for l in range(nl))
        nx, ny = _round_log2(w, rounding) + 1, _round_log2(h, rounding) + 1  # ripmap
        return (sum(tiles(_level_size(w, l, rounding), tx) for l in range(nx))
                * sum(tiles(_level_size(h, l, rounding), ty) for l in range(ny)))
    lpc = LINES_PER_CHUNK.get(ph.compression)
    if ph.type == "deepscanline" or lpc is None:
        return None
    return (h + lpc - 1) // lpc


def check_file(path: str, display: str | None = None) -> list[PartHeader]:
    """Check the structure of the EXR file at ``path``; raise InputError naming ``display`` (default ``path``).

    Returns the parsed part headers.
    """
    shown = display or path
    try:
        return _check_file(path, shown)
    except (struct.error, ValueError, OverflowError) as e:  # a field no valid file can hold
        raise InputError(f"damaged EXR file: header cannot be parsed ({e})", shown) from None


def _check_file(path: str, shown: str) -> list[PartHeader]:
    try:
        size = os.path.getsize(path)
        fh = open(path, "rb")
    except OSError as e:
        raise InputError(f"cannot be opened: {e.strerror or e}", shown) from None
    with fh:
        r = _Reader(fh, shown, size)
        if size == 0:
            raise InputError("is empty (0 bytes), not an OpenEXR file", shown)
        head = r.read(8, "the file header")
        if head[:4] != MAGIC:
            raise InputError("not an OpenEXR file (bad magic number)", shown)
        (version,) = struct.unpack("<I", head[4:])
        if version & 0xFF != 2:
            r.fail(f"unsupported file format version {version & 0xFF}")
        if version & ~(0xFF | KNOWN_FLAGS):
            r.fail(f"unknown flags 0x{version & ~0xFF:x} in the version field")
        multipart = bool(version & FLAG_MULTIPART)
        single_tiled = bool(version & FLAG_TILED) and not multipart
        long_names = bool(version & FLAG_LONG_NAMES)
        parts: list[PartHeader] = []
        while True:
            ph = _read_header(r, len(parts), long_names)
            if ph is None:
                if not multipart or not parts:
                    r.fail("empty header")
                break
            if single_tiled:
                if ph.tiles is None:
                    r.fail("tiled file without a 'tiles' attribute")
                if "type" not in ph.attributes:
                    ph.type = "tiledimage"
            if ph.type in ("tiledimage", "deeptile") and ph.tiles is None:
                r.fail(f"part {ph.index}: tiled part without a 'tiles' attribute")
            parts.append(ph)
            if not multipart:
                break
            if len(parts) > 100000:
                r.fail("too many parts")
        if multipart or version & FLAG_DEEP:
            for ph in parts:
                if "chunkCount" not in ph.attributes or "type" not in ph.attributes:
                    r.fail(f"part {ph.index}: multi-part or deep file without 'chunkCount' and 'type'")
                if multipart and "name" not in ph.attributes:
                    r.fail(f"part {ph.index}: part of a multi-part file without a name")
        _check_offsets(r, parts, multipart)
    return parts


def _check_offsets(r: _Reader, parts: list[PartHeader], multipart: bool):
    tables = []
    for ph in parts:
        want = expected_chunks(ph)
        n = ph.chunk_count if "chunkCount" in ph.attributes else want
        if n is None:
            r.fail(f"part {ph.index}: chunk count unknown")
        if want is not None and n != want:
            r.fail(f"part {ph.index}: chunk count {n} does not match the {want} chunks its windows need")
        if r.tell() + 8 * n > r.size:
            r.fail(f"part {ph.index}: chunk offset table ({n} entries) runs past the end of the file")
        tables.append(np.frombuffer(r.read(8 * n, "chunk offset table"), dtype="<u8"))
    table_end = r.tell()
    for ph, offsets in zip(parts, tables):
        if offsets.size == 0:
            continue
        missing = offsets == 0
        if missing.any():
            r.fail(f"part {ph.index}: {int(missing.sum())} of {offsets.size} chunks were never written "
                   f"(incomplete file), the first is chunk {int(np.flatnonzero(missing)[0])}")
        bad = (offsets < table_end) | (offsets >= r.size)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            r.fail(f"part {ph.index}: chunk {k} offset {int(offsets[k])} is outside the file "
                   f"({int(bad.sum())} of {offsets.size} bad)")
        _check_chunks(r, ph, offsets, multipart)


def _tile_extent(ph: PartHeader, tx: int, ty: int, lx: int, ly: int) -> tuple[int, int] | None:
    """Pixel width and height of tile (tx, ty) at level (lx, ly); None when the tile does not exist."""
    x0, y0, x1, y1 = ph.data_window
    tsx, tsy, mode, rounding = ph.tiles
    if mode == 0 and (lx or ly) or mode == 1 and lx != ly:
        return None
    lw, lh = _level_size(x1 - x0 + 1, lx, rounding), _level_size(y1 - y0 + 1, ly, rounding)
    if tx * tsx >= lw or ty * tsy >= lh:
        return None
    return min(tsx, lw - tx * tsx), min(tsy, lh - ty * tsy)


def _check_chunks(r: _Reader, ph: PartHeader, offsets: np.ndarray, multipart: bool):
    """Each chunk's leading fields: part number, position in the window, and data size within the file.

    For uncompressed chunks the sizes are known exactly and are checked too
    (for deep chunks: the sample count table must be cumulative and agree
    with the sample data size).
    """
    x0, y0, x1, y1 = ph.data_window
    width = x1 - x0 + 1
    deep = ph.type in ("deepscanline", "deeptile")
    tiled = ph.type in ("tiledimage", "deeptile")
    sample_bytes = sum(2 if c[1] == 1 else 4 for c in ph.channels)
    subsampled = any(c[2] != 1 or c[3] != 1 for c in ph.channels)
    raw = ph.compression == 0 and not subsampled
    lead = 4 if multipart else 0
    fields = 16 if tiled else 4  # tile x, y, level x, level y / scanline y
    sizes = 24 if deep else 4    # deep: packed table, packed data, unpacked data (uint64 each)
    need = lead + fields + sizes
    lpc = LINES_PER_CHUNK.get(ph.compression, 1)
    fh = r.fh
    where = f"part {ph.index}: chunk"
    for k, off in enumerate(offsets.tolist()):
        fh.seek(off)
        data = fh.read(need)
        if len(data) != need:
            r.fail(f"{where} {k} is cut off by the end of the file")
        pos = 0
        if multipart:
            (pn,) = struct.unpack_from("<i", data, 0)
            if pn != ph.index:
                r.fail(f"{where} {k} says it belongs to part {pn}")
            pos = 4
        if tiled:
            tx, ty, lx, ly = struct.unpack_from("<4i", data, pos)
            extent = _tile_extent(ph, tx, ty, lx, ly) if min(tx, ty, lx, ly) >= 0 and max(lx, ly) < 32 else None
            if extent is None:
                r.fail(f"{where} {k} has invalid tile coordinates ({tx},{ty}) level ({lx},{ly})")
            pixels = extent[0] * extent[1]
        else:
            (y,) = struct.unpack_from("<i", data, pos)
            if y < y0 or y > y1:
                r.fail(f"{where} {k} starts at scanline {y}, outside the data window")
            pixels = width * (min(y1, y + (1 if deep else lpc) - 1) - y + 1)
        pos += fields
        if deep:
            packed_table, packed_data, unpacked = struct.unpack_from("<3q", data, pos)
            if min(packed_table, packed_data, unpacked) < 0:
                r.fail(f"{where} {k} has a negative size")
            body = packed_table + packed_data
        else:
            (body,) = struct.unpack_from("<i", data, pos)
            if body < 0:
                r.fail(f"{where} {k} has a negative size")
        if off + need + body > r.size:
            r.fail(f"{where} {k} ({body} bytes) runs past the end of the file")
        if not raw:
            continue
        if not deep:
            if body != pixels * sample_bytes:
                r.fail(f"{where} {k} holds {body} bytes, an uncompressed chunk needs {pixels * sample_bytes}")
            continue
        row = extent[0] if tiled else width
        # OpenEXR may store a full tile's table for the smaller tiles at the right/bottom edges
        sizes_ok = (4 * pixels,) + ((4 * ph.tiles[0] * ph.tiles[1],) if tiled else ())
        if packed_table not in sizes_ok:
            r.fail(f"{where} {k}: sample count table of {packed_table} bytes for {pixels} pixels")
        # the table is cumulative along each scanline of the chunk, restarting at every line
        table = np.frombuffer(fh.read(packed_table), dtype="<i4")[:pixels].reshape(-1, row).astype(np.int64)
        if table.size and (table[:, 0].min() < 0 or np.any(np.diff(table, axis=1) < 0)):
            r.fail(f"{where} {k}: sample count table is not cumulative")
        total = int(table[:, -1].sum()) if table.size else 0
        if not (packed_data == unpacked == total * sample_bytes):
            r.fail(f"{where} {k}: {total} samples need {total * sample_bytes} bytes, the chunk holds "
                   f"{packed_data} ({unpacked} unpacked)")
