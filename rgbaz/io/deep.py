"""Reading and writing deep EXR parts directly from the file's chunks.

The OpenEXR Python bindings hand back one numpy object per pixel, which
costs more than the decoding itself.  Deep data may only use NONE, RLE,
ZIPS or ZIP compression ("OpenEXR File Layout"; the library refuses the
others), all of which are zlib (standard library) or a byte-level run
length code plus OpenEXR's byte predictor and interleave.  So this module
parses the header and chunk offset table itself (:mod:`rgbaz.io.exrheader`),
inflates every chunk with zlib (on a few threads: zlib releases the GIL),
and scatters the samples into the flat :class:`~rgbaz.core.model.DeepLayer`
layout with the kernels of :mod:`rgbaz.kernels.deep`: no per-pixel Python
objects.  A numpy-only decoder does the same without numba
(``read_deep(..., engine="numpy")``), and :func:`read_deep_counts` uses it,
so counting samples never starts numba.

Chunk layout of a deep part (scan lines; tiles have ``tx ty lx ly``
instead of ``y``)::

    [int32 part]  int32 y  uint64 packed_count_table  uint64 packed_data  uint64 unpacked_data
    count table: per line, per pixel, int32 running count of samples (restarting each line)
    sample data: per line, per channel (names sorted), that line's samples

A table or data block whose packed size equals its unpacked size is
stored uncompressed.  Every offset, size and count is checked against the
file before it is used: a damaged file raises :class:`InputError`, it
never reads out of bounds, allocates unbounded memory or loops forever.

Anything valid but unusual (mip-mapped deep tiles, sub-sampled channels)
is read through the OpenEXR bindings instead.  :func:`read_deep_values`
decodes counts and raw channel values with numpy alone (``rgbaz info``).

Writing (:func:`write_deep`, :func:`deep_part`) encodes scan-line or tiled
parts chunk by chunk on a few threads; :mod:`rgbaz.io.exrwrite` lays them
out as a single- or multi-part file.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError, UsageError, WorkError
from ..core.formats import DEEP_READ_COMPRESSIONS, DEEP_WRITE_COMPRESSIONS
from ..core.limits import check_samples, check_window
from ..core.model import COLOUR, DeepLayer, Window
from ..core.threads import configure_threads, configured_threads
from . import exrheader as eh
from .atomic import atomic_write
from .channels import ChannelPlan, carried_channels, fill_colour, plan_channels
from .exrwrite import SHARED, PartBytes, attribute, check_tile, write_file
from .image import require_exr
from .metadata import (REQUIRED_VIEWING, layer_attributes, merge_source, needs_long_names, output_records,
                       selected_view)
from .paths import local_path, split_spec
from .validate import check_written

#: zlib never expands data by more than ~1032:1; a chunk claiming more is damaged
MAX_INFLATE_RATIO = 1100


def _pool(threads: int):
    """A pool of ``threads`` threads for zlib, which releases the GIL.

    concurrent.futures (with logging and queue) and the kernels are imported
    where they are used, not with the module: ``rgbaz info`` imports
    :mod:`rgbaz.io` and needs neither.
    """
    from concurrent.futures import ThreadPoolExecutor

    return ThreadPoolExecutor(threads)


# --------------------------------------------------------------------------- byte codecs

def undo_predictor_interleave(t: np.ndarray) -> np.ndarray:
    """Invert OpenEXR's ZIP/RLE preprocessing of one block (a new uint8 array).

    The encoder splits the bytes into even- and odd-indexed halves (first
    half = bytes 0, 2, 4, ...), then stores ``d[i] = t[i] - t[i-1] + 128``
    (mod 256).  Decoding is a running sum mod 256 and a re-interleave.

    >>> undo_predictor_interleave(np.array([1, 129, 129, 129], np.uint8)).tolist()
    [1, 3, 2, 4]
    """
    n = t.size
    d = t.copy()
    if n > 1:
        d[1:] += np.uint8(128)  # -128 == +128 (mod 256)
    np.cumsum(d, dtype=np.uint8, out=d)
    out = np.empty(n, np.uint8)
    half = (n + 1) // 2
    out[0::2] = d[:half]
    out[1::2] = d[half:]
    return out


def apply_predictor_interleave(raw: np.ndarray) -> np.ndarray:
    """The encoder side of :func:`undo_predictor_interleave` (:func:`rgbaz.io.exrencode.predict`)."""
    from .exrencode import predict

    return predict(np.ascontiguousarray(raw).view(np.uint8).ravel())


def rle_decode(src: bytes, expected, path: str) -> np.ndarray:
    """OpenEXR run-length decoding: a signed count byte ``c``; ``c < 0`` copies
    ``-c`` literal bytes, ``c >= 0`` repeats the next byte ``c + 1`` times."""
    sizes = expected if isinstance(expected, tuple) else (expected,)
    expected = max(sizes)
    out = bytearray(expected)
    i, o, n = 0, 0, len(src)
    while i < n:
        c = src[i]
        if c > 127:
            count = 256 - c
            if i + 1 + count > n or o + count > expected:
                raise InputError("damaged RLE data", path)
            out[o:o + count] = src[i + 1:i + 1 + count]
            i += 1 + count
        else:
            count = c + 1
            if i + 1 >= n or o + count > expected:
                raise InputError("damaged RLE data", path)
            out[o:o + count] = bytes((src[i + 1],)) * count
            i += 2
        o += count
    if o not in sizes:
        raise InputError("damaged RLE data (short block)", path)
    return np.frombuffer(bytes(out[:o]), np.uint8)


def _inflate(data, expected: tuple, path: str) -> bytes:
    d = zlib.decompressobj()
    try:
        out = d.decompress(data, max(expected))
    except zlib.error as e:
        raise InputError(f"damaged compressed data ({e})", path) from None
    if len(out) not in expected:
        raise InputError(f"damaged compressed data ({len(out)} bytes where {max(expected)} were expected)", path)
    return out


def decode_block(data, expected, compression: str, path: str) -> np.ndarray:
    """One packed block (count table or sample data) -> its raw bytes as uint8.

    ``expected`` is the unpacked size, or a tuple of the sizes allowed (deep
    tiles at the image edge store a count table of either the clipped or the
    full tile size).
    """
    sizes = expected if isinstance(expected, tuple) else (expected,)
    if len(data) in sizes:
        return np.frombuffer(data, np.uint8)
    if len(data) > max(sizes) or compression == "none":
        raise InputError(f"damaged chunk: packed size {len(data)} does not fit unpacked size {max(sizes)}", path)
    if max(sizes) > MAX_INFLATE_RATIO * len(data) + 4096:
        raise InputError(f"damaged chunk: {len(data)} bytes cannot unpack to {max(sizes)}", path)
    if compression in ("zip", "zips"):
        t = np.frombuffer(_inflate(data, sizes, path), np.uint8)
    elif compression == "rle":
        t = rle_decode(bytes(data), sizes, path)
    else:  # pragma: no cover - filtered before
        raise InputError(f"compression '{compression}' is not allowed for deep data", path)
    return undo_predictor_interleave(t)


def encode_block(raw: np.ndarray, compression: str, level: int | None = None) -> bytes:
    """Pack one block as the flat encoder does (:func:`rgbaz.io.exrencode.pack`: libdeflate, a
    vectorised RLE); the raw bytes when packing does not make it smaller."""
    from .exrencode import compression_level, pack

    return bytes(pack(raw, compression, compression_level(level)))


# --------------------------------------------------------------------------- part choice

def _choose_part(f: eh.ExrFile, path: str, name: str | None) -> tuple[eh.Part, str]:
    """Part by name, else the first deep part of that view, else channel prefix, like
    :func:`rgbaz.io.exr.choose_part`."""
    if name is None:
        return f.parts[0], ""
    for p in f.parts:
        if p.name == name:
            return p, ""
    views = f.parts[0].attributes.get("multiView") if len(f.parts) == 1 else None
    if isinstance(views, list) and views[:1] == [name]:  # the default view: the unprefixed channels
        return f.parts[0], ""
    if len(f.parts) > 1:
        in_view = [p for p in f.parts if p.attributes.get("view") == name]
        if in_view:
            return next((p for p in in_view if p.deep), in_view[0]), ""
    pre = name if name.endswith(".") else name + "."
    for p in f.parts:
        if any(c.name.startswith(pre) for c in p.channels):
            return p, pre
    names = [p.name for p in f.parts if p.name]
    views = sorted({p.attributes["view"] for p in f.parts if isinstance(p.attributes.get("view"), str)}
                   if len(f.parts) > 1 else set())
    prefixes = sorted({c.name.rsplit(".", 1)[0] for p in f.parts for c in p.channels if "." in c.name})
    hint = ", ".join(names + [f"view {v}" for v in views] + prefixes) or "none"
    raise InputError(f"no part or channel prefix named '{name}' (have: {hint})", path)


def _open(spec: str):
    path, name = split_spec(spec)
    real = local_path(path)
    buf = eh.read_file_bytes(real)
    f = eh.parse(buf, path)
    part, prefix = _choose_part(f, path, name)
    if not part.deep:
        raise InputError("is a flat image, not a deep one", path)
    return path, real, buf, f, part, prefix


def _supported(part: eh.Part) -> bool:
    return (part.compression in DEEP_READ_COMPRESSIONS and part.level_mode == "one"
            and all(c.x_sampling == 1 and c.y_sampling == 1 for c in part.channels))


# --------------------------------------------------------------------------- chunk decoding

@dataclass
class _Chunk:
    x0: int  # absolute pixel box of the chunk
    y0: int
    x1: int
    y1: int
    table_pos: int
    table_size: int
    data_pos: int
    data_size: int
    unpacked: int


def _chunks(buf, f: eh.ExrFile, part: eh.Part, path: str) -> list[_Chunk]:
    """Locate and bounds-check every chunk of ``part`` (no decompression)."""
    dw = part.data_window
    size = len(buf)
    multi = f.multipart
    if part.tiled:
        xs, ys = part.tile_size
        ntx = (dw.width + xs - 1) // xs
        nty = (dw.height + ys - 1) // ys
        expected = ntx * nty
        head = struct.Struct("<" + ("i" if multi else "") + "iiiiQQQ")
    else:
        lpc = part.lines_per_chunk
        expected = (dw.height + lpc - 1) // lpc
        head = struct.Struct("<" + ("i" if multi else "") + "iQQQ")
    if part.chunk_count != expected:
        raise InputError(f"damaged header: chunkCount {part.chunk_count} where the data window "
                         f"needs {expected}", path)
    seen = np.zeros(expected, bool)
    out: list[_Chunk] = []
    for off in part.chunk_offsets.tolist():
        if off < 8 or off + head.size > size:
            raise InputError("damaged chunk table: offset outside the file (truncated file?)", path)
        vals = head.unpack_from(buf, off)
        if multi:
            if vals[0] != part.index:
                raise InputError(f"damaged chunk: belongs to part {vals[0]}, not {part.index}", path)
            vals = vals[1:]
        if part.tiled:
            tx, ty, lx, ly, tsize, dsize, unpacked = vals
            if lx != 0 or ly != 0 or not (0 <= tx < ntx) or not (0 <= ty < nty):
                raise InputError(f"damaged chunk: tile ({tx}, {ty}, level {lx}, {ly}) is outside the image", path)
            k = ty * ntx + tx
            cx0, cy0 = dw.x0 + tx * xs, dw.y0 + ty * ys
            cx1, cy1 = min(cx0 + xs - 1, dw.x1), min(cy0 + ys - 1, dw.y1)
        else:
            y, tsize, dsize, unpacked = vals
            rel = y - dw.y0
            if rel < 0 or rel % lpc or rel // lpc >= expected:
                raise InputError(f"damaged chunk: scan line {y} is not a chunk start", path)
            k = rel // lpc
            cx0, cx1, cy0, cy1 = dw.x0, dw.x1, y, min(y + lpc - 1, dw.y1)
        if seen[k]:
            raise InputError("damaged chunk table: a chunk appears twice", path)
        seen[k] = True
        tpos = off + head.size
        if tsize > size or dsize > size or tpos + tsize + dsize > size:
            raise InputError("damaged chunk: data runs past the end of the file (truncated file?)", path)
        if unpacked > MAX_INFLATE_RATIO * dsize + 4096:
            raise InputError(f"damaged chunk: {dsize} bytes cannot unpack to {unpacked}", path)
        out.append(_Chunk(cx0, cy0, cx1, cy1, tpos, tsize, tpos + tsize, dsize, unpacked))
    return out


def _decode_counts(buf, part: eh.Part, chunks: list[_Chunk], path: str) -> tuple[np.ndarray, list]:
    """Samples per pixel ``(H, W)`` int64 and, per chunk, each row's sample total."""
    dw = part.data_window
    h, w = dw.shape
    counts = np.zeros((h, w), np.int64)
    row_totals = []
    for c in chunks:
        cw, ch = c.x1 - c.x0 + 1, c.y1 - c.y0 + 1
        expected = (cw * ch * 4,)
        if part.tiled:  # OpenEXR writes edge tiles' tables at the full tile size
            expected += (part.tile_size[0] * part.tile_size[1] * 4,)
        raw = decode_block(memoryview(buf)[c.table_pos:c.table_pos + c.table_size], expected,
                           part.compression, path)
        cum = raw[:cw * ch * 4].view("<i4").reshape(ch, cw).astype(np.int64)
        per = np.diff(cum, axis=1, prepend=0)
        if (per < 0).any():
            raise InputError("damaged chunk: negative sample count", path)
        counts[c.y0 - dw.y0:c.y1 - dw.y0 + 1, c.x0 - dw.x0:c.x1 - dw.x0 + 1] = per
        row_totals.append(cum[:, -1])
    return counts, row_totals


def _decode_samples(buf, part: eh.Part, chunks, row_totals, offsets: np.ndarray, wanted: dict,
                    path: str) -> dict:
    """Raw sample arrays of the ``wanted`` channels (file name -> index in part.channels)."""
    dw = part.data_window
    w = dw.width
    total = int(offsets[-1])
    chans = part.channels
    raw = {n: np.empty(total, eh.PIXEL_DTYPE[chans[i].type]) for n, i in wanted.items()}
    sizes = [c.size for c in chans]
    per_sample = sum(sizes)
    want_index = {i: n for n, i in wanted.items()}

    def unpack(k):
        c = chunks[k]
        rows = row_totals[k]
        need = int(rows.sum()) * per_sample
        if need > c.unpacked:
            raise InputError("damaged chunk: sample counts need more data than the chunk holds", path)
        if need == 0:
            return k, None
        data = decode_block(memoryview(buf)[c.data_pos:c.data_pos + c.data_size], c.unpacked,
                            part.compression, path)
        return k, data

    def scatter(k, data):
        c = chunks[k]
        rows = row_totals[k].tolist()
        pos = 0
        for r, n in enumerate(rows):
            if n == 0:
                continue
            start = int(offsets[(c.y0 - dw.y0 + r) * w + (c.x0 - dw.x0)])
            for ci, sz in enumerate(sizes):
                name = want_index.get(ci)
                if name is not None:
                    raw[name][start:start + n] = data[pos:pos + n * sz].view(raw[name].dtype)
                pos += n * sz

    nthreads = configured_threads()
    if nthreads > 1 and len(chunks) > 8:
        # zlib releases the GIL: inflate in parallel, scatter in order on this thread
        with _pool(nthreads) as pool:
            for k, data in pool.map(unpack, range(len(chunks)), chunksize=16):
                if data is not None:
                    scatter(k, data)
    else:
        for k in range(len(chunks)):
            _, data = unpack(k)
            if data is not None:
                scatter(k, data)
    return raw


def _inflate_blocks(buf, blocks, compression: str, path: str):
    """Unpack many blocks: ``blocks`` is a list of ``(pos, size, allowed_sizes)``.

    Returns the raw (still predicted) bytes of all blocks concatenated as
    uint8, each block's start and length, and whether it needs the
    predictor undone (it was compressed).  zlib releases the GIL, so the
    blocks are inflated by a few threads, each taking a contiguous batch.
    """
    mv = memoryview(buf)

    def one(b):
        pos, size, sizes = b
        data = mv[pos:pos + size]
        if size in sizes:
            return bytes(data), False
        if size > max(sizes) or compression == "none":
            raise InputError(f"damaged chunk: packed size {size} does not fit unpacked size {max(sizes)}", path)
        if max(sizes) > MAX_INFLATE_RATIO * size + 4096:
            raise InputError(f"damaged chunk: {size} bytes cannot unpack to {max(sizes)}", path)
        if compression == "rle":
            return rle_decode(bytes(data), sizes, path).tobytes(), True
        return _inflate(data, sizes, path), True

    def batch(lo, hi):
        return [one(b) for b in blocks[lo:hi]]

    n = len(blocks)
    # Threads only pay off for big blocks: each zlib call releases and re-takes the GIL, and two
    # threads making many short calls mostly wait for each other (deep scan lines are ~10 KB).
    mean_unpacked = sum(max(b[2]) for b in blocks) / max(n, 1)
    nthreads = min(configured_threads(), max(1, n // 4)) if mean_unpacked >= 256 * 1024 else 1
    if nthreads > 1:
        bounds = np.linspace(0, n, nthreads + 1).astype(int)
        with _pool(nthreads) as pool:
            futs = [pool.submit(batch, bounds[i], bounds[i + 1]) for i in range(nthreads)]
            results = [r for f in futs for r in f.result()]
    else:
        results = batch(0, n)
    lens = np.fromiter((len(r[0]) for r in results), np.int64, n)
    starts = np.zeros(n, np.int64)
    if n > 1:
        np.cumsum(lens[:-1], out=starts[1:])
    predicted = np.fromiter((r[1] for r in results), np.uint8, n)
    joined = np.frombuffer(b"".join(r[0] for r in results), np.uint8)
    return joined, starts, lens, predicted


# --------------------------------------------------------------------------- numpy twins of the kernels

#: unpacked sample bytes :func:`read_deep_values` handles at a time (its index arrays are 8 bytes
#: per byte or sample, so this bounds its working memory, not its result)
_VALUES_BATCH = 4 << 20


def _exclusive_cumsum(a: np.ndarray) -> np.ndarray:
    out = np.zeros(a.size, np.int64)
    if a.size > 1:
        np.cumsum(a[:-1], out=out[1:])
    return out


def _ranges(lengths: np.ndarray) -> np.ndarray:
    """Each ``i`` in ``range(lengths[k])`` for every ``k``, concatenated (0 1 2 0 1 0 1 2 3 ...),
    in the type of ``lengths``."""
    out = np.arange(int(lengths.sum()), dtype=lengths.dtype)
    out -= np.repeat(_exclusive_cumsum(lengths).astype(lengths.dtype), lengths)
    return out


def _np_unpredict_blocks(src: np.ndarray, starts: np.ndarray, lens: np.ndarray,
                         predicted: np.ndarray) -> np.ndarray:
    """:func:`rgbaz.kernels.deep.unpredict_blocks` in whole-array numpy (a new array): the
    predictor's running sum restarts at each block and the halves re-interleave per block."""
    if src.size == 0:
        return src.copy()
    if np.all(lens == lens[0]):  # e.g. the count tables of scan lines: one matrix, no index arrays
        n = int(lens[0])
        run = src.reshape(-1, n).copy()
        run[:, 1:] += np.uint8(128)
        np.cumsum(run, axis=1, dtype=np.uint8, out=run)
        out = np.empty_like(run)
        half = (n + 1) // 2
        out[:, 0::2] = run[:, :half]
        out[:, 1::2] = run[:, half:]
        out = out.reshape(-1)
    else:
        # blocks are back to back in src, as _inflate_blocks joins them
        idx = np.int32 if src.size < 2**31 else np.int64
        rel = _ranges(lens.astype(idx))
        d = src.copy()
        d[rel > 0] += np.uint8(128)
        run = np.cumsum(d, dtype=np.uint8)  # mod 256: a block's sum is its run less the run before it
        before = np.zeros(starts.size, np.uint8)
        inner = starts > 0
        before[inner] = run[starts[inner] - 1]
        run -= np.repeat(before, lens)
        take = rel >> 1
        take += (rel & 1) * np.repeat(((lens + 1) // 2).astype(idx), lens)
        take += np.repeat(starts.astype(idx), lens)
        out = run[take]
    for k in np.flatnonzero(predicted == 0):
        out[starts[k]:starts[k] + lens[k]] = src[starts[k]:starts[k] + lens[k]]
    return out


def _np_table_counts(tables, table_starts, cx0, cy0, cw, ch, row_start, counts, row_totals) -> None:
    """:func:`rgbaz.kernels.deep.table_counts` in whole-array numpy (same arguments)."""
    h, w = counts.shape
    npix = cw * ch
    if (cw == w).all() and (table_starts == _exclusive_cumsum(npix)).all():
        # scan lines: the tables are whole rows back to back, placed by their first line
        cum = tables[:int(npix.sum())].astype(np.int64).reshape(-1, w)
        per = np.diff(cum, axis=1, prepend=0)
        row_totals[:] = cum[:, -1]
        counts[np.repeat(cy0, ch) + _ranges(ch)] = per
        return
    cum = tables[np.repeat(table_starts, npix) + _ranges(npix)].astype(np.int64)
    row_len = np.repeat(cw, ch)
    first = _exclusive_cumsum(row_len)
    per = cum.copy()
    per[1:] -= cum[:-1]
    per[first] = cum[first]
    row_totals[:] = cum[first + row_len - 1]
    y = np.repeat(cy0, ch) + _ranges(ch)
    pixel = np.repeat(y * w + np.repeat(cx0, ch), row_len) + _ranges(row_len)
    counts.reshape(-1)[pixel] = per


def read_deep_values(spec: str, part: int | None = None,
                     channels: list[str] | None = None) -> tuple[np.ndarray, dict] | None:
    """Samples per pixel and the stored sample values of a deep part, decoded with numpy and zlib.

    The part is ``FILE[:PART]`` (:func:`read_deep`), or part number
    ``part`` of ``FILE``.  Returns ``(counts, values)``: counts ``(H, W)``
    int64 over the data window, and for each channel named in ``channels``
    (all by default; file names such as ``left.R``) every sample's value in
    its stored type, in chunk order (pixel order for scan lines).  No numba,
    no channel planning: what ``rgbaz info`` summarises.  None when the
    part's layout is one only the OpenEXR bindings read (mip-mapped deep
    tiles, sub-sampled channels).
    """
    if part is None:
        path, _, buf, f, p, _ = _open(spec)
    else:
        path = spec
        buf = eh.read_file_bytes(local_path(path))
        f = eh.parse(buf, path)
        if not 0 <= part < len(f.parts):
            raise InputError(f"has no part {part}", path)
        p = f.parts[part]
        if not p.deep:
            raise InputError(f"part {part} is a flat image, not a deep one", path)
    if not _supported(p):
        return None
    index = {c.name: i for i, c in enumerate(p.channels)}
    names = list(index) if channels is None else list(channels)
    missing = [n for n in names if n not in index]
    if missing:
        raise InputError(f"deep part has no channel {', '.join(missing)}", path)
    try:
        cc = _count_pass(buf, f, p, path)
        values = _np_values(buf, p, cc, [(n, index[n]) for n in names], path)
    except (struct.error, ValueError, IndexError, OverflowError) as e:
        raise InputError(f"damaged deep data ({e})", path) from None
    except MemoryError:
        raise InputError("deep data too large for memory (damaged header?)", path) from None
    return np.diff(cc.offsets).reshape(p.data_window.shape), values


def _np_running_sums(src: np.ndarray, starts: np.ndarray, lens: np.ndarray,
                     predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The predictor undone but not the interleave, for every block of ``src``: ``run`` holds the
    running sums (mod 256) over all of it, so byte ``i`` of a block is ``run[i] - before[block]``
    in the block's interleaved order (its even bytes, then its odd ones).  A block stored as it
    is (not predicted) is interleaved here, with ``before`` 0, so every block reads alike."""
    before = np.zeros(starts.size, np.uint8)
    if predicted.any():
        run = src + np.uint8(128)
        run[starts[lens > 0]] -= np.uint8(128)
        np.cumsum(run, dtype=np.uint8, out=run)
        inner = (starts > 0) & (predicted != 0)
        before[inner] = run[starts[inner] - 1]
    else:
        run = np.empty_like(src)
    for k in np.flatnonzero(predicted == 0):
        s, n = int(starts[k]), int(lens[k])
        half = (n + 1) // 2
        run[s:s + half] = src[s:s + n:2]
        run[s + half:s + n] = src[s + 1:s + n:2]
    return run, before


def _np_values(buf, part: eh.Part, cc: _Counts, wanted: list, path: str) -> dict:
    """The ``wanted`` channels' ``(name, index)`` samples in chunk order, batch by batch of chunks.

    Only the wanted channels' bytes are un-interleaved, straight from the predictor's running
    sums: a block of ``L`` bytes stores its byte ``j`` at ``j // 2`` when ``j`` is even and at
    ``(L + 1) // 2 + j // 2`` when odd, so the bytes of a row's channel (an even count) are two
    contiguous runs, one for the channel's even positions and one for its odd ones.  ``rgbaz
    info`` pays for Z and alpha, not for RGB.
    """
    sizes = np.array([c.size for c in part.channels], np.int64)
    before_ch = _exclusive_cumsum(sizes)  # bytes of a row's earlier channels, per sample
    per_sample = int(sizes.sum())
    dtypes = {n: eh.PIXEL_DTYPE[part.channels[i].type].newbyteorder("=") for n, i in wanted}
    pieces: dict = {n: [] for n, _ in wanted}
    live, blocks = _live_data_blocks(part, cc, path)
    rows_n = [cc.row_totals[cc.row_start[k]:cc.row_start[k] + cc.ch[k]] for k in live]
    sizes_unpacked = np.fromiter((b[2][0] for b in blocks), np.int64, live.size)
    idx = np.int32 if sizes_unpacked.sum() < 2**31 else np.int64
    batch_of = np.cumsum(sizes_unpacked) // _VALUES_BATCH
    for b in np.unique(batch_of):
        ks = np.flatnonzero(batch_of == b)
        src, starts, lens, pred = _inflate_blocks(buf, [blocks[k] for k in ks], part.compression, path)
        run, before = _np_running_sums(src, starts, lens, pred)
        n = np.concatenate([rows_n[k] for k in ks]).astype(idx)
        per_chunk = np.fromiter((rows_n[k].size for k in ks), np.int64, ks.size)
        row_bytes = n * per_sample
        # where each row starts inside its chunk's block
        offset = (_exclusive_cumsum(row_bytes)
                  - np.repeat(_exclusive_cumsum(row_bytes)[_exclusive_cumsum(per_chunk)], per_chunk)).astype(idx)
        start = np.repeat(starts, per_chunk).astype(idx)
        half = np.repeat((lens + 1) // 2, per_chunk).astype(idx)
        base = np.repeat(before, per_chunk)
        keep = n > 0
        n, offset, start, half, base = (a[keep] for a in (n, offset, start, half, base))
        for name, i in wanted:
            pairs = n * idx(sizes[i] // 2)  # the channel's bytes of a row: pairs (even, odd position)
            o = offset + n * idx(before_ch[i])  # its first byte in the block
            odd = (o & 1).astype(bool)
            evens = start + np.where(odd, (o + 1) >> 1, o >> 1)  # where its even-position bytes are
            odds = start + half + (o >> 1)
            first, second = np.where(odd, odds, evens), np.where(odd, evens, odds)
            skip = np.repeat(_exclusive_cumsum(pairs).astype(idx), pairs)
            got = np.empty(2 * int(pairs.sum()), np.uint8)
            for k, at in ((0, first), (1, second)):
                where = np.arange(got.size // 2, dtype=idx)
                where += np.repeat(at, pairs) - skip
                got[k::2] = run[where]
            got -= np.repeat(base, 2 * pairs)
            pieces[name].append(got)
    return {n: (np.concatenate(p) if p else np.zeros(0, np.uint8)).view(dtypes[n]) for n, p in pieces.items()}


@dataclass
class _Counts:
    """What the count tables of a part say: its chunks and their pixel boxes (relative to the data
    window), the sample offsets of every pixel (row-major) and each chunk row's sample total."""

    chunks: list
    cx0: np.ndarray
    cy0: np.ndarray
    cw: np.ndarray
    ch: np.ndarray
    row_start: np.ndarray  # first row of chunk k in row_totals
    row_totals: np.ndarray
    offsets: np.ndarray


def _count_pass(buf, f: eh.ExrFile, part: eh.Part, path: str, kd=None) -> _Counts:
    """Locate the chunks and decode every count table, with the numba kernels ``kd`` or numpy."""
    dw = part.data_window
    h, w = dw.shape
    chunks = _chunks(buf, f, part, path)
    nck = len(chunks)
    cx0 = np.fromiter((c.x0 - dw.x0 for c in chunks), np.int64, nck)
    cy0 = np.fromiter((c.y0 - dw.y0 for c in chunks), np.int64, nck)
    cw = np.fromiter((c.x1 - c.x0 + 1 for c in chunks), np.int64, nck)
    chh = np.fromiter((c.y1 - c.y0 + 1 for c in chunks), np.int64, nck)
    full = part.tile_size[0] * part.tile_size[1] * 4 if part.tiled else None
    tblocks = [(c.table_pos, c.table_size,
                (int(cw[k] * chh[k] * 4),) + ((full,) if full else ())) for k, c in enumerate(chunks)]
    src, starts, lens, pred = _inflate_blocks(buf, tblocks, part.compression, path)
    row_start = np.zeros(nck, np.int64)
    if nck > 1:
        np.cumsum(chh[:-1], out=row_start[1:])
    row_totals = np.empty(int(chh.sum()), np.int64)
    # counts go straight into the offsets array, which becomes their running sum in place
    offsets = np.empty(h * w + 1, np.int64)
    offsets[0] = 0
    counts = offsets[1:].reshape(h, w)
    if kd is not None:
        tables = np.empty_like(src)
        kd.unpredict_blocks(src, starts, lens, pred, tables)
        kd.table_counts(tables.view("<i4"), starts // 4, cx0, cy0, cw, chh, row_start, counts, row_totals)
    else:
        tables = _np_unpredict_blocks(src, starts, lens, pred)
        _np_table_counts(tables.view("<i4"), starts // 4, cx0, cy0, cw, chh, row_start, counts, row_totals)
    if counts.size and counts.min() < 0:
        raise InputError("damaged chunk: negative sample count", path)
    np.cumsum(offsets, out=offsets)
    return _Counts(chunks, cx0, cy0, cw, chh, row_start, row_totals, offsets)


def _live_data_blocks(part: eh.Part, cc: _Counts, path: str) -> tuple[np.ndarray, list]:
    """The chunks that hold samples and their data blocks for :func:`_inflate_blocks`, after
    checking that each chunk's counts fit the data it says it holds."""
    nck = len(cc.chunks)
    per_sample = sum(c.size for c in part.channels)
    check_samples(int(cc.offsets[-1]), part.data_window, path, bytes_per_sample=2 * per_sample + 24)
    chunk_samples = np.add.reduceat(cc.row_totals, cc.row_start) if nck else np.zeros(0, np.int64)
    need = chunk_samples * per_sample
    unpacked = np.fromiter((c.unpacked for c in cc.chunks), np.int64, nck)
    if (need > unpacked).any():
        raise InputError("damaged chunk: sample counts need more data than the chunk holds", path)
    live = np.nonzero(need > 0)[0]
    return live, [(cc.chunks[k].data_pos, cc.chunks[k].data_size, (int(unpacked[k]),)) for k in live]


def _read_fast(buf, f: eh.ExrFile, part: eh.Part, wanted: dict, path: str):
    """Counts and raw sample columns through the numba kernels (see :mod:`rgbaz.kernels.deep`)."""
    from ..kernels.aot import kernels  # not at the top: see _pool

    kd = kernels("deep")
    cc = _count_pass(buf, f, part, path, kd)
    w = part.data_window.width
    offsets, row_totals, row_start, cx0, cy0, chh = cc.offsets, cc.row_totals, cc.row_start, cc.cx0, cc.cy0, cc.ch
    live, dblocks = _live_data_blocks(part, cc, path)
    chans = part.channels
    sizes = np.array([c.size for c in chans], np.int64)
    dsrc, dstarts, dlens, dpred = _inflate_blocks(buf, dblocks, part.compression, path)
    data = np.empty_like(dsrc)
    kd.unpredict_blocks(dsrc, dstarts, dlens, dpred, data)
    total = int(offsets[-1])
    group = np.zeros(len(chans), np.int64)
    column = np.zeros(len(chans), np.int64)
    n16 = n32 = 0
    where = {}
    for name, i in wanted.items():
        if chans[i].size == 2:
            group[i], column[i] = 2, n16
            where[name] = ("16", n16)
            n16 += 1
        else:
            group[i], column[i] = 4, n32
            where[name] = ("32", n32)
            n32 += 1
    out16 = np.empty((total, max(n16, 1)), np.uint16)
    out32 = np.empty((total, max(n32, 1)), np.uint32)
    kd.scatter_samples(data, dstarts, cx0[live], cy0[live], chh[live], row_start[live], row_totals,
                       offsets, w, sizes, group, column, out16, out32)
    raw = {}
    for name, (g, col) in where.items():
        dt = eh.PIXEL_DTYPE[chans[wanted[name]].type]
        raw[name] = (out16 if g == "16" else out32)[:, col].view(dt.newbyteorder("="))
    return offsets, raw


# --------------------------------------------------------------------------- public reading

def read_deep_counts(spec: str) -> np.ndarray:
    """Samples per pixel of a deep part, ``(H, W)`` uint32 over its data window.

    Decodes only the sample count tables (pure numpy + zlib, no numba).

    >>> read_deep_counts("Balls.exr").shape  # doctest: +SKIP
    (406, 764)
    """
    path, real, buf, f, part, _ = _open(spec)
    check_window(part.data_window, path, bytes_per_pixel=8)
    if not _supported(part):
        return _read_with_bindings(real, path, part, "", False, False, ()).counts
    try:
        offsets = _count_pass(buf, f, part, path).offsets
    except (struct.error, ValueError, IndexError, OverflowError) as e:
        raise InputError(f"damaged deep data ({e})", path) from None
    return np.diff(offsets).astype(np.uint32).reshape(part.data_window.shape)


def _plan(part: eh.Part, prefix: str, extra: tuple, path: str = "") -> ChannelPlan:
    """The channels rgbaz reads from a deep part (:mod:`rgbaz.io.channels`); Z and ZBack may come
    from the base layer, where deep files keep the one depth of all their layers."""
    return plan_channels([c.name for c in part.channels], [c.type for c in part.channels], prefix,
                         depth_from_base=True, extra=tuple(extra), path=path)


def _to_float(a: np.ndarray) -> np.ndarray:
    if a.dtype == np.float32:
        return a
    return a.astype(np.float32)


def read_deep(spec: str, zero_is_inf: bool = False, unpremultiplied: bool = False,
              extra: tuple = (), engine: str = "numba", channels=None) -> DeepLayer:
    """Read a deep part ``FILE[:PART]`` into the flat :class:`DeepLayer` layout.

    ``PART`` is a part name or a channel prefix.  R, G, B, A, Z and ZBack
    are read (plus the ``extra`` channels named); half becomes float32
    exactly.  A part with colour but no A is opaque (A = 1); missing colour
    is 0; without ZBack every sample is a point (``zback = z``).  With
    ``zero_is_inf`` a stored depth of 0 means infinitely far;
    ``unpremultiplied`` multiplies colour by alpha once.  ``tidy`` is
    taken from the ``deepImageState`` attribute.  ``engine`` ``"numba"``
    decodes with the kernels of :mod:`rgbaz.kernels.deep`, ``"numpy"``
    chunk by chunk without numba (slower; same result).

    A round trip of two pixels, the first with two samples, the second with none:

    >>> import os, tempfile
    >>> w = Window(0, 0, 1, 0)
    >>> d = DeepLayer(np.array([0, 2, 2]), np.array([[0, 0, .5, .5], [1, 0, 0, 1]], np.float32),
    ...               np.array([1, 2], np.float32), np.array([1, 2], np.float32), w, w)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     write_deep(d, os.path.join(tmp, "deep.exr"))
    ...     back = read_deep(os.path.join(tmp, "deep.exr"))
    >>> back.offsets.tolist(), back.z.tolist(), back.rgba[0].tolist()
    ([0, 2, 2], [1.0, 2.0], [0.0, 0.0, 0.5, 0.5])
    """
    path, real, buf, f, part, prefix = _open(spec)
    check_window(part.data_window, path, bytes_per_pixel=8)  # the offsets, before any is decoded
    carried = carried_channels([c.name for c in part.channels], prefix, channels)
    if carried:  # every other channel the rules carry, under the layer's names and classified
        extra = tuple(extra) + tuple(n for n in carried if n not in extra)
        layer = read_deep(spec, zero_is_inf, unpremultiplied, extra, engine)
        for file_name, short in carried.items():
            layer.extra[short] = layer.extra.pop(file_name)
            layer.kinds[short] = channels.kind(short, layer.channel_types.get(file_name, "float"),
                                               layer.attributes)
        return layer
    if not _supported(part):
        return _read_with_bindings(real, path, part, prefix, zero_is_inf, unpremultiplied, extra)
    plan = _plan(part, prefix, extra, path)
    found = plan.sources
    if "Z" not in found:
        names = ", ".join(c.name for c in part.channels)
        raise InputError(f"deep part has no {prefix}Z channel (have: {names})", path)
    try:
        if engine == "numba":
            offsets, raw = _read_fast(buf, f, part, found, path)
        else:
            chunks = _chunks(buf, f, part, path)
            counts, row_totals = _decode_counts(buf, part, chunks, path)
            offsets = np.empty(counts.size + 1, np.int64)
            offsets[0] = 0
            np.cumsum(counts.ravel(), out=offsets[1:])
            check_samples(int(offsets[-1]), part.data_window, path)
            raw = _decode_samples(buf, part, chunks, row_totals, offsets, found, path)
    except (struct.error, ValueError, IndexError, OverflowError) as e:
        raise InputError(f"damaged deep data ({e})", path) from None
    except MemoryError:
        raise InputError("deep data too large for memory (damaged header?)", path) from None
    return _assemble(raw, plan, offsets, part, path, prefix, zero_is_inf, unpremultiplied, extra)


def _assemble(raw: dict, plan: ChannelPlan, offsets, part: eh.Part, path, prefix, zero_is_inf,
              unpremultiplied, extra) -> DeepLayer:
    n = int(offsets[-1])
    rgba = np.zeros((n, 4), np.float32)
    fill_colour(rgba, raw, plan)  # half -> float32 conversion is exact
    types = plan.channel_types
    if unpremultiplied:
        rgba[:, :3] *= rgba[:, 3:4]
    z = np.array(raw["Z"], dtype=np.float32)
    has_zback = "ZBack" in raw
    zback = np.array(raw["ZBack"], dtype=np.float32) if has_zback else z.copy()
    if zero_is_inf:
        z[z == 0] = np.inf
        zback[zback == 0] = np.inf
    extras = {e: _to_float(raw[e]) for e in extra}
    views = part.attributes.get("multiView")
    attrs = layer_attributes(part, view=selected_view(tuple(views), prefix)
                             if prefix and isinstance(views, list) else None)
    return DeepLayer(offsets=offsets, rgba=rgba, z=z, zback=zback,
                     data_window=part.data_window, display_window=part.display_window,
                     has_zback=has_zback, extra=extras, channel_types=types, attributes=attrs,
                     name=path if not prefix else f"{path}:{prefix[:-1]}",
                     tidy=part.deep_image_state == "tidy")


def _read_with_bindings(real: str, path: str, part: eh.Part, prefix: str, zero_is_inf: bool,
                        unpremultiplied: bool, extra: tuple) -> DeepLayer:
    """Slow path through the OpenEXR bindings for valid parts the chunk decoder does not handle."""
    import OpenEXR

    configure_threads()
    try:
        f = OpenEXR.File(real, separate_channels=True)
        p = f.parts[part.index]
    except Exception as e:  # the bindings raise plain RuntimeError for damaged files
        raise InputError(f"cannot be read: {str(e).splitlines()[0] if str(e) else 'damaged file'}", path) from None
    plan = _plan(part, prefix, extra, path)
    if "Z" not in plan.sources:
        raise InputError(f"deep part has no {prefix}Z channel", path)
    names = {c: part.channels[i].name for c, i in plan.sources.items()}
    first = p.channels[names["Z"]].pixels
    h, w = first.shape
    counts = np.fromiter((0 if s is None else len(s) for s in first.flat), np.int64, h * w)
    offsets = np.zeros(h * w + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    raw = {}
    for c, fname in names.items():
        px = p.channels[fname].pixels
        parts = [np.asarray(s) for s in px.flat if s is not None and len(s)]
        dt = eh.PIXEL_DTYPE[plan.stored[c]]
        raw[c] = np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt)
    return _assemble(raw, plan, offsets, part, path, prefix, zero_is_inf, unpremultiplied, extra)


# --------------------------------------------------------------------------- writing

def _verify_tidy(layer: DeepLayer) -> bool:
    """True when every pixel is sorted and non-overlapping (OpenEXR's definitions).

    Checked on neighbouring samples: sorted means ``(Z, ZBack)`` strictly
    increase, non-overlapping means each sample ends where the next begins
    or before (a point at a volume's front is allowed by sorting).
    """
    off = layer.offsets
    n = layer.total_samples
    if n < 2:
        return True
    z, zb = layer.z.astype(np.float64), np.maximum(layer.zback, layer.z).astype(np.float64)
    same_pixel = np.ones(n - 1, bool)
    starts = off[1:-1][(off[1:-1] > 0) & (off[1:-1] < n)]
    same_pixel[starts - 1] = False
    z0, z1, b0 = z[:-1], z[1:], zb[:-1]
    ok = (z0 < z1) | ((z0 == z1) & (b0 < zb[1:]))
    ok &= (b0 <= z1) | ((z0 == z1) & (b0 == z0))
    return bool(np.all(ok | ~same_pixel))


def write_deep(layer: DeepLayer, path: str, compression: str = "zips", *, colour_type: str | None = None,
               no_clobber: bool = False, extra: bool = True, level: int | None = None,
               image_state: str = "auto", tile: tuple[int, int] | None = None,
               attributes_from: dict | None = None, command_line: str | None = None) -> None:
    """Write ``layer`` as a single-part deep EXR, atomically: scan lines, or tiles of
    ``tile = (width, height)`` pixels.

    Channels ``A B G R Z`` (+ ``ZBack`` when ``layer.has_zback``, + the
    ``extra`` channels as float).  Colour is half when the layer came from
    half (``channel_types``) unless ``colour_type`` says ``half``/``float``;
    depth is always float.  ``compression`` is one of ``none rle zips``
    (:data:`DEEP_WRITE_COMPRESSIONS`, the only ones OpenEXR accepts for deep
    parts).

    ``deepImageState``: with ``image_state="auto"`` it is written as
    ``tidy`` when ``layer.tidy`` is set *and* the samples are verified to be
    tidy, and left out otherwise (no attribute means messy, as the OpenEXR
    deep document says).  Leaving it out when it says nothing keeps the
    file readable by the OpenEXR 3.5 Python bindings, which reject the
    attribute type.  ``"always"`` writes ``tidy`` or ``messy``, ``"never"``
    never writes it.  An empty data window is written as one pixel with no
    samples.  Several parts in one file: :func:`rgbaz.io.write_parts`.

    The header carries the layer's attributes as :func:`rgbaz.io.write_layer`
    does (``attributes_from``, ``command_line``: :mod:`rgbaz.io.metadata`).
    """
    require_exr(path, "a deep image")
    part = deep_part(layer, compression, colour_type=colour_type, extra=extra, level=level,
                     image_state=image_state, tile=tile, path=path,
                     attributes=merge_source(layer.attributes, attributes_from), command_line=command_line)
    atomic_write(path, lambda tmp: write_file(tmp, [part]), no_clobber, wrap_errors=False, check=check_written)


def deep_part(layer: DeepLayer, compression: str = "zips", *, colour_type: str | None = None,
              extra: bool = True, level: int | None = None, image_state: str = "auto",
              tile: tuple[int, int] | None = None, name: str | None = None, view: str | None = None,
              path: str = "", attributes: dict | None = None, command_line: str | None = None) -> PartBytes:
    """``layer`` encoded as one deep part (what :func:`write_deep` writes; the keywords are its),
    with a ``name`` and ``view`` attribute when given (a part of a multi-part file needs a name).

    The header carries ``attributes`` (default: the layer's) as
    :mod:`rgbaz.io.metadata` says, a part of a multi-part file (``name``
    given) without ``multiView``."""
    comp = (compression or "zips").lower()
    if comp not in DEEP_WRITE_COMPRESSIONS:
        raise UsageError(f"compression '{compression}' is not valid for deep images in OpenEXR "
                         f"(choose from {', '.join(DEEP_WRITE_COMPRESSIONS)})")
    if image_state not in ("auto", "always", "never"):
        raise UsageError(f"image_state must be auto, always or never, not '{image_state}'")
    tile = check_tile(tile, path)
    samples = _DeepSamples.of(layer, path)
    channels = _sample_channels(layer, samples, colour_type, extra)
    names = sorted(channels, key=lambda s: s.encode())  # EXR stores channels sorted by name
    tidy = image_state != "never" and layer.tidy and _verify_tidy(layer)
    state = None if image_state == "never" or (image_state == "auto" and not tidy) else tidy
    boxes = _chunk_boxes(samples.window, tile, eh.LINES_PER_CHUNK[comp])
    storage = "deeptile" if tile else "deepscanline"
    attrs = dict(layer.attributes if attributes is None else attributes)
    if view is not None:  # the part's own view replaces the one the layer was read with
        attrs["view"] = view
    head, long_names, shared = _deep_header(layer, samples, names, {n: channels[n][0] for n in names}, comp,
                                            len(boxes), state, storage=storage, tile=tile, name=name,
                                            attrs=attrs, command_line=command_line)
    columns = [channels[n][1] for n in names]
    from .exrencode import compression_level, run_batched

    lvl = compression_level(level)
    per_sample = sum(c.dtype.itemsize for c in columns)
    w = samples.window.width
    sizes = [4 * (b[2] - b[0] + 1) * (b[3] - b[1] + 1)
             + per_sample * int(samples.offsets[(b[3] + 1) * w] - samples.offsets[b[1] * w]) for b in boxes]
    # on the flat encoder's pool, batched as it batches (a scan-line part has one chunk per line)
    chunks = run_batched(lambda b: _encode_chunk(samples, columns, b, comp, lvl, path), boxes, sizes)
    return PartBytes(head, chunks, storage, long_names, shared)


def _chunk_boxes(window: Window, tile: tuple[int, int] | None, lpc: int) -> list[tuple]:
    """The chunks of a part in offset-table order: ``(x0, y0, x1, y1, tx, ty)`` relative to the
    data window (inclusive; ``tx`` is None for scan-line chunks)."""
    h, w = window.shape
    if tile is None:
        return [(0, y, w - 1, min(y + lpc, h) - 1, None, None) for y in range(0, h, lpc)]
    tw, th = tile
    return [(tx * tw, ty * th, min((tx + 1) * tw, w) - 1, min((ty + 1) * th, h) - 1, tx, ty)
            for ty in range((h + th - 1) // th) for tx in range((w + tw - 1) // tw)]


@dataclass
class _DeepSamples:
    """The sample layout :func:`write_deep` writes: the data window (one pixel for an empty one),
    the offsets and sample arrays over it, checked to agree, and the samples per pixel ``(H, W)``."""

    window: Window
    offsets: np.ndarray
    rgba: np.ndarray
    z: np.ndarray
    zback: np.ndarray
    counts: np.ndarray

    @classmethod
    def of(cls, layer: DeepLayer, path: str) -> _DeepSamples:
        dw = layer.data_window
        offsets, rgba, z, zback = layer.offsets, layer.rgba, layer.z, layer.zback
        if dw.is_empty:
            disp = layer.display_window
            dw = Window(disp.x0, disp.y0, disp.x0, disp.y0)
            offsets = np.zeros(2, np.int64)
            rgba = np.zeros((0, 4), np.float32)
            z = zback = np.zeros(0, np.float32)
        h, w = dw.shape
        if offsets.shape != (h * w + 1,):
            raise WorkError(f"deep layer offsets have {offsets.size} entries for a {w}x{h} window", path)
        n = int(offsets[-1])
        if (offsets[0] != 0 or np.any(np.diff(offsets) < 0)
                or not (rgba.shape[0] == z.shape[0] == zback.shape[0] == n)):
            raise WorkError(f"deep layer is inconsistent: offsets end at {n}, arrays hold "
                            f"{rgba.shape[0]}/{z.shape[0]}/{zback.shape[0]} samples", path)
        return cls(dw, offsets, rgba, z, zback, np.diff(offsets).reshape(h, w))


def _sample_channels(layer: DeepLayer, samples: _DeepSamples, colour_type: str | None,
                     extra: bool) -> dict:
    """Channel name -> (EXR type, contiguous ``(N,)`` array) of everything :func:`write_deep` writes."""
    channels = {}
    for k, c in enumerate(COLOUR):
        kind = colour_type if colour_type in ("half", "float") else (
            "half" if layer.channel_types.get(c, "float") == "half" else "float")
        channels[c] = (kind, np.ascontiguousarray(samples.rgba[:, k],
                                                  dtype=np.float16 if kind == "half" else np.float32))
    channels["Z"] = ("float", np.ascontiguousarray(samples.z, np.float32))
    if layer.has_zback:
        channels["ZBack"] = ("float", np.ascontiguousarray(samples.zback, np.float32))
    if extra:
        for name, arr in (layer.extra or {}).items():
            if name not in channels:
                channels[name] = ("float", np.ascontiguousarray(arr, np.float32))
    return channels


def _deep_header(layer: DeepLayer, samples: _DeepSamples, names: list[str], types: dict, comp: str,
                 nchunks: int, state: bool | None, *, storage: str = "deepscanline",
                 tile: tuple[int, int] | None = None, name: str | None = None,
                 attrs: dict | None = None, command_line: str | None = None) -> tuple[bytes, bool, dict]:
    """The deep part's header attributes, whether it needs long names, and the raw values of the
    attributes the parts of a multi-part file share (:data:`rgbaz.io.exrwrite.SHARED`);
    ``state``: deepImageState tidy (True), messy (False) or none written (None); ``attrs`` the
    attributes carried (:func:`rgbaz.io.metadata.output_records`), ``name`` the part's name in a
    multi-part file."""
    dw = samples.window
    chl = bytearray()
    for n in names:
        chl += n.encode("latin-1") + b"\0" + struct.pack("<iB3xii", eh.PIXEL_CODES[types[n]], 0, 1, 1)
    chl += b"\0"
    counts = samples.counts
    carried = output_records(attrs, command_line=command_line, part_name=name, multipart=name is not None)
    fixed = [
        ("channels", "chlist", bytes(chl)),
        ("chunkCount", "int", struct.pack("<i", nchunks)),
        ("compression", "compression", bytes((eh.COMPRESSION_NAMES.index(comp),))),
        ("dataWindow", "box2i", struct.pack("<4i", dw.x0, dw.y0, dw.x1, dw.y1)),
        ("displayWindow", "box2i", struct.pack("<4i", *layer.display_window.as_list())),
        ("lineOrder", "lineOrder", b"\0"),
        ("maxSamplesPerPixel", "int", struct.pack("<i", int(counts.max()) if counts.size else 0)),
        ("type", "string", storage.encode()),
        ("version", "int", struct.pack("<i", 1)),
    ]
    if state is not None:
        fixed.insert(4, ("deepImageState", "deepImageState", bytes((3 if state else 0,))))
    if tile is not None:  # one level, rounding down: the only layout rgbaz writes
        fixed.insert(-2, ("tiles", "tiledesc", struct.pack("<IIB", tile[0], tile[1], 0)))
    # every header has these three (OpenEXR requires them); the defaults unless carried, and only
    # of the right type (OpenEXR reads them as that type)
    viewing = {n for n, t, _ in carried if REQUIRED_VIEWING.get(n) == t}
    carried = [r for r in carried if r[0] not in REQUIRED_VIEWING or r[0] in viewing]
    fixed += [r for r in (("pixelAspectRatio", "float", struct.pack("<f", 1.0)),
                          ("screenWindowCenter", "v2f", struct.pack("<2f", 0.0, 0.0)),
                          ("screenWindowWidth", "float", struct.pack("<f", 1.0))) if r[0] not in viewing]
    records = fixed + carried
    long_names = needs_long_names(records) or any(len(n) > 31 for n in names)
    hdr = b"".join(attribute(n, t, d) for n, t, d in records)
    shared = {n: d for n, _, d in records if n in SHARED}
    return hdr, long_names, shared


def _encode_chunk(samples: _DeepSamples, columns: list, box: tuple, comp: str, level: int,
                  path: str) -> bytes:
    """The chunk of ``box`` (:func:`_chunk_boxes`): its header, packed count table and packed samples
    (per line, per channel in ``columns`` order, that line's samples, little-endian).

    The count table of a tile clipped by the data window holds the clipped tile's counts only:
    OpenEXR's decoder unpacks tables to that size (its writer stores uncompressed tables of edge
    tiles at the full tile size, which the readers also accept).
    """
    offsets = samples.offsets
    w = samples.window.width
    x0, y0, x1, y1, tx, ty = box
    cum = np.cumsum(samples.counts[y0:y1 + 1, x0:x1 + 1], axis=1, dtype=np.int64)
    if cum.size and cum.max() > 2**31 - 1:
        raise WorkError("too many samples in one scan line for EXR", path)
    table = cum.astype("<i4").ravel()
    rows = np.arange(y0, y1 + 1) * w
    line_starts, line_ends = offsets[rows + x0], offsets[rows + x1 + 1]
    if (line_ends > line_starts).any():
        pieces = []
        for s, e in zip(line_starts.tolist(), line_ends.tolist(), strict=True):
            for col in columns:
                pieces.append(col[s:e].astype(col.dtype.newbyteorder("<"), copy=False).tobytes())
        raw = np.frombuffer(b"".join(pieces), np.uint8)
    else:
        raw = np.zeros(0, np.uint8)
    ptable = encode_block(table, comp, level)
    pdata = encode_block(raw, comp, level) if raw.size else b""
    if tx is None:
        head = struct.pack("<iQQQ", samples.window.y0 + y0, len(ptable), len(pdata), raw.size)
    else:
        head = struct.pack("<iiiiQQQ", tx, ty, 0, 0, len(ptable), len(pdata), raw.size)
    return head + ptable + pdata


def is_deep(spec: str) -> bool:
    """Whether ``FILE[:NAME]`` names a deep part, from the file's version field (OpenEXR sets its
    non-image bit when any part is deep) and, for such a file, its headers.  False for anything that is
    not a readable EXR file: the caller's flat reader then says what is wrong with it."""
    path, name = split_spec(spec)
    try:
        with open(local_path(path), "rb") as fh:
            head = fh.read(8)
    except (OSError, InputError):
        return False
    if len(head) < 8 or head[:4] != eh.MAGIC[:4]:
        return False
    if not struct.unpack_from("<I", head, 4)[0] & eh.FLAG_NON_IMAGE:
        return False
    try:
        f = eh.parse_file(local_path(path))
        return _choose_part(f, path, name)[0].deep
    except InputError:
        return True  # the deep reader says what is wrong
