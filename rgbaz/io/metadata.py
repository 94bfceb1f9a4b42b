"""Header attributes carried from the inputs to the outputs, byte for byte.

docs/metadata.md has the rules in full.  In short:

* Reading: :func:`layer_attributes` turns one part's header (parsed by
  :mod:`rgbaz.io.exrheader`) into ``Layer.attributes``: every attribute but
  the ones that describe the file's layout (:data:`LAYOUT`).  Each value is
  the decoded Python value (``str``, ``int``, ``float``, tuples, numpy
  matrices: what the operations read, e.g. the camera matrices) *tagged*
  with the EXR type and the bytes it was read with.  Types rgbaz does not
  decode (``preview``, ``bytes``, ``idmanifest``, a studio's opaque types)
  are a :class:`RawAttribute`.  Tagged strings, numbers and tuples are
  immutable, so an operation that wants another value sets a new one; a
  tagged matrix is written from its values with the type it was read with
  (exact, and right even if it was edited in place).
* Writing: :func:`output_records` gives the ``(name, type, bytes)`` records
  an output part carries: tagged values and :class:`RawAttribute` exactly as
  read, new values (an operation's, or a caller's) encoded with the type the
  OpenEXR standard gives their name, else one inferred from the value.
  Attributes that no longer describe the output are left out or rewritten
  (:data:`LAYOUT`, :data:`STALE`, ``name`` of a single part), and every
  output says who wrote it: ``Software`` = ``rgbaz VERSION`` and, when the
  caller gives it, ``rgbaz:commandLine``.
* ``--metadata-from``: :func:`merge_source` puts another input's
  attributes in place of those the layer carried, keeping what the
  operation itself set (untagged values).

The flat EXR writer hands the records to the OpenEXR bindings as one
placeholder of the right size (:func:`reserve`) and writes them over it
(:func:`fill_reserved`): the bindings cannot express every attribute type,
and writing over a placeholder moves no pixel data.  The deep writer puts the
records in its own header.

>>> import struct
>>> v = tag(24.0, "float", struct.pack("<f", 24.0))
>>> v == 24.0, encode("framesPerSecondGuess", v)[0], encode("x", 24.0)[0]
(True, 'float', 'float')
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ..core.errors import WorkError
from .exrwrite import attribute

#: attributes that describe how a file is laid out, not the image: never carried (the writers set them)
LAYOUT = frozenset({"channels", "compression", "dataWindow", "displayWindow", "lineOrder", "type",
                    "chunkCount", "version", "tiles", "maxSamplesPerPixel", "deepImageState"})
#: attributes of an input that an output would misstate: the input's thumbnail, the compression
#: settings of a file that is not the output, and the stamps every output gets anew
STALE = frozenset({"preview", "dwaCompressionLevel", "zipCompressionLevel", "Software", "rgbaz:commandLine"})
#: the three attributes OpenEXR requires of every header; the flat writer passes them to the bindings
REQUIRED_VIEWING = {"pixelAspectRatio": "float", "screenWindowCenter": "v2f", "screenWindowWidth": "float"}

#: the attribute that records the command line of the rgbaz run that wrote a file
COMMAND_LINE = "rgbaz:commandLine"
#: the placeholder attribute the flat writer reserves space with (never left in a finished file)
RESERVED = "rgbaz:reserved"
#: the layer attribute that holds a multi-part multi-view input's layout (:mod:`rgbaz.io.views`):
#: how an output is cut into parts again, never written as an attribute
PARTS = "rgbaz:parts"

#: types of the OpenEXR standard attributes (ImfStandardAttributes.h), used for values an operation sets
STANDARD_TYPES = {
    "chromaticities": "chromaticities", "whiteLuminance": "float", "adoptedNeutral": "v2f",
    "renderingTransform": "string", "lookModTransform": "string", "xDensity": "float", "owner": "string",
    "comments": "string", "capDate": "string", "utcOffset": "float", "longitude": "float",
    "latitude": "float", "altitude": "float", "focus": "float", "expTime": "float", "aperture": "float",
    "isoSpeed": "float", "envmap": "envmap", "keyCode": "keycode", "timeCode": "timecode",
    "wrapmodes": "string", "framesPerSecond": "rational", "multiView": "stringvector",
    "worldToCamera": "m44f", "worldToNDC": "m44f", "originalDataWindow": "box2i", "view": "string",
    "name": "string", "pixelAspectRatio": "float", "screenWindowWidth": "float",
    "screenWindowCenter": "v2f", "imageCounter": "int", "reelName": "string", "Software": "string",
    COMMAND_LINE: "string",
}


@dataclass(frozen=True)
class RawAttribute:
    """An attribute rgbaz does not decode, kept as the file stores it: its type name and value bytes."""

    type: str
    data: bytes


# --------------------------------------------------------------------------- tagged values

class _Tagged:
    """Mixin: ``exr_type`` and ``exr_data``, the type and bytes the value was read with."""


class _Str(_Tagged, str):
    pass


class _Int(_Tagged, int):
    pass


class _Float(_Tagged, float):
    pass


class _Tuple(_Tagged, tuple):
    pass


class _Matrix(_Tagged, np.ndarray):
    """A matrix read from a file; arrays derived from it (views, arithmetic) carry no tag."""


_TAGGED = {str: _Str, int: _Int, float: _Float, tuple: _Tuple}


def tag(value, typ: str, data: bytes):
    """``value`` remembering that it was read as ``typ`` with bytes ``data``
    (a :class:`RawAttribute` when the value is not one rgbaz decodes)."""
    if isinstance(value, np.ndarray):
        out = np.array(value).view(_Matrix)
    elif isinstance(value, list):
        out = _Tuple(value)
    else:
        cls = _TAGGED.get(type(value))
        if cls is None:
            return RawAttribute(typ, bytes(data))
        out = cls(value)
    out.exr_type, out.exr_data = typ, bytes(data)
    return out


def is_carried(value) -> bool:
    """True for a value read from a file (tagged or raw), False for one an operation set."""
    return isinstance(value, RawAttribute) or getattr(value, "exr_data", None) is not None


# --------------------------------------------------------------------------- encoding

def _floats(value, n: int, code: str) -> bytes:
    arr = np.asarray(value, dtype=np.float64).ravel()
    if arr.size != n:
        raise ValueError(f"{arr.size} values, not {n}")
    return arr.astype(code).tobytes()


def _ints(value, n: int, code: str = "<i4") -> bytes:
    arr = np.asarray(value).ravel()
    if arr.size != n or arr.dtype.kind not in "iub":
        raise ValueError(f"not {n} integers")
    return arr.astype(code).tobytes()


def _rational(value) -> bytes:
    if isinstance(value, (tuple, list)) and len(value) == 2:
        num, den = int(value[0]), int(value[1])
    else:
        from fractions import Fraction  # here: fractions imports decimal (start-up of every command)

        f = Fraction(float(value)).limit_denominator(1 << 20)
        num, den = f.numerator, f.denominator
    return struct.pack("<iI", num, den)


def multiview_attribute(views) -> object:
    """The ``multiView`` header attribute (a stringvector) listing ``views``, the default view first."""
    views = tuple(views)
    return tag(views, "stringvector", _stringvector(views))


def _stringvector(value) -> bytes:
    if isinstance(value, str) or not all(isinstance(s, str) for s in value):
        raise ValueError("not a list of strings")
    return b"".join(struct.pack("<i", len(b)) + b for b in (s.encode("utf-8") for s in value))


_PACK = {
    "string": lambda v: v.encode("utf-8") if isinstance(v, str) else _fail(),
    "int": lambda v: struct.pack("<i", v),
    "float": lambda v: struct.pack("<f", v),
    "double": lambda v: struct.pack("<d", v),
    "v2i": lambda v: _ints(v, 2), "v3i": lambda v: _ints(v, 3), "box2i": lambda v: _ints(v, 4),
    "v2f": lambda v: _floats(v, 2, "<f4"), "v3f": lambda v: _floats(v, 3, "<f4"),
    "v2d": lambda v: _floats(v, 2, "<f8"), "v3d": lambda v: _floats(v, 3, "<f8"),
    "box2f": lambda v: _floats(v, 4, "<f4"),
    "m33f": lambda v: _floats(v, 9, "<f4"), "m33d": lambda v: _floats(v, 9, "<f8"),
    "m44f": lambda v: _floats(v, 16, "<f4"), "m44d": lambda v: _floats(v, 16, "<f8"),
    "chromaticities": lambda v: _floats(v, 8, "<f4"),
    "floatvector": lambda v: np.asarray(v, dtype="<f4").ravel().tobytes(),
    "rational": _rational,
    "stringvector": _stringvector,
    "timecode": lambda v: _ints(v, 2, "<u4"),
    "keycode": lambda v: _ints(v, 7),
    "envmap": lambda v: bytes((int(v),)),
}


def _fail():
    raise ValueError("wrong kind of value")


def _infer(value) -> str | None:
    """The EXR type of a value an operation set, by its kind and shape."""
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, str):
        return "string"
    if isinstance(value, (int, np.integer)):
        return "int" if -2**31 <= int(value) < 2**31 else None
    if isinstance(value, (float, np.floating)):
        return "float"
    if isinstance(value, (list, tuple)) and value and all(isinstance(s, str) for s in value):
        return "stringvector"
    if isinstance(value, (np.ndarray, list, tuple)):
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError):
            return None
        if arr.dtype.kind not in "fiu":
            return None
        by_size = {16: "m44f", 9: "m33f"}
        if arr.size in by_size and arr.ndim in (1, 2):
            return by_size[arr.size]
        if arr.shape in ((2,), (3,)):
            return ("v2" if arr.size == 2 else "v3") + ("f" if arr.dtype.kind == "f" else "i")
    return None


def encode(name: str, value) -> tuple[str, bytes] | None:
    """``(type, bytes)`` of one attribute value, None when it has no EXR form.

    A value read from a file is written as it was read; another value gets
    the type the OpenEXR standard gives ``name``, else one inferred from the
    value (str, int, float, list of str, 2-, 3-, 9- or 16-element arrays).

    >>> encode("worldToCamera", np.eye(4))[0], encode("custom", [1.5, 2.0])[0], encode("n", ["a"])[0]
    ('m44f', 'v2f', 'stringvector')
    >>> encode("framesPerSecond", 24.0)
    ('rational', b'\\x18\\x00\\x00\\x00\\x01\\x00\\x00\\x00')
    """
    if isinstance(value, RawAttribute):
        return value.type, value.data
    data = getattr(value, "exr_data", None)
    if data is not None:
        if isinstance(value, _Matrix):  # the values, which may have been edited, in the type read
            try:
                return value.exr_type, _PACK[value.exr_type](value)
            except (KeyError, ValueError, TypeError):
                pass
        return value.exr_type, data
    typ = STANDARD_TYPES.get(name) or _infer(value)
    if typ is None:
        return None
    try:
        return typ, _PACK[typ](value)
    except (KeyError, ValueError, TypeError, OverflowError, struct.error):
        typ = _infer(value)
        if typ is None or typ == STANDARD_TYPES.get(name):
            return None
        return typ, _PACK[typ](value)


# --------------------------------------------------------------------------- reading

def layer_attributes(part, *, view: str | None = None) -> dict:
    """``Layer.attributes`` of one parsed part (:class:`rgbaz.io.exrheader.Part`): every attribute
    but :data:`LAYOUT`, tagged (:func:`tag`).

    ``view`` is the view a selection of a single-part multi-view file read
    (its channels become the layer's unprefixed ones): ``multiView`` is
    rewritten to name that view alone, so the output does not claim views it
    does not hold.
    """
    out = {}
    for name, data in part.raw_attributes.items():
        if name in LAYOUT:
            continue
        typ = part.attr_types[name]
        value = part.attributes[name]
        if typ == "stringvector" and isinstance(value, list):
            value = tuple(value)
        out[name] = tag(value, typ, data) if not isinstance(value, bytes) else RawAttribute(typ, data)
    views = out.get("multiView")
    if isinstance(views, tuple) and views:
        chosen = view if view in views else views[0]
        out["multiView"] = multiview_attribute((chosen,))
    return out


def selected_view(views, prefix: str) -> str | None:
    """The view a channel-prefix selection of a multi-view part reads: the prefix's last component
    when it names a view (``left.`` or ``forward.left.``), else the default (first) view.

    >>> selected_view(("right", "left"), "left."), selected_view(("right", "left"), "disparityL.")
    ('left', 'right')
    """
    if not views:
        return None
    last = prefix.rstrip(".").rsplit(".", 1)[-1]
    return last if last in views else views[0]


def merge_source(attributes: dict, source: dict | None) -> dict:
    """``source``'s attributes (``--metadata-from``'s input, as
    :func:`rgbaz.io.read_attributes` reads them) in place of the ones
    ``attributes`` carried from its own input, keeping those an operation set
    (untagged values win); ``attributes`` itself when ``source`` is None."""
    attributes = attributes or {}
    if source is None:
        return attributes
    return {**source, **{k: v for k, v in attributes.items() if not is_carried(v)}}


# --------------------------------------------------------------------------- writing

def _software() -> str:
    from .. import __version__

    return f"rgbaz {__version__}"


def output_records(attributes: dict, *, command_line: str | None = None, part_name: str | None = None,
                   multipart: bool = False, skip=()) -> list[tuple[str, str, bytes]]:
    """The ``(name, type, bytes)`` records an output part carries, sorted by name.

    Leaves out :data:`LAYOUT`, :data:`STALE`, OpenImageIO's run-time
    ``oiio:`` hints, ``name`` of a single-part output (``part_name`` names a
    part of a multi-part one), ``multiView`` in a multi-part output (its
    parts say their ``view``) and the names in ``skip``; adds ``Software``
    and, when given, ``rgbaz:commandLine``.
    """
    attrs = {k: v for k, v in (attributes or {}).items()
             if k not in LAYOUT and k not in STALE and k not in skip and not k.startswith("oiio:")
             and k != "name" and k != PARTS and not (multipart and k == "multiView")}
    attrs["Software"] = _software()
    if command_line:
        attrs[COMMAND_LINE] = command_line
    if part_name is not None:
        attrs["name"] = part_name
    out = []
    for name in sorted(attrs):
        enc = encode(name, attrs[name])
        # names are bytes read as latin-1 (exrheader), so latin-1 writes a carried name back exactly
        if enc is not None and 0 < len(name) < 256 and 0 < len(enc[0]) < 256 and _latin1(name):
            out.append((name, enc[0], enc[1]))
    return out


def _latin1(name: str) -> bool:
    try:
        name.encode("latin-1")
    except UnicodeEncodeError:
        return False
    return True


def pack_records(records) -> bytes:
    """Records as a header stores them (:func:`rgbaz.io.exrwrite.attribute` each)."""
    return b"".join(attribute(n, t, d) for n, t, d in records)


def needs_long_names(records) -> bool:
    """True when a name or type is longer than 31 bytes (the version field's long-names flag)."""
    return any(len(n) > 31 or len(t) > 31 for n, t, _ in records)


def required_viewing(attributes: dict) -> dict:
    """The carried pixelAspectRatio and screen window as plain values for the OpenEXR bindings
    (which write those three themselves), those of the right type only."""
    out = {}
    for name, typ in REQUIRED_VIEWING.items():
        enc = encode(name, attributes.get(name)) if name in (attributes or {}) else None
        if enc is None or enc[0] != typ:
            continue
        values = struct.unpack("<2f" if typ == "v2f" else "<f", enc[1])
        if all(np.isfinite(values)):
            out[name] = np.array(values, np.float32) if typ == "v2f" else values[0]
    return out


_PLACEHOLDER_OVERHEAD = len(RESERVED) + 1 + len("string") + 1 + 4


def reserve(packed: bytes) -> str:
    """The string value of a :data:`RESERVED` attribute exactly as long as the ``packed`` records."""
    n = len(packed) - _PLACEHOLDER_OVERHEAD
    if n < 0:  # never: every output carries Software
        raise WorkError("internal error: attribute records shorter than their placeholder")
    return "x" * n


def fill_reserved(path: str, packed_parts: list[bytes], long_names: bool, name: str | None = None) -> None:
    """Write each part's packed records over its :data:`RESERVED` placeholder in the EXR file at
    ``path``, in place (the headers keep their length, so no chunk moves); set the long-names flag
    when a record needs it.  ``name`` is the file errors name (the output, not the temporary).

    An empty file is left alone (the atomic writer's check says nothing was written); one cut short
    before its placeholders is a WorkError (a full disk: the OpenEXR bindings do not say)."""
    budget = 65536 + sum(len(p) for p in packed_parts) + 4096 * len(packed_parts)
    with open(path, "r+b") as fh:
        head = fh.read(budget)
        if not head:
            return
        spans = _placeholders(head, len(packed_parts), name or path, short=len(head) < budget)
        for (start, end), packed in zip(spans, packed_parts, strict=True):
            if end - start != len(packed):
                raise WorkError("internal error: header placeholder has the wrong size", name or path)
            fh.seek(start)
            fh.write(packed)
        if long_names:
            (vfield,) = struct.unpack_from("<I", head, 4)
            fh.seek(4)
            fh.write(struct.pack("<I", vfield | 0x400))


def _placeholders(head: bytes, nparts: int, path: str, short: bool = False) -> list[tuple[int, int]]:
    """Byte spans of the placeholder record in each of the ``nparts`` headers."""
    pos, spans = 8, []
    try:
        for _ in range(nparts):
            found = None
            while True:
                end = head.index(b"\0", pos)
                if end == pos:  # the NUL that ends this header
                    pos += 1
                    break
                name = head[pos:end]
                tend = head.index(b"\0", end + 1)
                (size,) = struct.unpack_from("<i", head, tend + 1)
                stop = tend + 5 + size
                if name == RESERVED.encode():
                    found = (pos, stop)
                pos = stop
            if found is None:
                raise ValueError("no placeholder")
            spans.append(found)
    except (ValueError, struct.error):
        if short:  # the whole file was read and its headers end too soon
            raise WorkError("cannot write: the file was cut short (is the disk full?)", path) from None
        raise WorkError("internal error: written header has no attribute placeholder", path) from None
    return spans


def content_without_command_line(buf: bytes, path: str = "<bytes>") -> bytes:
    """An EXR file's bytes less its ``rgbaz:commandLine`` attribute: what two runs that must write the
    same image (with other ``-o``, ``--threads``, ``--parallel``...) are compared by.

    Each part's header attributes in order, then every byte from the first chunk on (the offset
    tables, which only move with the header's length, are left out).  Bytes that are not an EXR
    file are returned as they are.
    """
    from . import exrheader as eh

    if buf[:4] != eh.MAGIC:
        return buf
    f = eh.parse(buf, path)
    heads = [[(k, p.attr_types[k], bytes(v)) for k, v in p.raw_attributes.items() if k != COMMAND_LINE]
             for p in f.parts]
    start = min((int(o) for p in f.parts for o in p.chunk_offsets.tolist()), default=len(buf))
    return buf[:8] + repr(heads).encode() + buf[start:]
