"""rgbaz's own encoder of OpenEXR parts (scan lines or tiles; NONE, RLE, ZIPS, ZIP).

The OpenEXR bindings encode a file on one thread (their ZIP writer gains
nothing from a second one) and spend most of a write in deflate.  Here a
part is cut into its chunks ("OpenEXR File Layout"), and each chunk is
gathered, byte-split and predicted with numpy and deflated on a thread pool
(numpy's copies and libdeflate/zlib release the GIL), then
:mod:`rgbaz.io.exrwrite` lays the parts out as a single- or multi-part
file.  The deep writer (:mod:`rgbaz.io.deep`) packs its blocks with the
same :func:`pack` on the same :func:`pool`.

A chunk's pixel data is, for each line of the chunk, each channel (names
sorted bytewise), that line's pixels little-endian.  ZIP/ZIPS (and RLE)
first reorder the block's bytes (even-indexed bytes, then odd-indexed) and
replace each byte by its difference to the previous one plus 128; ZIP
deflates 16 lines at a time, ZIPS one, RLE run-length codes one line.  A
block that does not get smaller is stored as it is (a packed size equal to
the unpacked size means "raw" to every reader).

Deflate is libdeflate (the ``deflate`` package) when it can be imported,
else the standard library's zlib; both write zlib streams every EXR reader
inflates.  The level is ``--compression-level`` / ``RGBAZ_COMPRESSION_LEVEL``
(0 .. 12; zlib takes at most 9), default :data:`DEFAULT_LEVEL`, chosen by the
measurements in docs/exr-writing.md.  A ZIP/ZIPS part written with a level
asked for records it in an int attribute ``zipCompressionLevel``, as the
OpenEXR bindings do when a header sets one (the C++ library and oiiotool
write none: the default level leaves the header as theirs).

PIZ, PXR24, B44(A), DWAA/DWAB are encoded by the OpenEXR bindings
(:func:`rgbaz.io.exr.write_layer`).
"""
from __future__ import annotations

import os
import struct
import threading

import numpy as np

from ..core.errors import UsageError
from ..core.model import Window
from . import exrheader as eh
from .exrwrite import SHARED, PartBytes, attribute
from .metadata import REQUIRED_VIEWING, needs_long_names

#: the flat compressions this module encodes
ENCODED = ("none", "rle", "zips", "zip")
#: those :func:`rgbaz.io.exr.write_layer` and ``write_parts`` encode with it, by measurement
#: (docs/exr-writing.md): NONE and RLE go through the OpenEXR bindings, which write them 1.4x and 4x
#: faster (no deflate to spread over the cores; a C run-length coder); the deep writer, which the
#: bindings cannot do, uses this module for all three
FLAT_OWN = ("zips", "zip")
#: the environment variable that sets the deflate level (``--compression-level`` wins)
ENV_LEVEL = "RGBAZ_COMPRESSION_LEVEL"
#: libdeflate's level 3: files 1-2 % larger than OpenEXR's (level 4) at 2 % less CPU; level 2 is 4 %
#: larger, too near the 5 % bound for other pictures (docs/exr-writing.md has the table)
DEFAULT_LEVEL = 3
MAX_LEVEL = 12
#: raw bytes of one task on the pool: chunks are batched to about this much, so a ZIPS part (one
#: chunk per line) does not pay the pool's per-task cost a thousand times
BATCH_BYTES = 1 << 18

_override: int | None = None
_deflate = None
_pool = None
_pool_threads = 0
_pool_lock = threading.Lock()


# --------------------------------------------------------------------------- the level

def check_level(n, what: str = "--compression-level") -> int:
    try:
        level = int(n)
    except (TypeError, ValueError):
        raise UsageError(f"{what} must be a whole number 0 .. {MAX_LEVEL}, not {n!r}") from None
    if not 0 <= level <= MAX_LEVEL:
        raise UsageError(f"{what} must be 0 .. {MAX_LEVEL}, not {level}")
    return level


def set_compression_level(n: int | None, export: bool = False) -> None:
    """Set the deflate level of this process's writes (``--compression-level``); None goes back to
    ``RGBAZ_COMPRESSION_LEVEL`` or the default.  ``export`` also sets ``RGBAZ_COMPRESSION_LEVEL``,
    so the worker processes a run starts fresh (``--parallel``: spawned, not forked) write at the
    same level."""
    global _override
    _override = None if n is None else check_level(n)
    if export and _override is not None:
        os.environ[ENV_LEVEL] = str(_override)


def chosen_level(level: int | None = None) -> int | None:
    """The deflate level asked for: ``level`` when given, else ``--compression-level``, else
    ``RGBAZ_COMPRESSION_LEVEL``; None when nothing asks for one."""
    if level is not None:
        return check_level(level, "the compression level")
    if _override is not None:
        return _override
    text = os.environ.get(ENV_LEVEL, "").strip()
    return check_level(text, ENV_LEVEL) if text else None


def compression_level(level: int | None = None) -> int:
    """The deflate level in effect: :func:`chosen_level`, else :data:`DEFAULT_LEVEL`."""
    chosen = chosen_level(level)
    return DEFAULT_LEVEL if chosen is None else chosen


def deflate_library() -> tuple[str, object, int]:
    """``(name, compress(data, level), highest level)`` of the deflate used: libdeflate, else zlib."""
    global _deflate
    if _deflate is None:
        try:
            import deflate

            _deflate = ("libdeflate", deflate.zlib_compress, MAX_LEVEL)
        except ImportError:  # pragma: no cover - the dependency is declared; zlib is the fallback
            import zlib

            _deflate = ("zlib", zlib.compress, 9)
    return _deflate


def effective_level(level: int) -> int:
    """``level`` as the deflate library in use takes it (zlib: at most 9)."""
    return min(level, deflate_library()[2])


# --------------------------------------------------------------------------- the pool

def pool():
    """The encoder's thread pool, one thread per configured thread (:mod:`rgbaz.core.threads`), made on
    first use and kept (a write is too short to pay for starting threads each time)."""
    global _pool, _pool_threads
    from ..core.threads import configured_threads

    n = max(1, configured_threads())
    with _pool_lock:  # the shot pipeline writes from its own threads
        if _pool is None or _pool_threads != n:
            from concurrent.futures import ThreadPoolExecutor

            # the old pool is dropped, not shut down: a writer that already holds it still maps on
            # it, and its threads exit once it is collected
            _pool, _pool_threads = ThreadPoolExecutor(n, thread_name_prefix="rgbaz-encode"), n
        return _pool


def run_batched(fn, jobs: list, sizes: list[int]) -> list:
    """``[fn(j) for j in jobs]``, on the pool in batches of about :data:`BATCH_BYTES` (``sizes``:
    each job's raw bytes); on this thread when it is all one batch or there is one thread."""
    total = sum(sizes)
    if len(jobs) < 2 or total <= BATCH_BYTES:
        return [fn(j) for j in jobs]
    from ..core.threads import configured_threads

    threads = max(1, configured_threads())
    if threads < 2:
        return [fn(j) for j in jobs]
    p = pool()
    target = max(BATCH_BYTES, total // (8 * threads))  # a few batches per thread at least
    batches, cur, acc = [], [], 0
    for j, s in zip(jobs, sizes, strict=True):
        cur.append(j)
        acc += s
        if acc >= target:
            batches.append(cur)
            cur, acc = [], 0
    if cur:
        batches.append(cur)
    out = []
    for r in p.map(lambda b: [fn(j) for j in b], batches):
        out.extend(r)
    return out


# --------------------------------------------------------------------------- byte codecs

def predict(raw: np.ndarray) -> np.ndarray:
    """OpenEXR's ZIP/RLE preprocessing of one block (a new uint8 array): the even-indexed bytes, then
    the odd-indexed ones, each replaced by its difference to the one before plus 128 (mod 256).

    >>> predict(np.array([1, 3, 2, 4], np.uint8)).tolist()
    [1, 129, 129, 129]
    """
    n = raw.size
    half = (n + 1) // 2
    d = np.empty(n, np.uint8)
    if n < 2:
        d[:] = raw
        return d
    # straight from the strided halves: no split copy first (a third less memory traffic)
    even, odd = raw[0::2], raw[1::2]
    d[0] = raw[0]
    np.subtract(even[1:], even[:-1], out=d[1:half])
    np.subtract(odd[:1], even[-1:], out=d[half:half + 1])
    np.subtract(odd[1:], odd[:-1], out=d[half + 1:])
    d[1:] += np.uint8(128)
    return d


def rle(data: np.ndarray) -> bytes:
    """OpenEXR's run-length code of a uint8 block, vectorised: runs of 3 or more equal bytes become
    ``count - 1, byte`` (at most 128 a run), everything else literal groups ``-length, bytes...`` (at
    most 127 a group); :func:`rgbaz.io.deep.rle_decode` reads it.

    >>> rle(np.array([7, 7, 7, 7, 1, 2], np.uint8))
    b'\\x03\\x07\\xfe\\x01\\x02'
    """
    n = data.size
    if n == 0:
        return b""
    starts = np.concatenate(([0], np.flatnonzero(data[1:] != data[:-1]) + 1))
    lens = np.diff(np.concatenate((starts, [n])))
    rep = lens >= 3
    r_start, r_len = starts[rep], lens[rep]
    # items in file order: literal stretch, run, literal stretch, run, ..., literal stretch
    l_start = np.concatenate(([0], r_start + r_len))
    l_len = np.concatenate((r_start, [n])) - l_start
    k = r_start.size
    i_start = np.empty(2 * k + 1, np.int64)
    i_len = np.empty(2 * k + 1, np.int64)
    i_rep = np.zeros(2 * k + 1, bool)
    i_start[0::2], i_len[0::2] = l_start, l_len
    i_start[1::2], i_len[1::2], i_rep[1::2] = r_start, r_len, True
    cap = np.where(i_rep, 128, 127)
    pieces = -(-i_len // cap)  # 0 for an empty literal stretch
    item = np.repeat(np.arange(i_len.size), pieces)
    first = np.concatenate(([0], np.cumsum(pieces)[:-1]))
    j = np.arange(item.size) - np.repeat(first, pieces)
    p_cap = cap[item]
    p_len = np.minimum(p_cap, i_len[item] - j * p_cap)
    p_rep = i_rep[item]
    p_start = i_start[item] + j * p_cap
    p_size = np.where(p_rep, 2, 1 + p_len)
    head = np.concatenate(([0], np.cumsum(p_size)[:-1]))
    out = np.empty(int(p_size.sum()), np.uint8)
    payload = np.ones(out.size, bool)
    payload[head] = False
    out[head] = np.where(p_rep, p_len - 1, 256 - p_len).astype(np.uint8)
    rh = head[p_rep]
    payload[rh + 1] = False
    out[rh + 1] = data[p_start[p_rep]]
    out[payload] = data[np.repeat(~rep, lens)]
    return out.tobytes()


def pack(raw: np.ndarray, compression: str, level: int):
    """One block (uint8, any shape) packed as ``compression`` does, or raw when that is not smaller
    (then a memoryview of ``raw``, not a copy: the caller joins it to the chunk's header at once)."""
    raw = np.ascontiguousarray(raw).view(np.uint8).ravel()
    if compression == "none" or raw.size == 0:
        return memoryview(raw)
    pre = predict(raw)
    if compression in ("zip", "zips"):
        packed = deflate_library()[1](pre, effective_level(level))
    elif compression == "rle":
        packed = rle(pre)
    else:  # pragma: no cover - callers check ENCODED
        raise UsageError(f"compression '{compression}' is not encoded by rgbaz")
    return memoryview(raw) if len(packed) >= raw.size else packed


# --------------------------------------------------------------------------- headers

def viewing_records(carried: list) -> tuple[list, list]:
    """``(defaults, carried)``: the three viewing attributes every header needs (OpenEXR's
    defaults where ``carried`` has no usable one: of the right type, finite) and the carried records
    less the unusable ones of those three."""
    def usable(rec) -> bool:
        n, t, d = rec
        if REQUIRED_VIEWING.get(n) != t:
            return False
        return bool(np.all(np.isfinite(struct.unpack("<2f" if t == "v2f" else "<f", d))))

    have = {r[0] for r in carried if r[0] in REQUIRED_VIEWING and usable(r)}
    carried = [r for r in carried if r[0] not in REQUIRED_VIEWING or r[0] in have]
    defaults = [r for r in (("pixelAspectRatio", "float", struct.pack("<f", 1.0)),
                            ("screenWindowCenter", "v2f", struct.pack("<2f", 0.0, 0.0)),
                            ("screenWindowWidth", "float", struct.pack("<f", 1.0))) if r[0] not in have]
    return defaults, carried


def chlist(channels: list[tuple[str, str]]) -> bytes:
    """A ``chlist`` value: ``(name, type)`` in the order given (sorted by the caller), sampling 1x1."""
    out = bytearray()
    for name, typ in channels:
        out += name.encode("latin-1") + b"\0" + struct.pack("<iB3xii", eh.PIXEL_CODES[typ], 0, 1, 1)
    return bytes(out + b"\0")


def chunk_boxes(window: Window, tile: tuple[int, int] | None, lpc: int) -> list[tuple]:
    """The chunks of a part in offset-table order: ``(x0, y0, x1, y1, tx, ty)`` relative to the data
    window, ends exclusive (``tx`` None for scan-line chunks)."""
    h, w = window.shape
    if tile is None:
        return [(0, y, w, min(y + lpc, h), None, None) for y in range(0, h, lpc)]
    tw, th = tile
    return [(tx * tw, ty * th, min((tx + 1) * tw, w), min((ty + 1) * th, h), tx, ty)
            for ty in range(-(-h // th)) for tx in range(-(-w // tw))]


# --------------------------------------------------------------------------- flat parts

def flat_part(channels: dict, data_window: Window, display_window: Window, compression: str, *,
              records: list, tile: tuple[int, int] | None = None, level: int | None = None,
              name: str | None = None) -> PartBytes:
    """One flat part: ``channels`` (name -> ``(H, W)`` array of float16, float32 or uint32 covering
    ``data_window``) encoded with ``compression`` (one of :data:`ENCODED`) in scan lines or tiles
    of ``tile = (width, height)`` (one level), increasing Y.

    ``records`` are the ``(name, type, bytes)`` attributes carried
    (:func:`rgbaz.io.metadata.output_records`); ``name`` makes it a part of a multi-part file (its
    ``name``, ``type`` and ``chunkCount`` then say so; ``name`` is expected in ``records``).
    """
    comp = compression.lower()
    if comp not in ENCODED:
        raise UsageError(f"compression '{compression}' is not encoded by rgbaz (choose from {', '.join(ENCODED)})")
    chosen = chosen_level(level)
    lvl = DEFAULT_LEVEL if chosen is None else chosen
    h, w = data_window.shape
    names = sorted(channels, key=lambda s: s.encode("latin-1"))  # EXR stores channels sorted by name
    types, planes, sizes = [], [], []
    for n in names:
        a = np.asarray(channels[n])
        if a.shape != (h, w):
            raise UsageError(f"channel {n} is {a.shape[1::-1]}, the data window {w}x{h}")
        typ = {np.dtype(np.float16): "half", np.dtype(np.float32): "float", np.dtype(np.uint32): "uint"}.get(a.dtype)
        if typ is None:
            raise UsageError(f"channel {n} has type {a.dtype}; EXR holds half, float and uint")
        a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))
        types.append(typ)
        sizes.append(a.dtype.itemsize)
        planes.append(a.view(np.uint8).reshape(h, w * a.dtype.itemsize))
    boxes = chunk_boxes(data_window, tile, eh.LINES_PER_CHUNK[comp])
    storage = "tiledimage" if tile else "scanlineimage"
    dw = data_window
    fixed = [
        ("channels", "chlist", chlist(list(zip(names, types, strict=True)))),
        ("compression", "compression", bytes((eh.COMPRESSION_NAMES.index(comp),))),
        ("dataWindow", "box2i", struct.pack("<4i", dw.x0, dw.y0, dw.x1, dw.y1)),
        ("displayWindow", "box2i", struct.pack("<4i", *display_window.as_list())),
        ("lineOrder", "lineOrder", b"\0"),
        ("type", "string", storage.encode()),
    ]
    if tile is not None:  # one level, rounding down: the only layout rgbaz writes
        fixed.append(("tiles", "tiledesc", struct.pack("<IIB", tile[0], tile[1], 0)))
    if name is not None:
        fixed.append(("chunkCount", "int", struct.pack("<i", len(boxes))))
    if comp in ("zip", "zips") and chosen is not None:  # as the bindings: only when a level was set
        fixed.append(("zipCompressionLevel", "int", struct.pack("<i", effective_level(lvl))))
    own = {r[0] for r in fixed}
    defaults, carried = viewing_records([r for r in records if r[0] not in own])
    # in name order (OpenEXR's own attribute map order): the same attributes give the same bytes
    # whether a viewing attribute was carried from an input or is the default
    all_records = sorted(fixed + defaults + carried, key=lambda r: r[0].encode("latin-1"))
    long_names = needs_long_names(all_records) or any(len(n) > 31 for n in names)
    header = b"".join(attribute(n, t, d) for n, t, d in all_records)
    shared = {n: d for n, _, d in all_records if n in SHARED}
    row = sum(sizes)

    def encode(box) -> bytes:
        x0, y0, x1, y1, tx, ty = box
        block = np.empty((y1 - y0, (x1 - x0) * row), np.uint8)
        off = 0
        for plane, s in zip(planes, sizes, strict=True):
            block[:, off:off + (x1 - x0) * s] = plane[y0:y1, x0 * s:x1 * s]
            off += (x1 - x0) * s
        data = pack(block, comp, lvl)
        if tx is None:
            return struct.pack("<ii", dw.y0 + y0, len(data)) + data
        return struct.pack("<iiiii", tx, ty, 0, 0, len(data)) + data

    chunks = run_batched(encode, boxes, [(b[2] - b[0]) * (b[3] - b[1]) * row for b in boxes])
    return PartBytes(header, chunks, storage, long_names, shared)
