"""What ``rgbaz info`` reports about an EXR file, as plain data.

:func:`describe` opens a file with OpenImageIO (never numba, so ``rgbaz
info`` starts fast) and returns a JSON-ready dict per file: its parts, the
channels with their types, data and display windows, compression, the
camera attributes (``worldToCamera``, ``worldToNDC``, screen window, pixel
aspect), and, unless ``stats=False``, value statistics of the depth
(``Z``, ``ZBack``) and alpha (``A``, ``AR``, ``AG``, ``AB``) channels of every
layer (``left.Z`` too): finite min/max and counts of finite, NaN, +inf,
-inf and zero values.  The values are the ones stored in the file (an empty
pixel's Z is reported as written, not as the +inf rgbaz uses after reading).
Statistics never cost more than a bounded read: a part with more than
:data:`STATS_PIXELS` pixels is summarised from evenly spaced bands of rows
(``stats_rows`` says how many of how many), unless every row is asked for.

Deep parts add sample statistics, decoded by rgbaz's own deep reader
(:func:`rgbaz.io.deep.read_deep_values`, numpy and zlib; OpenEXR
"Interpreting OpenEXR Deep Pixels"): total samples, max and mean samples
per pixel, pixels with no sample, and a histogram of samples per pixel with
bins 0, 1, 2, 3-4, 5-8, 9-16, ... (powers of two).  The depth and alpha statistics of a deep part
are over all of its samples.

Example (one flat part; numbers abridged)::

    >>> d = describe("beauty.exr")                      # doctest: +SKIP
    >>> d["parts"][0]["data_window"], d["parts"][0]["stats"]["Z"]["max"]   # doctest: +SKIP
    ([0, 0, 63, 47], 12.5)
"""
from __future__ import annotations

import math
import os

import numpy as np

from ..core.errors import InputError
from ..io import choose_part, local_path, open_input, read_channels, spec_channel_types, spec_windows, split_spec
from ..core.limits import check_window
from ..core.model import ALPHA_RGB, DEPTH

#: a part with more pixels than this gets statistics from evenly spaced rows (about 0.3 s of
#: decoding), not from every row: ``info`` must not take minutes and gigabytes to print a header
STATS_PIXELS = 1 << 24

#: channel base names (after the last '.') whose values ``info`` summarises by default
DEPTH_CHANNELS = DEPTH
ALPHA_CHANNELS = ("A",) + ALPHA_RGB

#: header attributes shown under "camera" (OpenImageIO names on the left, EXR names on the right)
_CAMERA_ATTRS = {
    "worldToCamera": "worldToCamera", "worldtocamera": "worldToCamera",
    "worldToNDC": "worldToNDC", "worldtoscreen": "worldToNDC", "worldtondc": "worldToNDC",
    "screenWindowWidth": "screenWindowWidth", "screenWindowCenter": "screenWindowCenter",
    "PixelAspectRatio": "pixelAspectRatio", "pixelAspectRatio": "pixelAspectRatio",
}
#: attributes already shown elsewhere in a part's description
_SHOWN = {"compression", "name", "view", "oiio:subimagename", "oiio:subimages", "openexr:lineOrder",
          "openexr:chunkCount", "oiio:RowsPerChunk"}


# --------------------------------------------------------------------------- values

def listing(files: list[str], frames: str | None):
    """Each file ``info`` is asked about, frame patterns expanded (over ``frames``), with why it cannot
    be described (None: it can): :func:`rgbaz.shot.plan.listing`, the planner's own expansion."""
    from ..shot.plan import listing as expand

    return expand(files, frames)


def channel_stats(values: np.ndarray) -> dict:
    """Counts and finite range of an array of channel values.

    ``min``/``max`` are over the finite values (None when there are none).

    >>> channel_stats(np.array([1.0, np.inf, np.nan, 0.0, -2.0], np.float32))
    {'count': 5, 'finite': 3, 'nan': 1, 'posinf': 1, 'neginf': 0, 'zero': 1, 'min': -2.0, 'max': 1.0}
    """
    v = np.asarray(values).ravel()
    if v.dtype.kind == "u":
        finite = v
        nan = posinf = neginf = 0
    else:
        fin_mask = np.isfinite(v)
        finite = v[fin_mask]
        nan = int(np.count_nonzero(np.isnan(v)))
        posinf = int(np.count_nonzero(v == np.inf))
        neginf = int(np.count_nonzero(v == -np.inf))
    out = {"count": int(v.size), "finite": int(finite.size), "nan": nan, "posinf": posinf,
           "neginf": neginf, "zero": int(np.count_nonzero(v == 0)),
           "min": None, "max": None}
    if finite.size:
        out["min"] = _num(finite.min())
        out["max"] = _num(finite.max())
    return out


def sample_histogram(counts: np.ndarray) -> list[dict]:
    """Pixels per samples-per-pixel bin: 0, 1, 2, 3-4, 5-8, 9-16, ... up to the maximum.

    >>> [(b["min"], b["max"], b["pixels"]) for b in sample_histogram(np.array([0, 1, 1, 3, 4, 9]))]
    [(0, 0, 1), (1, 1, 2), (2, 2, 0), (3, 4, 2), (5, 8, 0), (9, 16, 1)]
    """
    counts = np.asarray(counts, dtype=np.int64).ravel()
    top = int(counts.max()) if counts.size else 0
    bins = [(0, 0), (1, 1)]
    lo = 2
    while lo <= top:
        hi = 2 * lo - 2 if lo > 2 else 2  # 2, 3-4, 5-8, 9-16: (2^k + 1) .. 2^(k+1)
        bins.append((lo, hi))
        lo = hi + 1
    out = []
    for lo, hi in bins:
        n = int(np.count_nonzero((counts >= lo) & (counts <= hi)))
        out.append({"min": lo, "max": hi, "pixels": n})
    return out


def _num(x):
    """A JSON-safe number: Python int/float, None for NaN and infinities."""
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    f = float(x)
    return f if math.isfinite(f) else None


def _json_value(v):
    """An OpenImageIO attribute value as JSON data (tuples become lists, matrices 4x4 lists)."""
    if isinstance(v, (str, bool)) or v is None:
        return v
    if isinstance(v, (int, float, np.integer, np.floating)):
        return _num(v)
    if isinstance(v, np.ndarray):
        return [_json_value(x) for x in v.tolist()]
    if isinstance(v, (tuple, list)):
        return [_json_value(x) for x in v]
    return str(v)


# --------------------------------------------------------------------------- parts

def _base(channel: str) -> str:
    return channel.rsplit(".", 1)[-1]


def _layer_name(channel: str) -> str:
    return channel.rsplit(".", 1)[0] if "." in channel else ""


def _part_type(spec) -> str:
    tiled = spec.tile_width > 0
    if spec.deep:
        return "deeptile" if tiled else "deepscanline"
    return "tiledimage" if tiled else "scanlineimage"


def _camera_and_attributes(spec) -> tuple[dict, dict]:
    camera, other = {}, {}
    for a in spec.extra_attribs:
        name = a.name
        if name in _SHOWN:
            continue
        value = _json_value(a.value)
        if name in _CAMERA_ATTRS:
            key = _CAMERA_ATTRS[name]
            if key in ("worldToCamera", "worldToNDC"):
                if isinstance(value, list) and len(value) == 16:
                    value = [value[r * 4:(r + 1) * 4] for r in range(4)]
            camera[key] = value
        elif str(a.type) in ("matrix", "matrix44", "matrixd"):
            # other 4x4 matrices are camera-like too (e.g. a renderer's worldToScreen)
            if isinstance(value, list) and len(value) == 16:
                value = [value[r * 4:(r + 1) * 4] for r in range(4)]
            camera[name] = value
        elif not name.startswith("oiio:"):
            other[name] = value
    return camera, other


def _wanted_channels(names: list[str], all_channels: bool) -> list[int]:
    if all_channels:
        return list(range(len(names)))
    return [i for i, n in enumerate(names) if _base(n) in DEPTH_CHANNELS + ALPHA_CHANNELS]


def row_bands(spec, budget: int | None) -> list[tuple[int, int]] | None:
    """The rows ``info`` reads for statistics: None for all of them (the part has at most ``budget``
    pixels, or ``budget`` is None), else evenly spaced bands ``[y0, y1)`` of whole chunks with at
    most ``budget`` pixels in all (at least one band; [] when one band alone is 4x the budget).

    >>> class Spec: y, width, height, tile_height = 0, 1000, 1000, 1
    ...
    >>> row_bands(Spec, 10**6) is None, row_bands(Spec, 100000)[:3]
    (True, [(0, 1), (10, 11), (20, 21)])
    """
    h, w = spec.height, spec.width
    if budget is None or h * w <= budget:
        return None
    step = spec.tile_height or _rows_per_chunk(spec)
    if w * step > 4 * budget:
        return []
    nbands = -(-h // step)
    want = max(1, budget // (w * step))
    picks = sorted({round(k * (nbands - 1) / max(want - 1, 1)) for k in range(want)}) if want > 1 else [0]
    return [(spec.y + k * step, min(spec.y + (k + 1) * step, spec.y + h)) for k in picks]


def _rows_per_chunk(spec) -> int:
    n = spec.getattribute("oiio:RowsPerChunk")
    if isinstance(n, int) and n > 0:
        return n
    from ..io.exrheader import LINES_PER_CHUNK

    return LINES_PER_CHUNK.get(str(spec.getattribute("compression") or "").split(":")[0], 1)


def _read_band(inp, subimage: int, spec, y0: int, y1: int, types: list[str], path: str) -> list[np.ndarray]:
    """Every channel of rows ``[y0, y1)``, each in its stored type (runs of one type are read at once)."""
    from ..io.quiet import library_output

    out: list[np.ndarray | None] = [None] * len(types)
    i = 0
    while i < len(types):
        j = i
        while j + 1 < len(types) and types[j + 1] == types[i]:
            j += 1
        fmt = types[i] if types[i] in ("half", "uint") else "float"
        with library_output():
            if spec.tile_width:
                data = inp.read_tiles(subimage, 0, spec.x, spec.x + spec.width, y0, y1, 0, 1, i, j + 1, fmt)
            else:
                data = inp.read_scanlines(subimage, 0, y0, y1, 0, i, j + 1, fmt)
        if data is None:
            import OpenImageIO as oiio

            msg = (inp.geterror() or oiio.geterror() or "").strip().splitlines()
            raise InputError(msg[0] if msg and msg[0] else "pixel data cannot be read (damaged file?)", path)
        data = np.asarray(data).reshape(y1 - y0, spec.width, j + 1 - i)
        for k in range(i, j + 1):
            out[k] = data[:, :, k - i]
        i = j + 1
    return out


def _flat_stats(inp, subimage: int, spec, path: str, all_channels: bool,
                bands: list[tuple[int, int]] | None) -> dict:
    names = list(spec.channelnames)
    types = spec_channel_types(spec)
    idx = _wanted_channels(names, all_channels)
    if not names or spec.width == 0 or spec.height == 0:
        return {}
    # every channel is decoded, not only the summarised ones: info doubles as an integrity
    # check (a file with damaged pixel chunks is an error, even when only RGB is damaged)
    if bands is None:
        arrays = read_channels(inp, subimage, list(range(len(names))), types, path)
    else:
        read = [_read_band(inp, subimage, spec, y0, y1, types, path) for y0, y1 in bands]
        arrays = {i: np.concatenate([b[i].ravel() for b in read]) if read else np.zeros(0)
                  for i in range(len(names))}
    return {names[i]: channel_stats(arrays[i]) for i in idx}


def _deep_stats(inp, subimage: int, spec, path: str, all_channels: bool,
                bands: list[tuple[int, int]] | None) -> tuple[dict, dict]:
    """Sample counts and value statistics of a deep part, decoded by rgbaz's own deep reader
    (numpy and zlib: no numba, no per-sample calls); OpenImageIO's reader for bands of rows of a
    large part and for the layouts rgbaz's reader does not decode (mip-mapped deep tiles,
    sub-sampled channels)."""
    from ..io.deep import read_deep_values

    names = list(spec.channelnames)
    wanted = [names[c] for c in _wanted_channels(names, all_channels)]
    got = read_deep_values(path, subimage, wanted) if bands is None else None
    if got is None:
        return _deep_stats_oiio(inp, subimage, spec, path, all_channels, bands)
    counts, values = got
    if counts.size != spec.width * spec.height:
        raise InputError(f"deep data has {counts.size} pixels, the data window {spec.width * spec.height}", path)
    # half is summarised as float32, uint as uint (as in flat parts; OpenImageIO's deep_value gives a
    # uint channel's values as tiny floats, so the old per-sample path reported those)
    stats = {n: channel_stats(v.astype(np.float32) if v.dtype == np.float16 else v) for n, v in values.items()}
    return _sample_summary(counts), stats


def _sample_summary(counts: np.ndarray) -> dict:
    npix = counts.size
    total = int(counts.sum())
    return {
        "total": total,
        "max_per_pixel": int(counts.max()) if npix else 0,
        "mean_per_pixel": total / npix if npix else 0.0,
        "empty_pixels": int(np.count_nonzero(counts == 0)),
        "histogram": sample_histogram(counts),
    }


def _deep_data(inp, subimage: int, spec, path: str, y0: int | None = None, y1: int | None = None):
    import OpenImageIO as oiio

    from ..io.quiet import library_output

    with library_output():
        if y0 is None:
            data = inp.read_native_deep_image(subimage, 0)
        else:
            data = inp.read_native_deep_scanlines(subimage, 0, y0, y1, 0, 0, spec.nchannels)
    if data is None or not data.initialized:
        msg = (inp.geterror() or oiio.geterror() or "").strip().splitlines()
        raise InputError(msg[0] if msg and msg[0] else "deep pixel data cannot be read (damaged file?)",
                         path)
    rows = spec.height if y0 is None else y1 - y0
    if data.pixels != spec.width * rows:
        raise InputError(f"deep data has {data.pixels} pixels, the data window {spec.width * rows}", path)
    return data


def _deep_stats_oiio(inp, subimage: int, spec, path: str, all_channels: bool,
                     bands: list[tuple[int, int]] | None) -> tuple[dict, dict]:
    """:func:`_deep_stats` through OpenImageIO's deep reader, one call per sample."""
    chunks = [_deep_data(inp, subimage, spec, path)] if bands is None else \
        [_deep_data(inp, subimage, spec, path, y0, y1) for y0, y1 in bands]
    per = [np.fromiter((d.samples(p) for p in range(d.pixels)), dtype=np.int64, count=d.pixels) for d in chunks]
    counts = np.concatenate(per) if per else np.zeros(0, np.int64)
    total = int(counts.sum())
    names = list(spec.channelnames)
    types = spec_channel_types(spec)
    stats = {}
    for c in _wanted_channels(names, all_channels):
        # DeepData has no bulk accessor in the Python bindings: one call per sample (~0.3 us each)
        values = np.fromiter((d.deep_value(int(p), c, s) for d, n in zip(chunks, per, strict=True)
                              for p in np.flatnonzero(n) for s in range(n[p])),
                             dtype=np.float32 if types[c] == "half" else np.float64, count=total)
        stats[names[c]] = channel_stats(values)
    return _sample_summary(counts), stats


def channel_kinds(names, types, attributes: dict) -> dict:
    """How the operators carry the channels beyond the part's beauty (R G B A Z; another view's beauty
    is carried as its channels are): name -> ``colour`` or ``data`` (:mod:`rgbaz.core.channels`,
    default rules)."""
    from ..core.channels import BEAUTY, ChannelRules

    rules = ChannelRules()
    out = {}
    for n, t in zip(names, types, strict=True):
        if n in BEAUTY or n == "Y":
            continue
        out[n] = rules.kind(n, t, attributes)
    return out


def describe_part(inp, subimage: int, path: str, *, stats: bool = True, all_channels: bool = False,
                  stats_pixels: int | None = STATS_PIXELS) -> dict:
    """One part (OpenImageIO subimage) of an open file as a dict; see :func:`describe`."""
    if not inp.seek_subimage(subimage, 0):
        raise InputError(f"part {subimage} cannot be read", path)
    spec = inp.spec()
    data_w, disp_w = spec_windows(spec)
    names = list(spec.channelnames)
    types = spec_channel_types(spec)
    if len(types) != len(names):
        raise InputError("channel list and channel types disagree (damaged header?)", path)
    layers: dict[str, list[str]] = {}
    for n in names:
        layers.setdefault(_layer_name(n), []).append(_base(n))
    camera, attributes = _camera_and_attributes(spec)
    part = {
        "index": subimage,
        "name": spec.getattribute("name") or spec.getattribute("oiio:subimagename") or None,
        "view": spec.getattribute("view") or None,
        "type": _part_type(spec),
        "deep": bool(spec.deep),
        "compression": spec.getattribute("compression") or None,
        "line_order": spec.getattribute("openexr:lineOrder") or None,
        "tiles": [spec.tile_width, spec.tile_height] if spec.tile_width > 0 else None,
        "data_window": data_w.as_list(),
        "display_window": disp_w.as_list(),
        "width": data_w.width,
        "height": data_w.height,
        "data_inside_display": data_w.intersect(disp_w) == data_w,
        "channels": [{"name": n, "type": t} for n, t in zip(names, types, strict=True)],
        "layers": layers,
        "camera": camera,
        "attributes": attributes,
        "channel_kinds": channel_kinds(names, types, attributes),
        "has_z": "Z" in names,
        "format": inp.format_name(),
    }
    if part["format"] != "openexr":  # a plate: how the readers make it linear (rgbaz.io.plates)
        from ..io.texture import encoding

        part["colorspace"] = spec.get_string_attribute("oiio:ColorSpace", "") or None
        part["encoding"] = encoding(spec)
    if stats:
        bands = row_bands(spec, stats_pixels)
        if bands is None:
            check_window(data_w, path, bytes_per_pixel=sum(4 for _ in names) * 2)
        elif bands:
            part["stats_rows"] = {"read": sum(y1 - y0 for y0, y1 in bands), "of": data_w.height}
        else:
            part["stats_rows"] = {"read": 0, "of": data_w.height}
        if bands == []:
            part["stats"] = {}
        elif spec.deep:
            part["samples"], part["stats"] = _deep_stats(inp, subimage, spec, path, all_channels, bands)
        else:
            part["stats"] = _flat_stats(inp, subimage, spec, path, all_channels, bands)
    return part


def _open_plate(path: str):
    """An image in another format (a plate, :mod:`rgbaz.io.plates`) opened with OpenImageIO, or None
    (an EXR file, or one OpenImageIO cannot read either: the EXR checks say what is wrong)."""
    from ..io.plates import is_plate

    if not is_plate(path):
        return None
    import OpenImageIO as oiio

    from ..io.quiet import library_output
    with library_output():
        inp = oiio.ImageInput.open(local_path(path))
    if inp is None:
        oiio.geterror()  # retrieved, or OpenImageIO prints it at exit; the EXR checks say what is wrong
        return None
    return inp


def describe(path: str, *, stats: bool = True, all_channels: bool = False,
             stats_pixels: int | None = STATS_PIXELS) -> dict:
    """Describe the EXR file ``path`` (``-`` = standard input) as a JSON-ready dict.

    Keys: ``file``, ``bytes``, ``multipart``, ``deep`` (any part deep) and
    ``parts`` (see the module docstring).  ``stats=False`` reads the headers
    only; ``all_channels`` summarises every channel, not only depth and alpha.
    ``FILE:NAME`` selects as every command does (a part, a view or a channel
    prefix, :func:`rgbaz.io.choose_part`): only that part is described, and
    for a prefix only its channels (``selection`` says which).
    A part with more than ``stats_pixels`` pixels gets its statistics from
    evenly spaced bands of rows (:func:`row_bands`; the part's
    ``stats_rows`` says how many were read); None reads every row (within
    :func:`rgbaz.core.limits.max_pixels`).
    Raises :class:`~rgbaz.core.errors.InputError` for unreadable or damaged files.
    """
    spec = path
    path, name = split_spec(spec)
    inp = _open_plate(path) if name is None else None
    if inp is None:
        inp = open_input(path)
    try:
        parts = []
        if name is not None:
            choice = choose_part(inp, path, name)
            part = describe_part(inp, choice.subimage, path, stats=stats, all_channels=all_channels,
                                 stats_pixels=stats_pixels)
            views = choice.spec.getattribute("multiView") or ()
            if choice.prefix:
                part = _only_channels(part, lambda c: c.startswith(choice.prefix))
            elif name in views:
                # the default view of a multi-view part: not the channels of the other views, whose
                # names have the view as their last but one component (OpenEXR's ImfMultiView)
                others = set(views) - {name}
                part = _only_channels(part, lambda c: "." not in c or c.split(".")[-2] not in others)
            parts.append(part)
        n = 0
        while name is None and inp.seek_subimage(n, 0):
            parts.append(describe_part(inp, n, path, stats=stats, all_channels=all_channels,
                                       stats_pixels=stats_pixels))
            n += 1
        if not parts:
            raise InputError("no image parts", path)
        combined = name is None and len(parts) > 1 and bool(_combined_views(inp, len(parts)))
    finally:
        inp.close()
    out = {
        "file": path,
        "bytes": os.path.getsize(local_path(path)),
        "multipart": len(parts) > 1,
        "deep": any(p["deep"] for p in parts),
        "parts": parts,
    }
    if name is not None:
        out["selection"] = name
    views = _part_views(parts)
    if views:
        out["views"] = views
        out["views_combined"] = combined
    return out


def _combined_views(inp, n: int) -> tuple:
    """The views the readers composite together in a multi-part file (:func:`rgbaz.io.views.file_views`)."""
    from ..io.views import file_views

    specs = []
    for i in range(n):
        inp.seek_subimage(i, 0)
        specs.append(inp.spec())
    return file_views(specs)


def _part_views(parts: list) -> list[str]:
    """The views of a multi-part file whose parts say their ``view`` (the first part's first: the
    default view, the one the readers composite as the beauty; rgbaz.io.views), ``[]`` otherwise.
    A part of a view whose Z is in another part of the view is marked (``view_has_z``)."""
    if len(parts) < 2:
        return []
    views = list(dict.fromkeys(p["view"] for p in parts if p["view"]))
    with_z = {p["view"] for p in parts if p["view"] and p.get("has_z")}
    for p in parts:
        if p["view"]:
            p["view_has_z"] = p["view"] in with_z
    return views


def _only_channels(part: dict, keep) -> dict:
    """``part`` with only the channels ``keep(name)`` accepts (and their layers and statistics)."""
    names = [c["name"] for c in part["channels"] if keep(c["name"])]
    layers: dict[str, list[str]] = {}
    for n in names:
        layers.setdefault(_layer_name(n), []).append(_base(n))
    part = dict(part, channels=[c for c in part["channels"] if c["name"] in names], layers=layers)
    if "stats" in part:
        part["stats"] = {k: v for k, v in part["stats"].items() if k in names}
    if "channel_kinds" in part:
        part["channel_kinds"] = {k: v for k, v in part["channel_kinds"].items() if k in names}
    return part


# --------------------------------------------------------------------------- text

def _g(x) -> str:
    return "-" if x is None else f"{x:.6g}"


def _stats_line(name: str, s: dict) -> str:
    rng = f"{_g(s['min'])} .. {_g(s['max'])}" if s["finite"] else "no finite values"
    extra = [f"{k} {s[k]}" for k in ("nan", "posinf", "neginf") if s[k]]
    tail = f" ({', '.join(extra)})" if extra else ""
    return f"    {name}: {rng}, {s['finite']} finite of {s['count']}{tail}"


def _window(w: list[int]) -> str:
    return f"({w[0]},{w[1]})-({w[2]},{w[3]})"


def format_text(desc: dict) -> str:
    """A human-readable summary of one :func:`describe` result."""
    parts = desc["parts"]
    title = f"{desc['file']}:{desc['selection']}" if desc.get("selection") else desc["file"]
    lines = [f"{title}: {len(parts)} part{'s' if len(parts) != 1 else ''}, {desc['bytes']} bytes"]
    if desc.get("views"):
        v = desc["views"]
        line = f"  views: {v[0]} (default)" + "".join(f", {x}" for x in v[1:])
        if desc.get("views_combined"):
            shared = [p["name"] or str(p["index"]) for p in parts if not p["view"]]
            line += "; every view composited with its own alpha and Z"
            line += f"; shared by every view: {', '.join(shared)}" if shared else ""
        else:
            line += "; composited one view at a time (FILE:VIEW)"
        lines.append(line)
    for p in parts:
        title = f"  part {p['index']}"
        if p["name"]:
            title += f" '{p['name']}'"
        if p["view"]:
            title += f" (view {p['view']})"
        tiles = f" {p['tiles'][0]}x{p['tiles'][1]} tiles," if p["tiles"] else ""
        how = p["compression"] or p.get("format")  # a plate: its format, it has no EXR compression
        lines.append(f"{title}: {p['type']},{tiles} {how}, {p['width']}x{p['height']}")
        outside = "" if p["data_inside_display"] else " (data outside display)"
        lines.append(f"    data window {_window(p['data_window'])}, display window "
                     f"{_window(p['display_window'])}{outside}")
        chans = []
        for layer, bases in p["layers"].items():
            typed = [c for c in p["channels"] if _layer_name(c["name"]) == layer]
            # runs of one type: "R G B A half, Z float" says which channel has which type
            runs: list[tuple[str, list[str]]] = []
            for base, c in zip(bases, typed, strict=True):
                if runs and runs[-1][0] == c["type"]:
                    runs[-1][1].append(base)
                else:
                    runs.append((c["type"], [base]))
            label = f"{layer}." if layer else ""
            sep = "," if layer else " "
            body = ", ".join(f"{sep.join(names)} {kind}" for kind, names in runs)
            chans.append(f"{label}{{{body}}}" if layer else body)
        lines.append(f"    channels ({len(p['channels'])}): " + "; ".join(chans))
        kinds = p.get("channel_kinds") or {}
        for kind, label in (("colour", "colour-like (composited as RGB)"), ("data", "data (front-most value)")):
            these = [n for n, k in kinds.items() if k == kind]
            if these:
                lines.append(f"    {label}: {' '.join(these)}")
        if not p.get("has_z", True) and not p["deep"] and not p.get("view_has_z"):
            lines.append("    no Z in this part: a layer without Z is refused by zmin and comp"
                         if p.get("format", "openexr") == "openexr" else
                         "    a plate without Z: infinitely far for zmin and comp")
        if p.get("encoding"):
            said = f" (oiio:ColorSpace {p['colorspace']})" if p.get("colorspace") else ""
            lines.append(f"    read as {p['encoding']}{said}, made linear (--input-colorspace overrides)"
                         if p["encoding"] != "linear" else f"    read as linear{said}")
        if "samples" in p:
            s = p["samples"]
            hist = ", ".join(f"{b['min']}{'' if b['min'] == b['max'] else '-' + str(b['max'])}: {b['pixels']}"
                             for b in s["histogram"])
            lines.append(f"    deep samples: {s['total']} total, max {s['max_per_pixel']}, mean "
                         f"{s['mean_per_pixel']:.4g} per pixel, {s['empty_pixels']} empty pixels")
            lines.append(f"    samples per pixel: {hist}")
        for name, st in (p.get("stats") or {}).items():
            lines.append(_stats_line(name, st))
        if p.get("stats_rows"):
            r = p["stats_rows"]
            lines.append(f"    statistics from {r['read']} of {r['of']} rows, evenly spaced (--full-stats: all rows)"
                         if r["read"] else "    statistics: none (a row is too wide to sample; --full-stats reads all)")
        for name, value in p["camera"].items():
            lines.append(f"    {name}: {_text_value(value)}")
        # every other attribute too, as --json gives them (Copyright, owner, frame rate, custom ones)
        for name, value in (p.get("attributes") or {}).items():
            lines.append(f"    {name}: {_text_value(value)}")
    return "\n".join(lines)


def _text_value(value) -> str:
    """An attribute's JSON value (:func:`_json_value`) on one line: a matrix as ``[a b c; d e f]``,
    a vector as ``a b c``, text without its line breaks."""
    if isinstance(value, list) and value and isinstance(value[0], list):
        return "[" + "; ".join(" ".join(_g(x) if isinstance(x, float) else str(x) for x in row) for row in value) + "]"
    if isinstance(value, list):
        return " ".join(_g(x) if isinstance(x, float) else str(x) for x in value)
    if isinstance(value, float):
        return _g(value)
    return " ".join(str(value).split()) if isinstance(value, str) else str(value)
