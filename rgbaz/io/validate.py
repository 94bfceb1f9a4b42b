"""Sanity checks of an EXR file's structure before a library decodes it.

OpenImageIO refuses most damaged files, but with a message that names no
cause ("could not find a format reader") when the file has no ``.exr``
extension, and other readers (the OpenEXR bindings) may spend seconds on, or
quietly return nothing for, a malicious file.  :func:`check_file` parses the
header(s) and chunk offset tables with :func:`rgbaz.io.exrheader.parse`
(magic, version, attributes, channel lists, windows, tiles, chunk counts:
see there) and then checks the chunks the tables point at, raising
:class:`~rgbaz.core.errors.InputError` with a precise reason:

* every table entry written and inside the file, after the tables;
* each chunk's leading fields plausible: part number, scan line inside the
  data window or tile coordinates and level that exist, data size within
  the file;
* for uncompressed chunks the exact data size; for uncompressed deep chunks
  a cumulative sample count table whose total agrees with the data size.

Reference: OpenEXR "File Layout" (openexr.com/en/latest/OpenEXRFileLayout.html).
It does not decode pixels: a file can pass and still have corrupt
compressed data, which the decoder then reports.

>>> check_file("beauty.exr")      # doctest: +SKIP
[Part(index=0, attributes={...}, ..., storage='scanlineimage', ...)]
"""
from __future__ import annotations

import mmap
import struct

import numpy as np

from ..core.errors import InputError, WorkError
from .exrheader import ExrFile, Part, level_size, parse


def check_file(path: str, display: str | None = None) -> list[Part]:
    """Check the structure of the EXR file at ``path``; raise InputError naming ``display`` (default ``path``).

    Returns the parsed part headers (:class:`rgbaz.io.exrheader.Part`).
    """
    shown = display or path
    try:
        fh = open(path, "rb")
    except OSError as e:
        raise InputError(f"cannot be opened: {e.strerror or e}", shown) from None
    with fh:
        try:
            # a map, not a read: the checks touch the headers and a few bytes of each chunk
            buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:  # mmap refuses empty files
            buf = b""
        except OSError as e:
            raise InputError(f"cannot be opened: {e.strerror or e}", shown) from None
        try:
            f = parse(buf, shown)
            _check_chunks(buf, f)
        except (struct.error, ValueError, OverflowError) as e:  # a field no valid file can hold
            raise InputError(f"damaged EXR file: chunk cannot be parsed ({e})", shown) from None
        finally:
            if isinstance(buf, mmap.mmap):
                buf.close()
    return f.parts


def is_complete(path: str) -> bool:
    """True when ``path`` is a complete, readable image: what ``--skip-existing`` may skip.

    An EXR name (``.exr`` or no extension) must pass :func:`check_file` (headers, offset tables and
    each chunk's leading fields inside the file: no pixel is decoded, so it stays cheap on a long
    shot); another format must be read back by OpenImageIO, as the atomic writer checks it.  A 0-byte
    or truncated file, a folder, a device or a FIFO is not complete (a symlink is followed).
    """
    import os
    import stat as st_

    try:
        st = os.stat(path)
    except OSError:
        return False
    if not st_.S_ISREG(st.st_mode) or st.st_size == 0:
        return False
    from .image import is_exr_path

    try:
        if is_exr_path(path):
            check_file(path)
        else:
            from .atomic import check_image
            check_image(path, path)
    except (InputError, WorkError):
        return False
    return True


def check_written(tmp: str, path: str) -> None:
    """A file rgbaz just wrote is complete: its headers parse and every chunk lies inside it
    (:class:`WorkError` naming the output ``path`` otherwise: a full disk truncates silently)."""
    try:
        check_file(tmp, path)
    except InputError as e:
        raise WorkError(f"cannot write: the written file is incomplete ({e.message}); is the disk full?",
                        path) from None


def _fail(f: ExrFile, msg: str):
    raise InputError(f"damaged EXR file: {msg}", f.path)


def _check_chunks(buf, f: ExrFile):
    for p in f.parts:
        offsets = p.chunk_offsets
        if offsets.size == 0:
            continue
        missing = offsets == 0
        if missing.any():
            _fail(f, f"part {p.index}: {int(missing.sum())} of {offsets.size} chunks were never written "
                     f"(incomplete file), the first is chunk {int(np.flatnonzero(missing)[0])}")
        bad = (offsets < f.data_start) | (offsets >= f.size)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            _fail(f, f"part {p.index}: chunk {k} offset {int(offsets[k])} is outside the file "
                     f"({int(bad.sum())} of {offsets.size} bad)")
        _check_part_chunks(buf, f, p)


def _tile_extent(p: Part, tx: int, ty: int, lx: int, ly: int) -> tuple[int, int] | None:
    """Pixel width and height of tile (tx, ty) at level (lx, ly); None when the tile does not exist."""
    (tsx, tsy), mode = p.tile_size, p.level_mode
    if mode == "one" and (lx or ly) or mode == "mipmap" and lx != ly:
        return None
    lw = level_size(p.data_window.width, lx, p.round_up)
    lh = level_size(p.data_window.height, ly, p.round_up)
    if tx * tsx >= lw or ty * tsy >= lh:
        return None
    return min(tsx, lw - tx * tsx), min(tsy, lh - ty * tsy)


def _check_part_chunks(buf, f: ExrFile, p: Part):
    """Each chunk's leading fields: part number, position in the window, and data size within the file.

    For uncompressed chunks the sizes are known exactly and are checked too
    (for deep chunks: the sample count table must be cumulative and agree
    with the sample data size).
    """
    dw = p.data_window
    width = dw.width
    deep, tiled, multipart = p.deep, p.tiled, f.multipart
    sample_bytes = sum(c.size for c in p.channels)
    subsampled = any(c.x_sampling != 1 or c.y_sampling != 1 for c in p.channels)
    raw = p.compression == "none" and not subsampled
    # [part number] then tile x, y, level x, level y or scan line y, then the data size (int32), or for
    # deep chunks the packed table, packed data and unpacked data sizes (uint64 each)
    lead = struct.Struct("<" + ("i" if multipart else "") + ("4i" if tiled else "i") + ("3q" if deep else "i"))
    need = lead.size
    lpc = p.lines_per_chunk
    where = f"part {p.index}: chunk"
    for k, off in enumerate(p.chunk_offsets.tolist()):
        if off + need > f.size:
            _fail(f, f"{where} {k} is cut off by the end of the file")
        fields = lead.unpack_from(buf, off)
        if multipart:
            if fields[0] != p.index:
                _fail(f, f"{where} {k} says it belongs to part {fields[0]}")
            fields = fields[1:]
        if tiled:
            tx, ty, lx, ly = fields[:4]
            extent = _tile_extent(p, tx, ty, lx, ly) if min(tx, ty, lx, ly) >= 0 and max(lx, ly) < 32 else None
            if extent is None:
                _fail(f, f"{where} {k} has invalid tile coordinates ({tx},{ty}) level ({lx},{ly})")
            pixels = extent[0] * extent[1]
            sizes = fields[4:]
        else:
            y = fields[0]
            if y < dw.y0 or y > dw.y1:
                _fail(f, f"{where} {k} starts at scanline {y}, outside the data window")
            pixels = width * (min(dw.y1, y + (1 if deep else lpc) - 1) - y + 1)
            sizes = fields[1:]
        if min(sizes) < 0:
            _fail(f, f"{where} {k} has a negative size")
        body = sizes[0] + sizes[1] if deep else sizes[0]
        if off + need + body > f.size:
            _fail(f, f"{where} {k} ({body} bytes) runs past the end of the file")
        if not raw:
            continue
        if not deep:
            if body != pixels * sample_bytes:
                _fail(f, f"{where} {k} holds {body} bytes, an uncompressed chunk needs {pixels * sample_bytes}")
            continue
        packed_table, packed_data, unpacked = sizes
        row = extent[0] if tiled else width
        # OpenEXR may store a full tile's table for the smaller tiles at the right/bottom edges
        sizes_ok = (4 * pixels,) + ((4 * p.tile_size[0] * p.tile_size[1],) if tiled else ())
        if packed_table not in sizes_ok:
            _fail(f, f"{where} {k}: sample count table of {packed_table} bytes for {pixels} pixels")
        # the table is cumulative along each scanline of the chunk, restarting at every line
        start = off + need
        table = np.frombuffer(buf[start:start + packed_table], dtype="<i4")[:pixels]
        table = table.reshape(-1, row).astype(np.int64)
        if table.size and (table[:, 0].min() < 0 or np.any(np.diff(table, axis=1) < 0)):
            _fail(f, f"{where} {k}: sample count table is not cumulative")
        total = int(table[:, -1].sum()) if table.size else 0
        if not (packed_data == unpacked == total * sample_bytes):
            _fail(f, f"{where} {k}: {total} samples need {total * sample_bytes} bytes, the chunk holds "
                     f"{packed_data} ({unpacked} unpacked)")
