"""OpenEXR files put together from their parts: the writing side of :mod:`rgbaz.io.exrheader`.

A part to be written is a :class:`PartBytes`: its header attributes and
its chunks, already encoded.  :func:`write_file` lays one part out as a
single-part file and several as a multi-part file ("OpenEXR File
Layout"): the version flags, each header ended by a NUL (and the list by
an empty header), one offset table per part, then the chunks, each
prefixed with its part number in a multi-part file.

Deep parts are encoded by :mod:`rgbaz.io.deep`.  Flat parts are encoded
by the OpenEXR library (every compression it has) into a single-part file
and taken apart again by :func:`part_from_file`, so a multi-part file can
hold flat and deep parts side by side, which the Python bindings cannot
write (their deep parts are one numpy object per pixel, and they refuse
the ``deepImageState`` attribute).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ..core.errors import UsageError
from . import exrheader as eh

#: attributes a multi-part file gives each part itself (``name``, ``view``) or needs in every
#: part's header (``type``, ``chunkCount``): never copied from a single-part source
_PART_OWN = ("name", "type", "chunkCount", "view")
#: attributes OpenEXR requires to agree between the parts of one file (ImfMultiPartInputFile
#: rejects a file whose parts differ in one of them)
SHARED = ("displayWindow", "pixelAspectRatio", "timeCode", "chromaticities")


def attribute(name: str, typ: str, data: bytes) -> bytes:
    """One header attribute: ``name\\0 type\\0 int32 size value``."""
    return name.encode("latin-1") + b"\0" + typ.encode("latin-1") + b"\0" + struct.pack("<i", len(data)) + data


def string_attribute(name: str, value: str) -> bytes:
    return attribute(name, "string", value.encode("utf-8"))


@dataclass
class PartBytes:
    """One encoded part: its header attributes (without the NUL that ends the header) and its
    chunks in offset-table order (without the part number a multi-part file adds)."""

    header: bytes
    chunks: list
    storage: str  # "scanlineimage" | "tiledimage" | "deepscanline" | "deeptile"
    long_names: bool = False
    #: the raw values of the attributes in :data:`SHARED` this part has
    shared: dict | None = None

    @property
    def deep(self) -> bool:
        return self.storage.startswith("deep")


def version_field(parts: list[PartBytes]) -> int:
    """Version 2 and the flags of a file holding ``parts`` (OpenEXR's
    ``Header::writeMagicNumberAndVersionField``): single-part tiled only for a flat tiled part,
    multi-part for two or more, non-image when any part is deep."""
    flags = 0
    if len(parts) == 1:
        if parts[0].storage == "tiledimage":
            flags |= eh.FLAG_TILED
    else:
        flags |= eh.FLAG_MULTIPART
    if any(p.long_names for p in parts):
        flags |= eh.FLAG_LONG_NAMES
    if any(p.deep for p in parts):
        flags |= eh.FLAG_NON_IMAGE
    return 2 | flags


def check_shared(parts: list[PartBytes], path: str) -> None:
    """UsageError when the parts disagree in an attribute OpenEXR needs them to share."""
    first = parts[0].shared or {}
    for k, p in enumerate(parts[1:], 1):
        mine = p.shared or {}
        for name in SHARED:
            if first.get(name) != mine.get(name):
                raise UsageError(f"the parts of a multi-part EXR must have the same {name}; part {k} "
                                 f"differs from part 0", path)


def write_file(path: str, parts: list[PartBytes]) -> None:
    """Write ``parts`` to ``path`` (one part: a single-part file; more: a multi-part file)."""
    multi = len(parts) > 1
    head = bytearray(eh.MAGIC + struct.pack("<I", version_field(parts)))
    for p in parts:
        head += p.header + b"\0"
    if multi:
        head += b"\0"
    prefix = 4 if multi else 0
    pos = len(head) + 8 * sum(len(p.chunks) for p in parts)
    tables = []
    for p in parts:
        sizes = np.array([prefix + len(c) for c in p.chunks], np.int64)
        starts = pos + np.concatenate(([0], np.cumsum(sizes[:-1]))) if sizes.size else sizes
        tables.append(starts.astype("<u8").tobytes())
        pos += int(sizes.sum())
    with open(path, "wb") as fh:
        fh.write(head)
        for t in tables:
            fh.write(t)
        for i, p in enumerate(parts):
            number = struct.pack("<i", i)
            for c in p.chunks:
                if multi:
                    fh.write(number)
                fh.write(c)


def _chunk_length(buf, off: int, storage: str, path: str) -> int:
    """Bytes of the chunk at ``off`` of a single-part file (its header fields and data)."""
    if storage == "scanlineimage":
        (size,) = struct.unpack_from("<i", buf, off + 4)
        n = 8 + size
    elif storage == "tiledimage":
        (size,) = struct.unpack_from("<i", buf, off + 16)
        n = 20 + size
    else:
        head = 4 if storage == "deepscanline" else 16
        tsize, dsize, _ = struct.unpack_from("<QQQ", buf, off + head)
        n = head + 24 + tsize + dsize
    if off + n > len(buf) or n < 0:
        raise UsageError("a part to be copied runs past the end of its file", path)
    return n


def part_from_file(buf: bytes, path: str, *, name: str | None = None, view: str | None = None) -> PartBytes:
    """The part of the single-part file ``buf`` as a :class:`PartBytes`, its header given ``name``,
    ``view``, ``type`` and ``chunkCount`` (what a part of a multi-part file must say)."""
    f = eh.parse(buf, path)
    if len(f.parts) != 1:
        raise UsageError("only a single-part file can become a part of another file", path)
    p = f.parts[0]
    hdr = bytearray()
    for key, data in p.raw_attributes.items():
        if key not in _PART_OWN:
            hdr += attribute(key, p.attr_types[key], data)
    hdr += string_attribute("type", p.storage)
    hdr += attribute("chunkCount", "int", struct.pack("<i", p.chunk_count))
    if name is not None:
        hdr += string_attribute("name", name)
    if view is not None:
        hdr += string_attribute("view", view)
    chunks = [bytes(buf[off:off + _chunk_length(buf, off, p.storage, path)])
              for off in p.chunk_offsets.tolist()]
    long_names = bool(f.flags & eh.FLAG_LONG_NAMES)  # names of attributes and channels, not values
    shared = {k: bytes(v) for k, v in p.raw_attributes.items() if k in SHARED}
    return PartBytes(bytes(hdr), chunks, p.storage, long_names, shared)


def check_tile(tile, path: str = "") -> tuple[int, int] | None:
    """``tile`` as ``(width, height)``, None for scan lines; UsageError unless both are 1 .. 2^30."""
    if tile is None:
        return None
    try:
        tw, th = (int(v) for v in tile)
    except (TypeError, ValueError):
        raise UsageError(f"tile size must be two whole numbers WIDTH,HEIGHT, not {tile!r}", path) from None
    if not (1 <= tw <= eh.MAX_COORD and 1 <= th <= eh.MAX_COORD):
        raise UsageError(f"tile size {tw}x{th} is not valid (each side 1 .. 2^30 pixels)", path)
    return tw, th
