"""Reading and writing flat EXR layers, and :func:`read` for any layer (flat or deep).

Reading goes through OpenImageIO (it reads one part and a channel range
without decoding the rest of a multi-part file), except where the OpenEXR
bindings decode a single-part scan-line file whole: then the header comes
from rgbaz's own parser and OpenImageIO is not imported (start-up); writing goes through the
OpenEXR bindings (each channel keeps its own type without an interleaved
conversion buffer).  Deep parts are read and written by :mod:`rgbaz.io.deep`;
:func:`write_parts` puts flat and deep parts in one file with
:mod:`rgbaz.io.exrwrite`.

A layer is named ``FILE`` or ``FILE:NAME`` (:mod:`rgbaz.io.paths`): NAME
is a part name of a multi-part file, a view, or a channel prefix (``left``
selects ``left.R`` ...).  Which channels are read is planned by
:mod:`rgbaz.io.channels`.
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError, RgbazError, UsageError, WorkError
from ..core.formats import COMPRESSIONS
from ..core.limits import check_window
from ..core.model import ALPHA_RGB, COLOUR, DEPTH, DeepLayer, Layer, Window, empty_pixels, pad_array, union_window
from ..core.threads import configure_threads
from .atomic import AtomicTarget, atomic_write  # noqa: F401 - AtomicTarget: cli/blur.py takes it from here
from ..core.channels import split_name, view_of
from .channels import ChannelPlan, carried_channels, fill_colour, plan_channels
from .exrencode import FLAT_OWN, flat_part
from .exrwrite import SHARED, PartBytes, check_shared, check_tile, part_from_file, write_file
from .image import is_exr_path, require_exr, write_image
from .metadata import (PARTS, REQUIRED_VIEWING, RESERVED, fill_reserved, layer_attributes, merge_source,
                       needs_long_names, output_records, pack_records, required_viewing, reserve, selected_view)
from .paths import as_spec, local_path, split_spec
from .plates import read_plate
from .quiet import library_output, library_warning
from .tempfiles import temp_prefix
from .validate import check_file, check_written
from .views import PartLayout, file_views, part_names, part_view, split_views

#: the compressions a flat EXR can be written with (OpenEXR's names, lower case)


# --------------------------------------------------------------------------- opening

def _oiio_error(oiio, path: str, fallback: str, source=None, real: str | None = None) -> InputError:
    """An InputError from OpenImageIO's message; ``source`` (an ImageInput) holds per-file errors."""
    raw = (source.geterror() if source is not None else "") or oiio.geterror() or fallback
    msg = raw.strip().splitlines()
    text = msg[0] if msg else fallback
    # OpenImageIO quotes the file name in its messages; the path is already the prefix.
    for name in {path, real or path}:
        text = text.replace(f'"{name}"', "")
    text = text.replace("  ", " ").strip(" :")
    return InputError(text or fallback, path)


def open_input(path: str):
    """Open ``path`` with OpenImageIO as an EXR, raising :class:`InputError` when it cannot be read."""
    return _open(path)[0]


def _checked(path: str, plate_ok: bool = False) -> list | None:
    """The parsed part headers (:class:`rgbaz.io.exrheader.Part`) of the EXR file ``path``, after the checks
    every read runs first (exists, not a folder, magic number, headers and chunk tables), so damaged files
    fail with a reason, not in a decoder.  ``plate_ok``: a non-empty file of another format is None (the
    caller reads it as a plate), told by the same one read of its first bytes."""
    configure_threads()
    real = local_path(path)
    if not os.path.exists(real):
        raise InputError("no such file", path)
    if os.path.isdir(real):
        raise InputError("is a folder, not an EXR file", path)
    with open(real, "rb") as fh:
        magic = fh.read(4)
    if not magic:
        raise InputError("is empty (0 bytes), not an OpenEXR file", path)
    if magic != b"\x76\x2f\x31\x01":
        if plate_ok and path != "-":
            return None
        raise InputError("not an OpenEXR file (bad magic number)", path)
    return check_file(real, path)


def _open(path: str, parts: list | None = None):
    """:func:`open_input` and the file's parsed part headers (:class:`rgbaz.io.exrheader.Part`; ``parts``:
    already parsed by :func:`_checked`)."""
    parts = parts if parts is not None else _checked(path)
    import OpenImageIO as oiio

    configure_threads()  # OpenImageIO's pool, now that it is imported
    real = local_path(path)
    with library_output():
        inp = oiio.ImageInput.open(real)
    if inp is None:
        raise _oiio_error(oiio, path, "cannot be read", real=real)
    return inp, parts


class HeaderSpec:
    """What the flat reader asks of an OpenImageIO ImageSpec, answered from rgbaz's own header parser
    (:class:`rgbaz.io.exrheader.Part`) for the reads that need no OpenImageIO (:func:`_direct_choice`).

    Channels are in the file's order (OpenImageIO puts R, G, B, A first); the reader finds them by name.
    """

    def __init__(self, part):
        self.channelnames = [c.name for c in part.channels]
        self.channelformats = [c.type for c in part.channels]
        self.nchannels = len(part.channels)
        self.format = self.channelformats[0] if part.channels else "half"
        d, f = part.data_window, part.display_window
        self.x, self.y, self.width, self.height = d.x0, d.y0, d.x1 - d.x0 + 1, d.y1 - d.y0 + 1
        self.full_x, self.full_y, self.full_width, self.full_height = f.x0, f.y0, f.x1 - f.x0 + 1, f.y1 - f.y0 + 1
        self.tile_width = part.tile_size[0] if part.tiled and part.tile_size else 0
        self.deep = part.deep
        self._attributes = part.attributes

    def getattribute(self, name: str):
        return 1 if name == "oiio:subimages" else self._attributes.get(name)


class _NeedsOpenImageIO(Exception):
    """A direct read met something only the OpenImageIO path does (a partial channel read)."""


def _direct_choice(parts: list, name: str | None):
    """The :class:`PartChoice` of a read that OpenImageIO is not needed for, or None: no NAME, one part,
    scan lines (flat: the OpenEXR bindings decode it whole; deep: rgbaz's deep reader), every channel at
    full resolution.  Importing OpenImageIO is about a tenth of a small command's start-up."""
    if name is not None or len(parts) != 1:
        return None
    part = parts[0]
    if part.storage not in ("scanlineimage", "deepscanline") or part.level_mode != "one":
        return None
    if any(c.x_sampling != 1 or c.y_sampling != 1 for c in part.channels):
        return None
    return PartChoice(0, "", HeaderSpec(part))


@dataclass
class PartChoice:
    subimage: int
    prefix: str  # "" or "left." etc.
    spec: object  # oiio.ImageSpec
    #: another part of the same view that holds Z when this one does not (multi-part files
    #: often keep a view's colour and depth in separate parts, e.g. rgba_left + depth_left)
    depth_part: int | None = None
    depth_spec: object = None


def _subimage_specs(inp) -> list:
    specs = []
    n = 0
    while inp.seek_subimage(n, 0):
        specs.append(inp.spec())
        n += 1
    return specs


def _multiview(spec) -> tuple[str, ...]:
    """The views of a single-part multi-view file (``multiView``; the first is the default view,
    whose channels have no prefix)."""
    views = spec.getattribute("multiView")
    if isinstance(views, str):
        return (views,)
    return tuple(v for v in views if isinstance(v, str)) if isinstance(views, (tuple, list)) else ()


def choose_part(inp, path: str, name: str | None) -> PartChoice:
    """Resolve NAME to a part (by part name), a view, or a channel prefix.

    A view name of a multi-part file (``multipart.exr:left``) selects the
    view's colour part; if the chosen part has no Z but another part of the
    same view has, its Z is read with it.  In a single-part multi-view file
    the default view (the first of ``multiView``) is its unprefixed channels
    and every other view a channel prefix.
    """
    specs = _subimage_specs(inp)
    if not specs:
        raise InputError("no image parts", path)
    choice = None
    if name is None:
        choice = PartChoice(0, "", specs[0])
    else:
        for i, s in enumerate(specs):
            if s.getattribute("name") == name or s.getattribute("oiio:subimagename") == name:
                choice = PartChoice(i, "", s)
                break
    if choice is None and len(specs) == 1 and _multiview(specs[0])[:1] == (name,):
        choice = PartChoice(0, "", specs[0])
    if choice is None and len(specs) > 1:
        in_view = [i for i, s in enumerate(specs) if s.getattribute("view") == name]
        with_colour = [i for i in in_view if set(specs[i].channelnames) & {*COLOUR, "Y"}]
        if with_colour or in_view:
            i = (with_colour or in_view)[0]
            choice = PartChoice(i, "", specs[i])
    if choice is None:
        pre = name if name.endswith(".") else name + "."
        for i, s in enumerate(specs):
            if any(c.startswith(pre) for c in s.channelnames):
                return PartChoice(i, pre, s)
        parts = [s.getattribute("name") for s in specs if s.getattribute("name")]
        views = sorted({s.getattribute("view") for s in specs if s.getattribute("view")} if len(specs) > 1
                       else set(_multiview(specs[0])))
        prefixes = sorted({c.rsplit(".", 1)[0] for s in specs for c in s.channelnames if "." in c})
        hint = ", ".join(parts + [f"view {v}" for v in views] + prefixes) or "none"
        raise InputError(f"no part, view or channel prefix named '{name}' (have: {hint})", path)
    view = choice.spec.getattribute("view")
    if "Z" not in choice.spec.channelnames and view and not choice.spec.deep:
        for i, s in enumerate(specs):
            if i != choice.subimage and s.getattribute("view") == view and "Z" in s.channelnames and not s.deep:
                choice.depth_part, choice.depth_spec = i, s
                break
    return choice


def spec_windows(spec) -> tuple[Window, Window]:
    """The data and display windows of an OpenImageIO ImageSpec."""
    data = Window(spec.x, spec.y, spec.x + spec.width - 1, spec.y + spec.height - 1)
    disp = Window(spec.full_x, spec.full_y, spec.full_x + spec.full_width - 1,
                  spec.full_y + spec.full_height - 1)
    return data, disp


def channel_type_name(typedesc) -> str:
    t = str(typedesc)
    return {"half": "half", "float": "float", "uint": "uint", "uint32": "uint"}.get(t, t)


def spec_channel_types(spec) -> list[str]:
    """The type (``half``, ``float``, ``uint``) of every channel of an OpenImageIO ImageSpec."""
    fmts = spec.channelformats
    if fmts:
        return [channel_type_name(f) for f in fmts]
    return [channel_type_name(spec.format)] * spec.nchannels


# --------------------------------------------------------------------------- reading flat

_TYPE_BYTES = {"half": 2, "float": 4, "uint": 4}

def _read_whole_part(path: str, names: list[str], indices: list[int]) -> dict[int, np.ndarray] | None:
    """Decode a single-part flat file in one pass with the OpenEXR bindings.

    About twice as fast as OpenImageIO's per-run reads on RGBA + Z layers,
    and every channel keeps its stored type.  Only used when the wanted
    channels are most of the file (it decodes every channel); None when
    the bindings cannot serve the request, so the caller falls back.
    """
    got = _read_whole_parts(path, [(names, indices)])
    return got[0] if got else None


def _read_whole_parts(path: str, wanted: list, shapes: list | None = None) -> list | None:
    """Decode a flat file in one pass with the OpenEXR bindings: per part ``(names, indices)`` of
    ``wanted`` (one per part of the file, in order), index -> (H, W) array in its stored type; None
    when the bindings cannot serve the request (the caller reads with OpenImageIO).  ``shapes``:
    each part's (H, W), checked."""
    import OpenEXR

    try:
        # The bindings report a damaged chunk by printing a warning on stdout and returning
        # what they could decode; anything printed sends the read to OpenImageIO, which fails loudly.
        with library_output() as said:
            f = OpenEXR.File(local_path(path), separate_channels=True)
        if said.text or len(f.parts) != len(wanted):
            return None
        out = []
        for k, (part, (names, indices)) in enumerate(zip(f.parts, wanted, strict=True)):
            chans, arrays = part.channels, {}
            for i in indices:
                c = chans.get(names[i])
                if c is None or c.pixels is None or c.pixels.ndim != 2:
                    return None
                if shapes is not None and c.pixels.shape != shapes[k]:
                    return None
                arrays[i] = c.pixels
            out.append(arrays)
        return out
    except Exception:  # noqa: BLE001 - the OpenImageIO path reports the real error
        return None


def read_channels(inp, subimage: int, indices: list[int], types: list[str], path: str) -> dict[int, np.ndarray]:
    """Pixels of channels ``indices`` of part ``subimage`` of an open file: index -> (H, W) array.

    ``types`` are the part's channel types (:func:`spec_channel_types`).
    Channels are read by runs of consecutive indices of one type: a run is
    decoded once and keeps its stored type (half stays half, uint stays
    uint), so nothing is converted.
    """
    out: dict[int, np.ndarray] = {}
    idx = sorted(set(indices))
    runs: list[list[int]] = []
    for i in idx:
        if runs and i == runs[-1][-1] + 1 and types[i] == types[runs[-1][-1]]:
            runs[-1].append(i)
        else:
            runs.append([i])
    for run in runs:
        t = types[run[0]]
        # uint is read as uint: asking OpenImageIO for float would normalise it by 2^32 - 1.
        fmt = t if t in ("half", "uint") else "float"
        with library_output() as said:
            data = inp.read_image(subimage, 0, run[0], run[-1] + 1, fmt)
        if data is None:
            import OpenImageIO as oiio
            err = _oiio_error(oiio, path, "pixel data cannot be read (damaged file?)", inp)
            lib = said.first_line(path, local_path(path))
            if lib and lib not in err.message:
                err.message = f"{err.message} ({lib})"
            raise err
        if said.text:
            library_warning(said, path, local_path(path))
        data = np.asarray(data)
        if data.ndim == 2:
            data = data[:, :, None]
        for k, i in enumerate(run):
            out[i] = data[:, :, k]
    return out


def read(spec_str: str, **kw) -> Layer | DeepLayer:
    """Read a flat or deep layer ``FILE[:NAME]``: a :class:`Layer` or a :class:`DeepLayer`.

    The keywords are :func:`read_layer`'s; a deep part takes ``zero_is_inf``
    and ``unpremultiplied`` (see :func:`rgbaz.io.deep.read_deep`).
    """
    path, name = split_spec(spec_str)
    parts = _checked(path, plate_ok=name is None)
    if parts is None:
        return read_plate(path, kw.get("input_colorspace", "auto"))
    kw.pop("input_colorspace", None)
    return _read_checked(spec_str, path, name, parts, kw, deep=True)


def as_layer(x, *, deep: bool = True, what: str = "input", **read_options) -> Layer | DeepLayer:
    """What every operation of the public API does with an input: a :class:`Layer` or :class:`DeepLayer`
    as it is, a file name (``str`` or :class:`os.PathLike`, ``FILE[:NAME]``) read with ``read_options``
    (:func:`read`; :func:`read_layer` when ``deep`` is False, which refuses a deep part).

    A bare numpy array (or anything else) is a :class:`~rgbaz.core.errors.UsageError` that says how to
    make a layer of it (:meth:`Layer.from_arrays`).

    >>> import numpy as np
    >>> as_layer(np.zeros((2, 2, 4)))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rgbaz.core.errors.UsageError: input is a numpy array, not a layer: make one with rgbaz.Layer.from_arrays(...)
    """
    if isinstance(x, (Layer, DeepLayer)):
        return x
    if isinstance(x, np.ndarray):
        raise UsageError(f"{what} is a numpy array, not a layer: make one with rgbaz.Layer.from_arrays(rgba, z=...)")
    if not isinstance(x, (str, os.PathLike)):
        raise UsageError(f"{what} must be a Layer, a DeepLayer or a file name, got {type(x).__name__}")
    spec = as_spec(x, what)
    return read(spec, **read_options) if deep else read_layer(spec, **read_options)


def _read_checked(spec_str: str, path: str, name: str | None, parts: list, kw: dict, *, deep: bool):
    """:func:`read` (``deep``: a deep part is read as one) or :func:`read_layer` (a deep part is refused)
    after the file's checks: the direct read where it serves, else OpenImageIO's part choice."""
    direct = _direct_choice(parts, name)
    if direct is not None and not direct.spec.deep:
        layer = _read_direct(path, parts, direct, kw)
        if layer is not None:
            return layer
    if direct is not None and direct.spec.deep:
        return _deep_part(spec_str, path, kw, deep)
    inp, parts = _open(path, parts)
    try:
        if name is None and len(parts) > 1 and _carries_any(kw.get("channels")):
            specs = _subimage_specs(inp)
            views = file_views(specs)
            if views:  # a part per view (or several): every view, as a single-part multi-view layer
                return _read_views(inp, path, specs, parts, views, **kw)
        choice = choose_part(inp, path, name)
        if choice.spec.deep:
            return _deep_part(spec_str, path, kw, deep)
        return _read_flat(inp, path, choice, _choice_attributes(parts, choice), selected=name is not None, **kw)
    finally:
        inp.close()


def _carries_any(rules) -> bool:
    """True when the channel rules carry channels beyond the beauty (not None, not ``--channels none``)."""
    return rules is not None and rules.carry != ()


def _read_views(inp, path: str, specs: list, parts: list, views: tuple, *, require_z=False, extra=(),
                zero_is_inf=False, unpremultiplied=False, colour=True, channels=None) -> Layer:
    """Every part of a multi-part multi-view file as one layer of every view (:mod:`rgbaz.io.views`):
    the parts' channels under their single-part names, on the union of the parts' data windows (0
    outside a part's window, +inf for a depth), ``multiView`` = ``views`` and the file's layout in
    :data:`~rgbaz.io.metadata.PARTS`.  ``parts``: the parsed headers, one per OpenImageIO subimage."""
    from .metadata import multiview_attribute

    per_part = [part_names(s, views) for s in specs]
    names = [n for p in per_part for n in p]
    types = [t for s in specs for t in spec_channel_types(s)]
    where = [(i, j) for i, p in enumerate(per_part) for j in range(len(p))]  # combined index -> (part, index)
    windows = [spec_windows(s)[0] for s in specs]
    data_w, disp_w = union_window(windows), spec_windows(specs[0])[1]
    carried = carried_channels(names, "", channels)
    extra = tuple(extra) + tuple(n for n in carried if n not in extra)
    plan = plan_channels(names, types, "", colour=colour, alpha_rgb=True, extra=extra, path=path)
    if require_z and "Z" not in plan.sources:
        raise InputError(f"has no Z channel in its default view ({views[0]}), which this command needs", path)
    check_window(data_w, path, bytes_per_pixel=sum(_TYPE_BYTES.get(t, 4) for t in plan.stored.values()) + 20)
    wanted: dict[int, list[int]] = {}
    for k in plan.sources.values():
        i, j = where[k]
        if not windows[i].is_empty:
            wanted.setdefault(i, []).append(j)
    got = None
    if 2 * len(plan.sources) >= len(names) and not any(sp.tile_width for sp in specs):
        # most of the file: every part decoded at once by the bindings (the Beachball multipart: 0.89 s
        # to read, against 0.98 s by OpenImageIO part by part)
        whole = _read_whole_parts(path, [(list(sp.channelnames), wanted.get(i, [])) for i, sp in enumerate(specs)],
                                  [w.shape for w in windows])
        got = {i: whole[i] for i in wanted} if whole else None
    if got is None:
        got = {i: read_channels(inp, i, idx, spec_channel_types(specs[i]), path) for i, idx in wanted.items()}
    raw = {}
    for c, k in plan.sources.items():
        i, j = where[k]
        if i in got:  # outside its part's window a channel is 0, a depth +inf (as an empty pixel's Z)
            fill = np.inf if split_name(names[k])[1] in DEPTH else 0
            raw[c] = pad_array(got[i][j], windows[i], data_w, fill)
    attrs = layer_attributes(parts[0])  # the first part's: the default view's, by OpenEXR's convention
    attrs["multiView"] = multiview_attribute(views)
    attrs[PARTS] = tuple(PartLayout(s.getattribute("name") or f"part{i}", part_view(s), tuple(per_part[i]),
                                    layer_attributes(parts[i])) for i, s in enumerate(specs))
    layer = _assemble_flat(raw, plan, plan.channel_types, zero_is_inf=zero_is_inf, unpremultiplied=unpremultiplied,
                           extra=extra, data_window=data_w, display_window=disp_w, attributes=attrs, name=path)
    if carried:
        _classify(layer, carried, plan, channels, views)
    return layer


def _deep_part(spec_str: str, path: str, kw: dict, deep: bool) -> DeepLayer:
    if not deep:
        raise InputError("is a deep image; this command needs a flat layer (flatten it first)", path)
    from .deep import read_deep

    return read_deep(spec_str, zero_is_inf=kw.get("zero_is_inf", False),
                     unpremultiplied=kw.get("unpremultiplied", False), channels=kw.get("channels"))


def _read_direct(path: str, parts: list, choice, kw: dict) -> Layer | None:
    """:func:`_read_flat` without OpenImageIO for a :func:`_direct_choice`, or None: the OpenImageIO path
    reads it when the bindings could not decode it whole, and reports a bad input (a missing channel, a
    window too large), so that messages name channels in its order either way.  Anything else is a bug
    and is raised."""
    if choice is None:
        return None
    try:
        return _read_flat(None, path, choice, _choice_attributes(parts, choice), **kw)
    except (RgbazError, _NeedsOpenImageIO):
        return None


def _choice_attributes(parts: list, choice: PartChoice) -> dict:
    """The header attributes a layer read by ``choice`` carries (:func:`rgbaz.io.metadata.layer_attributes`)."""
    part = parts[choice.subimage]
    views = part.attributes.get("multiView")
    view = selected_view(tuple(views), choice.prefix) if choice.prefix and isinstance(views, list) else None
    return layer_attributes(part, view=view)


def read_attributes(spec_str: str) -> dict:
    """The header attributes of layer ``FILE[:NAME]`` (flat or deep) as a layer read from it carries
    them, reading no pixels (what ``--metadata-from`` puts on an output)."""
    path, name = split_spec(spec_str)
    parts = _checked(path)
    direct = _direct_choice(parts, name)
    if direct is not None:
        return _choice_attributes(parts, direct)
    inp, parts = _open(path, parts)
    try:
        return _choice_attributes(parts, choose_part(inp, path, name))
    finally:
        inp.close()


def read_layer(spec_str: str, *, require_z: bool = False, extra: tuple[str, ...] = (),
               zero_is_inf: bool = False, unpremultiplied: bool = False,
               colour: bool = True, channels=None, input_colorspace: str = "auto") -> Layer:
    """Read a flat layer ``FILE[:NAME]`` into a :class:`Layer`.

    Only the colour channels, Z/ZBack, per-channel alpha and the ``extra``
    channels asked for are decoded.  A file without A is opaque (A = 1
    where it has colour), one with Y and no R, G, B is grey; missing R/G/B
    are 0 (:mod:`rgbaz.io.channels`).  Empty pixels (alpha 0 and rgb 0) get
    Z = +inf; with ``zero_is_inf`` a stored Z of 0 also means infinitely
    far.  ``unpremultiplied`` multiplies rgb by alpha once.  ``colour=False``
    reads only depth and the extras.  ``channels`` (a
    :class:`~rgbaz.core.channels.ChannelRules`) also reads every other channel
    of the layer that the rules carry, as extras classified in ``Layer.kinds``
    (under a prefix selection, the prefix's channels with the prefix dropped).
    A file in another format (PNG, TIFF, JPEG, DPX...) is read as a plate
    (:mod:`rgbaz.io.plates`, ``input_colorspace``: auto, linear or srgb).
    """
    path, name = split_spec(spec_str)
    parts = _checked(path, plate_ok=name is None and not extra and colour)
    if parts is None:
        return read_plate(path, input_colorspace)
    return _read_checked(spec_str, path, name, parts,
                         dict(require_z=require_z, extra=extra, zero_is_inf=zero_is_inf,
                              unpremultiplied=unpremultiplied, colour=colour, channels=channels), deep=False)


def _read_flat(inp, path, choice: PartChoice, attributes: dict, *, require_z=False, extra=(), zero_is_inf=False,
               unpremultiplied=False, colour=True, channels=None, selected=False) -> Layer:
    spec = choice.spec
    names = list(spec.channelnames)
    types = spec_channel_types(spec)
    pre = choice.prefix
    carried = carried_channels(names, pre, channels)
    views = _multiview(spec)
    if selected and views and not pre:  # FILE:VIEW of the default view: not the other views' channels
        carried = {n: c for n, c in carried.items() if view_of(n, views) in (None, views[0])}
    extra = tuple(extra) + tuple(n for n in carried if n not in extra)
    plan = plan_channels(names, types, pre, colour=colour, alpha_rgb=True, extra=tuple(extra), path=path)
    depth = {}
    if "Z" not in plan.sources and choice.depth_part is not None and not pre:
        depth = _depth_of_view(inp, choice, path)
    if require_z and "Z" not in plan.sources and "Z" not in depth:
        have = ", ".join(names) if len(names) < 24 else f"{len(names)} channels"
        raise InputError(f"has no {pre}Z channel, which this command needs (have: {have})", path)
    data_w, disp_w = spec_windows(spec)
    # before decoding: the decoded channels and the layer's float copies of colour and depth
    check_window(data_w, path, bytes_per_pixel=sum(_TYPE_BYTES.get(t, 4) for t in plan.stored.values()) + 20)
    raw = {**depth, **_decode_planned(inp, path, choice, plan, names, types, data_w.shape)}
    channel_types = plan.channel_types
    channel_types.update({c: "float" if a.dtype == np.float32 else "half" for c, a in depth.items()})
    layer = _assemble_flat(raw, plan, channel_types, zero_is_inf=zero_is_inf, unpremultiplied=unpremultiplied,
                           extra=extra, data_window=data_w, display_window=disp_w,
                           attributes=attributes, name=(path if not pre else f"{path}:{pre[:-1]}"))
    if carried:
        _classify(layer, carried, plan, channels, views, whole=not selected)
    return layer


def _classify(layer: Layer, carried: dict, plan: ChannelPlan, rules, views: tuple, whole: bool = True) -> None:
    """Rename the carried extras to the layer's names, record their stored types and kinds; a whole
    multi-view part (no view selected) keeps its ``multiView`` ``views`` (the output holds every view
    again)."""
    if whole and views and not carried_prefix(carried) and "multiView" in layer.attributes:
        from .metadata import multiview_attribute

        layer.attributes["multiView"] = multiview_attribute(views)
    for file_name, short in carried.items():
        arr = layer.extra.pop(file_name)
        layer.extra[short] = arr
        stored = plan.stored[file_name]
        layer.channel_types[short] = stored
        layer.kinds[short] = rules.kind(short, stored, layer.attributes)


def carried_prefix(carried: dict) -> bool:
    """True when the carried channels were renamed (a prefix selection)."""
    return any(k != v for k, v in carried.items())


def _depth_of_view(inp, choice: PartChoice, path: str) -> dict[str, np.ndarray]:
    """Z and ZBack from the other part of the chosen part's view (:attr:`PartChoice.depth_part`),
    on the chosen part's data window (+inf outside the depth part's)."""
    dspec = choice.depth_spec
    dnames = list(dspec.channelnames)
    wanted = {c: dnames.index(c) for c in DEPTH if c in dnames}
    src_w, _ = spec_windows(dspec)
    if src_w.is_empty:
        return {}
    check_window(src_w, path, what="depth part's data window", bytes_per_pixel=8)
    got = read_channels(inp, choice.depth_part, list(wanted.values()), spec_channel_types(dspec), path)
    dst_w, _ = spec_windows(choice.spec)
    return {c: pad_array(got[i], src_w, dst_w, np.inf) for c, i in wanted.items()}


def _decode_planned(inp, path: str, choice: PartChoice, plan: ChannelPlan, names: list[str],
                    types: list[str], shape: tuple[int, int]) -> dict[str, np.ndarray]:
    """The planned channels' pixels: name -> (H, W) array in its stored type (nothing when the
    window or the plan is empty)."""
    h, w = shape
    if not plan.sources or not (h and w):
        return {}
    spec = choice.spec
    indices = list(plan.sources.values())
    arrays = None
    single = (spec.getattribute("oiio:subimages") or 1) == 1
    if single and 2 * len(set(indices)) >= len(names) and not spec.tile_width:
        arrays = _read_whole_part(path, names, indices)
    if not arrays:
        if inp is None:
            raise _NeedsOpenImageIO(path)
        arrays = read_channels(inp, choice.subimage, indices, types, path)
    return {c: arrays[i] for c, i in plan.sources.items()}


def _assemble_flat(raw: dict, plan: ChannelPlan, channel_types: dict, *, zero_is_inf: bool,
                   unpremultiplied: bool, extra, **fields) -> Layer:
    """A :class:`Layer` from the decoded channels (``raw``: name -> (H, W) array) by ``plan``;
    ``fields`` are the Layer's windows, attributes and name."""
    h, w = fields["data_window"].shape
    colour_types = plan.colour_types
    cdtype = np.float16 if colour_types and all(t == "half" for t in colour_types) else np.float32
    rgba = (np.empty if plan.colour_complete else np.zeros)((h, w, 4), dtype=cdtype)
    fill_colour(rgba, raw, plan)

    alpha_rgb = None
    if all(c in raw for c in ALPHA_RGB):
        alpha_rgb = np.stack([raw[c] for c in ALPHA_RGB], axis=-1).astype(np.float32)

    if unpremultiplied:
        a = rgba[..., 3:4].astype(np.float32)
        rgba[..., :3] = (rgba[..., :3].astype(np.float32) * a).astype(cdtype)

    z = raw.get("Z")
    if z is not None:
        z = np.array(z, dtype=np.float32)  # own copy: it is edited
        if zero_is_inf:
            z[z == 0] = np.inf
        if plan.colour:
            z[empty_pixels(rgba)] = np.inf
    zback = raw.get("ZBack")
    if zback is not None:
        zback = np.array(zback, dtype=np.float32)
        if zero_is_inf:
            zback[zback == 0] = np.inf

    # uint extras (object ids) stay uint32 so they survive a round trip exactly
    extras = {e: np.asarray(raw.get(e), dtype=np.uint32 if plan.stored[e] == "uint" else np.float32)
              for e in extra}
    return Layer(rgba=rgba, z=z, zback=zback, alpha_rgb=alpha_rgb, extra=extras,
                 channel_types=channel_types, **fields)


# --------------------------------------------------------------------------- writing

def _compression(name: str):
    import OpenEXR

    key = (name or "zip").lower()
    table = {
        "none": OpenEXR.NO_COMPRESSION, "rle": OpenEXR.RLE_COMPRESSION,
        "zips": OpenEXR.ZIPS_COMPRESSION, "zip": OpenEXR.ZIP_COMPRESSION,
        "piz": OpenEXR.PIZ_COMPRESSION, "pxr24": OpenEXR.PXR24_COMPRESSION,
        "b44": OpenEXR.B44_COMPRESSION, "b44a": OpenEXR.B44A_COMPRESSION,
        "dwaa": OpenEXR.DWAA_COMPRESSION, "dwab": OpenEXR.DWAB_COMPRESSION,
    }
    if key not in table:
        raise UsageError(f"unknown compression '{name}' (choose from {', '.join(COMPRESSIONS)})")
    return table[key]


def _box(w: Window):
    """An EXR box2i header value."""
    return (np.array([w.x0, w.y0], dtype=np.int32), np.array([w.x1, w.y1], dtype=np.int32))


def _bindings_header(layer, compression: str, attributes: dict, packed: bytes) -> dict:
    """The OpenEXR bindings' header of ``layer``: windows, compression, the three viewing attributes
    every EXR has, and a placeholder as long as the ``packed`` attribute records
    (:func:`rgbaz.io.metadata.fill_reserved` writes them over it)."""
    import OpenEXR

    dw = _written_window(layer)
    return {
        "compression": _compression(compression),
        "dataWindow": _box(dw),
        "displayWindow": _box(layer.display_window),
        "type": OpenEXR.scanlineimage,
        **required_viewing(attributes),
        RESERVED: reserve(packed),
    }


def _tiled(header: dict, tile: tuple[int, int] | None) -> dict:
    """``header`` made tiled (one level) when ``tile`` is ``(width, height)``."""
    import OpenEXR

    if tile is not None:
        td = OpenEXR.TileDescription()
        td.xSize, td.ySize, td.mode = int(tile[0]), int(tile[1]), OpenEXR.ONE_LEVEL
        header = {**header, "type": OpenEXR.tiledimage, "tiles": td}
    return header


def _write_single(tmp: str, hdr: dict, chans: dict, packed: bytes, long_names: bool, path: str) -> None:
    """One part written by the OpenEXR bindings to ``tmp``, its placeholder filled with ``packed``
    (errors name ``path``)."""
    import OpenEXR

    OpenEXR.File(hdr, chans).write(tmp)
    fill_reserved(tmp, [packed], long_names, path)


def write_layer(layer: Layer, path: str, *, compression: str = "zip", colour_type: str | None = None,
                no_clobber: bool = False, channels: tuple[str, ...] | None = None,
                attributes_from: dict | None = None, command_line: str | None = None,
                display: str | None = None, view: str | None = None,
                tile: tuple[int, int] | None = None, compression_level: int | None = None):
    """Write a flat layer atomically.

    Colour keeps the layer's precision unless ``colour_type`` is ``half``
    or ``float``; Z and ZBack are always float32.  The arrays must cover
    exactly ``layer.data_window``, which is written as the data window (an
    empty one as a single empty pixel); the display window is kept.

    ``tile = (width, height)`` writes tiles instead of scan lines.

    ZIPS and ZIP are encoded by rgbaz itself, in parallel
    (:mod:`rgbaz.io.exrencode`; ``compression_level``: the deflate level,
    default ``--compression-level``/``RGBAZ_COMPRESSION_LEVEL``/3); the other
    compressions by the OpenEXR bindings.

    The header carries the layer's attributes byte for byte, less those
    that describe another file (:mod:`rgbaz.io.metadata`), with ``Software``
    and, when given, ``rgbaz:commandLine`` = ``command_line``.
    ``attributes_from`` (another input's attributes, :func:`read_attributes`)
    replaces the ones the layer carried from its own input
    (:func:`rgbaz.io.metadata.merge_source`).

    A path whose extension names another format (``.tif``, ``.png``,
    ``.jpg``...) is written by OpenImageIO (:func:`rgbaz.io.image.write_image`,
    where ``display``/``view`` apply an OCIO display transform).
    """
    if PARTS in (layer.attributes or {}) and is_exr_path(path):  # the first input's multi-part views
        _write_views(layer, path, compression=compression, colour_type=colour_type, no_clobber=no_clobber,
                     channels=channels, attributes_from=attributes_from, command_line=command_line, tile=tile,
                     compression_level=compression_level)
        return
    attrs = merge_source(layer.attributes, attributes_from)
    if not is_exr_path(path):
        write_image(layer, path, no_clobber=no_clobber, colour_type=colour_type, attributes=attrs,
                    command_line=command_line, display=display, view=view)
        return
    if display or view:
        raise UsageError("--display/--display-view apply to non-EXR outputs (an EXR stays scene-linear)", path)
    tile = check_tile(tile, path)
    configure_threads()
    if (compression or "zip").lower() in FLAT_OWN:
        part = _own_part(layer, compression, colour_type, channels, tile, compression_level,
                         output_records(attrs, command_line=command_line))
        atomic_write(path, lambda tmp: write_file(tmp, [part]), no_clobber, check=check_written)
        return
    # the bindings write the three viewing attributes themselves (required_viewing): not twice
    records = output_records(attrs, command_line=command_line, skip=REQUIRED_VIEWING)
    packed = pack_records(records)
    hdr = _tiled(_bindings_header(layer, compression, attrs, packed), tile)
    chans = layer_channels(layer, colour_type, channels)
    long_names = needs_long_names(records)
    atomic_write(path, lambda tmp: _write_single(tmp, hdr, chans, packed, long_names, path), no_clobber,
                 check=check_written)


@dataclass
class ChannelPart:
    """Channels of a flat layer that :func:`write_parts` writes as one part: a view's part of a
    multi-part multi-view output (:func:`_write_views`).  ``channels``: name in the part -> array
    over ``data_window``, as written."""

    channels: dict
    data_window: Window
    display_window: Window
    attributes: dict


def _write_views(layer: Layer, path: str, *, compression, colour_type, no_clobber, channels, attributes_from,
                 command_line, tile, compression_level) -> None:
    """``layer``, a composite whose first input was a multi-part multi-view file, written in that
    file's layout (:func:`rgbaz.io.views.split_views`), a part per part, every one with the layer's
    data window, atomically by :func:`write_parts`.  The part that held the default view's beauty
    carries the layer's attributes, every other part its own input part's, each with what the
    operation set; a part of channels no input part held carries the layer's."""
    from .metadata import is_carried

    attrs = {k: v for k, v in (layer.attributes or {}).items() if k != PARTS}
    layout = layer.attributes[PARTS]
    views = _multiview_of(attrs)
    set_here = {k: v for k, v in attrs.items() if not is_carried(v)}
    window = _written_window(layer)
    out, names, part_views = [], [], []
    for name, view, chans, source in split_views(layer_channels(layer, colour_type, channels), layout, views):
        own = attrs if source is None or source.name == layout[0].name else {**source.attributes, **set_here}
        own = {k: v for k, v in own.items() if k not in ("view", "name")}
        out.append(ChannelPart(chans, window, layer.display_window, own))
        names.append(name)
        part_views.append(view)
    write_parts(out, path, names=names, views=part_views, compression=compression, colour_type=colour_type,
                no_clobber=no_clobber, tile=tile, attributes_from=attributes_from, command_line=command_line,
                compression_level=compression_level)


def _multiview_of(attributes: dict) -> tuple[str, ...]:
    views = attributes.get("multiView")
    return tuple(views) if isinstance(views, (tuple, list)) else ()


def _written_window(layer) -> Window:
    """The data window a layer is written with: its own, or for an empty one a 1x1 empty pixel at the
    display origin (EXR cannot store an empty data window)."""
    dw = layer.data_window
    if dw.is_empty:
        dw = Window(layer.display_window.x0, layer.display_window.y0,
                    layer.display_window.x0, layer.display_window.y0)
    return dw


def _own_part(layer, compression: str, colour_type: str | None, channels, tile, level, records: list,
              name: str | None = None) -> PartBytes:
    """``layer`` encoded by rgbaz's own encoder (:mod:`rgbaz.io.exrencode`)."""
    return flat_part(_part_channels(layer, colour_type, channels), _written_window(layer), layer.display_window,
                     compression, records=records, tile=tile, level=level, name=name)


def _part_channels(layer, colour_type: str | None, channels=None) -> dict:
    """The channel arrays a flat part is written with: a :class:`ChannelPart`'s own, a layer's by
    :func:`layer_channels`."""
    if isinstance(layer, ChannelPart):
        return layer.channels
    return layer_channels(layer, colour_type, channels)


def layer_channels(layer: Layer, colour_type: str | None = None,
                   channels: tuple[str, ...] | None = None) -> dict:
    """The channel arrays :func:`write_layer` writes for ``layer`` (name -> contiguous array)."""
    ch = {}
    if layer.data_window.is_empty:
        rgba = np.zeros((1, 1, 4), np.float16)
        z = np.full((1, 1), np.inf, np.float32) if layer.z is not None else None
    else:
        rgba, z = layer.rgba, layer.z
    if colour_type:
        dt = np.float16 if colour_type == "half" else np.float32
    else:
        dt = rgba.dtype if rgba.dtype in (np.float16, np.float32) else np.float32
    for k, c in enumerate(COLOUR):
        ch[c] = _colour_channel(rgba[..., k], dt, c)
    if z is not None:
        zz = np.ascontiguousarray(z, dtype=np.float32)
        ch["Z"] = zz
    if layer.zback is not None and not layer.data_window.is_empty:
        ch["ZBack"] = np.ascontiguousarray(layer.zback, dtype=np.float32)
    if layer.alpha_rgb is not None and not layer.data_window.is_empty:
        for k, c in enumerate(ALPHA_RGB):
            ch[c] = np.ascontiguousarray(layer.alpha_rgb[..., k], dtype=dt)
    for name, arr in (layer.extra or {}).items():
        if not layer.data_window.is_empty:
            ch[name] = np.ascontiguousarray(arr, dtype=_extra_dtype(layer, name, arr))
    if channels is not None:
        ch = {k: v for k, v in ch.items() if k in channels}
    return ch


def _extra_dtype(layer: Layer, name: str, arr: np.ndarray):
    """An extra channel is written in its stored type: uint stays uint32; a carried channel that was
    half (``channel_types``, set only for the channels a reader carried) is half again; else float."""
    if arr.dtype == np.uint32:
        return np.uint32
    if name in layer.kinds and layer.channel_types.get(name) == "half":
        return np.float16
    return np.float32


def _colour_channel(a: np.ndarray, dt, name: str) -> np.ndarray:
    """``a`` as a contiguous ``dt`` array; float colour forced to half (--half) that overflows to inf
    gets one warning naming the channel, not numpy's anonymous 'overflow encountered in cast'."""
    if dt != np.float16 or a.dtype == np.float16:
        return np.ascontiguousarray(a, dtype=dt)
    with np.errstate(over="ignore"):
        out = np.ascontiguousarray(a, dtype=dt)
    if out.size and int(out.view(np.uint16).max()) >= 0x7C00:
        n = int(np.count_nonzero(np.isinf(out) & np.isfinite(a)))
        if n:
            from ..core.messages import warn

            # colour is half by --half or by default (cards, half inputs): say how to keep the values
            warn(f"{n} value(s) of {name} exceed the half range (65504) and are written "
                 "as inf (colour is written as half; --float keeps them)")
    return out


def write_parts(layers: list, path: str, *, names: list[str] | None = None,
                views: list[str | None] | None = None, compression: str = "zip",
                deep_compression: str = "zips", colour_type: str | None = None, no_clobber: bool = False,
                tile: tuple[int, int] | None = None, attributes_from: dict | None = None,
                command_line: str | None = None, compression_level: int | None = None):
    """Write flat and deep layers as the parts of one multi-part EXR file, atomically.

    Part ``i`` is named ``names[i]``, else the layer's ``name`` header
    attribute, else ``part<i>``; names must be unique (they are how
    ``FILE:NAME`` selects a part).  ``views[i]`` (else the layer's own
    ``view`` attribute) becomes the part's ``view`` attribute (``FILE:VIEW``
    selects a view's parts).  A
    flat layer (:class:`Layer`) keeps its windows, channels and types as
    :func:`write_layer` writes them, with ``compression`` (a
    :class:`ChannelPart`: its channels as they are); a deep one
    (:class:`DeepLayer`) is written as :func:`~rgbaz.io.deep.write_deep`
    writes it, with ``deep_compression``.  ``tile = (width, height)`` tiles
    every part.  OpenEXR requires the parts of a file to share the display
    window and pixel aspect ratio; a UsageError says when they do not.

    Each part carries its own layer's attributes as :func:`write_layer`
    does (``attributes_from``, ``command_line``), ``multiView`` left out (the
    parts say their views), except those OpenEXR requires to be equal in
    every part (:data:`rgbaz.io.exrwrite.SHARED`), which are the first part's.
    """
    if not layers:
        raise UsageError("no layers to write", path)
    require_exr(path, "a multi-part file")
    if names is None:
        names = [(layer.attributes or {}).get("name") or f"part{i}" for i, layer in enumerate(layers)]
    if len(names) != len(layers) or len(set(names)) != len(names):
        raise UsageError(f"part names must be unique, one per layer (got {names})", path)
    if views is None:
        views = [None] * len(layers)
    if len(views) != len(layers):
        raise UsageError(f"one view (or None) per layer, not {len(views)} for {len(layers)} layers", path)
    tile = check_tile(tile, path)
    first = merge_source(layers[0].attributes, attributes_from)
    configure_threads()
    parts = []
    # scratch files named as rgbaz names its temporaries (removed at exit, found stale after a kill)
    with tempfile.TemporaryDirectory(prefix=temp_prefix(dotted=False)) as tmp:
        for i, (layer, name, view) in enumerate(zip(layers, names, views, strict=True)):
            if view is None and isinstance((layer.attributes or {}).get("view"), str):
                view = layer.attributes["view"]  # the view the layer was read from, flat or deep
            attrs = merge_source(layer.attributes, attributes_from)
            # OpenEXR requires these of every part to be equal: the first part's stand for the file
            attrs = {**{k: v for k, v in attrs.items() if k not in SHARED},
                     **{k: first[k] for k in SHARED if k in first}}
            if isinstance(layer, DeepLayer):
                from .deep import deep_part

                parts.append(deep_part(layer, deep_compression, colour_type=colour_type, tile=tile,
                                       name=name, view=view, path=path, attributes=attrs,
                                       command_line=command_line, level=compression_level))
            elif (compression or "zip").lower() in FLAT_OWN:
                if view is not None:  # the part's own view replaces the one the layer was read with
                    attrs["view"] = view
                elif isinstance(layer, ChannelPart):  # channels every view shares: no view, whatever
                    attrs.pop("view", None)  # --metadata-from's header says
                records = output_records(attrs, command_line=command_line, part_name=name, multipart=True)
                parts.append(_own_part(layer, compression, colour_type, None, tile, compression_level, records,
                                       name=name))
            else:
                parts.append(_flat_part(layer, os.path.join(tmp, f"{i}.exr"), compression, colour_type,
                                        tile, name, view, path, attrs, command_line))
    check_shared(parts, path)
    atomic_write(path, lambda tmp: write_file(tmp, parts), no_clobber, check=check_written)


def _flat_part(layer: Layer, scratch: str, compression: str, colour_type: str | None,
               tile: tuple[int, int] | None, name: str, view: str | None, path: str,
               attrs: dict, command_line: str | None) -> PartBytes:
    """``layer`` encoded by the OpenEXR library (into the single-part file ``scratch``, its carried
    attributes filled in) as one part named ``name``."""
    records = output_records(attrs, command_line=command_line, multipart=True, skip=REQUIRED_VIEWING)
    packed = pack_records(records)
    hdr = _tiled(_bindings_header(layer, compression, attrs, packed), tile)
    try:
        _write_single(scratch, hdr, _part_channels(layer, colour_type), packed, needs_long_names(records), path)
        with open(scratch, "rb") as fh:
            buf = fh.read()
    except WorkError:
        raise
    except Exception as e:  # the bindings raise plain RuntimeError
        raise WorkError(f"cannot write part '{name}': {e}", path) from None
    return part_from_file(buf, path, name=name, view=view)


def write_preview(layer: Layer, path: str, *, no_clobber: bool = False):
    """An 8-bit sRGB picture of the display window with alpha (for looking at, not for compositing);
    the format is the extension's (:func:`rgbaz.io.image.write_image`)."""
    write_image(layer, path, no_clobber=no_clobber, bits=8)
