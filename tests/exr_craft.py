"""Hand-made EXR files for the reliability tests: headers that declare what a test needs.

A header costs a few bytes and can declare any data window, so these build
files byte by byte (OpenEXR "File Layout") instead of asking a writer to
allocate the pixels: a valid 40000 x 40000 file of ZIP chunks that all hold
the same compressed block is 3 MB, and one whose window spans 2e9 pixels
needs only one chunk that no reader gets as far as decoding.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

from rgbaz.io.deep import apply_predictor_interleave

MAGIC = b"\x76\x2f\x31\x01"
ZIP = 3
HALF = 1


def _attr(name: str, typ: str, data: bytes) -> bytes:
    return name.encode() + b"\0" + typ.encode() + b"\0" + struct.pack("<i", len(data)) + data


def _header(channels: list[str], window: tuple, display: tuple, compression: int) -> bytes:
    chl = b"".join(c.encode() + b"\0" + struct.pack("<iB3xii", HALF, 0, 1, 1) for c in sorted(channels)) + b"\0"
    attrs = [
        ("channels", "chlist", chl),
        ("compression", "compression", bytes((compression,))),
        ("dataWindow", "box2i", struct.pack("<4i", *window)),
        ("displayWindow", "box2i", struct.pack("<4i", *display)),
        ("lineOrder", "lineOrder", b"\0"),
        ("pixelAspectRatio", "float", struct.pack("<f", 1.0)),
        ("screenWindowCenter", "v2f", struct.pack("<2f", 0.0, 0.0)),
        ("screenWindowWidth", "float", struct.pack("<f", 1.0)),
    ]
    return MAGIC + struct.pack("<I", 2) + b"".join(_attr(*a) for a in attrs) + b"\0"


def _zip_block(nbytes: int) -> bytes:
    """A ZIP chunk's data: ``nbytes`` zero bytes (half 0.0), through OpenEXR's predictor and zlib."""
    return zlib.compress(apply_predictor_interleave(np.zeros(nbytes, np.uint8)).tobytes(), 9)


def zeros_file(path, width: int, height: int, x0: int = 0, y0: int = 0, channels=("A",),
               display: tuple | None = None) -> None:
    """A valid ZIP-compressed EXR of half ``channels``, every pixel 0, over a ``width`` x ``height``
    data window at (x0, y0): its size grows with the number of chunks, not the pixels."""
    window = (x0, y0, x0 + width - 1, y0 + height - 1)
    head = _header(list(channels), window, display or window, ZIP)
    n = -(-height // 16)
    line = width * 2 * len(channels)
    full = _zip_block(16 * line)
    last_rows = height - 16 * (n - 1)
    last = full if last_rows == 16 else _zip_block(last_rows * line)
    blocks = [struct.pack("<ii", y0 + 16 * k, len(b)) + b for k, b in
              ((k, full if k < n - 1 else last) for k in range(n))]
    offsets = np.cumsum([len(head) + 8 * n] + [len(b) for b in blocks[:-1]], dtype=np.int64)
    with open(path, "wb") as fh:
        fh.write(head)
        fh.write(offsets.astype("<u8").tobytes())
        for b in blocks:
            fh.write(b)


def declared_file(path, window: tuple, display: tuple = (0, 0, 63, 63)) -> None:
    """An EXR whose header and chunk table are valid for ``window`` but whose ZIP chunks hold an
    empty zlib stream each: enough for every check a reader makes before it allocates, damaged
    for a decoder."""
    head = _header(["A", "B", "G", "R"], window, display, ZIP)
    data = b"\x78\x9c\x03\x00\x00\x00\x00\x01"  # an empty zlib stream
    rows = range(window[1], window[3] + 1, 16)
    chunks = [struct.pack("<ii", y, len(data)) + data for y in rows]
    offsets = len(head) + 8 * len(chunks) + np.arange(len(chunks), dtype=np.int64) * len(chunks[0])
    with open(path, "wb") as fh:
        fh.write(head)
        fh.write(offsets.astype("<u8").tobytes())
        fh.write(b"".join(chunks))
