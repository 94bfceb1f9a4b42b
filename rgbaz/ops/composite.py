"""Flat compositing: ``over``, ``zmin`` and Duff's ``comp`` (Porter & Duff 1984; Duff 1985; docs/design.md).

The wrappers validate, put the inputs on one pixel grid (the union of their
data windows; a layer is empty outside its own window, nothing is padded or
cropped) and call the kernels in :mod:`rgbaz.kernels.flat` and
:mod:`rgbaz.kernels.coverage`.

* ``over(layers)``: ``layers[0] over layers[1] over ...`` (premultiplied,
  Porter & Duff 1984); Z is the depth of the front-most non-empty pixel.
* ``zmin(layers)``: per pixel the rgbaz of the nearest non-empty input (Duff 1985).
* ``comp(layers, method=...)``: Duff's (1985) ``comp``.  Two layers: beta from the 16
  corner cases wherever the layers' depth ranges over the pixel overlap,
  ``over`` in depth order elsewhere.  N layers: per pixel the layers are
  sorted by depth and grouped into clusters of overlapping depth ranges;
  a cluster of two uses the analytic kernel, a cluster of three or more is
  point-sampled (K x K), and the clusters are composited with ``over`` front
  to back.  ``subsample:K`` samples every pixel (the accuracy reference).

Colour keeps the inputs' precision (half when every input is half, else
float; a mix is computed in float32 and written as float).  Z is float32.

Inputs can carry a matte (Porter-Duff ``in``: rgba multiplied by a one-bit or grey
matte) and a sprite offset (the data window moves; docs/design.md, "Operators"); see :func:`load_inputs`.

>>> import numpy as np
>>> from rgbaz.core.model import Layer, Window
>>> w = Window(0, 0, 0, 0)
>>> f = Layer(np.array([[[0.5, 0, 0, 0.5]]], np.float32), np.array([[1.0]], np.float32), w, w)
>>> b = Layer(np.array([[[0, 0, 1.0, 1.0]]], np.float32), np.array([[2.0]], np.float32), w, w)
>>> over([f, b]).rgba[0, 0].tolist()
[0.5, 0.0, 0.5, 1.0]
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from ..core.errors import InputError, UsageError
from ..io import open_input, read, read_layer, split_spec
from ..kernels.aot import kernels
from ..kernels.codes import (FLAG_CONFUSED, FLAG_EXAMINED, HALF_TO_FLOAT, MODE_ANALYTIC, MODE_AUTO, MODE_SUBSAMPLE,
                             interleaved_iterations)
from ..core.limits import check_union
from ..core.messages import warn as warn_message
from ..core.model import COLOUR, DeepLayer, Layer, Window, empty_pixels
from .align import display_mismatch, offset_layer, require_z
from .carry import carry_comp, carry_over, carry_zmin, has_extras
from .views import align_views

METHODS = ("auto", "analytic", "subsample:K")
DEFAULT_K = 4
MAX_LAYERS = 63


# --------------------------------------------------------------------------- grid

@dataclass
class Grid:
    """The inputs laid out for a kernel (see :mod:`rgbaz.kernels.flat`).

    The N-layer kernels take the layers stacked (:attr:`rgbas`, :attr:`zs`,
    built on first use): one compiled signature serves every layer count.
    The two-layer kernels take the layers' own arrays (:meth:`layer_arrays`),
    so the common case copies nothing.
    """

    window: Window
    display: Window
    layers: tuple
    has_z: np.ndarray
    offs: np.ndarray
    dtype: type
    attributes: dict

    def out_rgba(self):
        rgba = np.empty(self.window.shape + (4,), dtype=self.dtype)
        return rgba, (rgba.view(np.uint16) if self.dtype == np.float16 else rgba)

    @cached_property
    def stack_shape(self) -> tuple:
        """(H, W) of the stacked arrays: the largest layer height and width (each layer at [0, 0])."""
        shapes = [layer.rgba.shape[:2] for layer in self.layers if not layer.data_window.is_empty]
        return (max((s[0] for s in shapes), default=0), max((s[1] for s in shapes), default=0))

    @cached_property
    def rgbas(self) -> np.ndarray:
        """Colour of every layer, ``(N, H, W, 4)`` (:attr:`stack_shape`): uint16 half bits or float32.

        Layer k fills ``[k, :h_k, :w_k]`` and the rest is 0 (empty), which the
        kernels treat exactly as "outside the layer's data window".
        """
        n = len(self.layers)
        h, w = self.stack_shape
        full = all(layer.rgba.shape[:2] == (h, w) for layer in self.layers)
        stack = (np.empty if full else np.zeros)((n, h, w, 4), self.dtype)
        for k, layer in enumerate(self.layers):
            if not layer.data_window.is_empty:
                lh, lw = layer.rgba.shape[:2]
                stack[k, :lh, :lw] = layer.rgba  # mixed precision: cast straight into the stack
        return stack.view(np.uint16) if self.dtype == np.float16 else stack

    @cached_property
    def zs(self) -> np.ndarray:
        """Z of every layer, ``(N, H, W)`` float32 (+inf where a layer has no Z or no pixel);
        ``(N, 1, 1)`` placeholders when no layer has Z."""
        n = len(self.layers)
        if not self.has_z.any():
            return np.full((n, 1, 1), np.inf, np.float32)
        h, w = self.stack_shape
        full = all(layer.z is not None and layer.z.shape == (h, w) for layer in self.layers)
        stack = np.empty((n, h, w), np.float32) if full else np.full((n, h, w), np.inf, np.float32)
        for k, layer in enumerate(self.layers):
            if layer.z is not None and not layer.data_window.is_empty:
                lh, lw = layer.z.shape
                stack[k, :lh, :lw] = layer.z
        return stack

    def layer_arrays(self):
        """(colours, depths): tuples of each layer's own arrays for the two-layer kernels (uint16
        views of half; Z float32, ``(1, 1)`` placeholders for layers without Z)."""
        rgbas, zs = [], []
        for layer in self.layers:
            a = np.ascontiguousarray(layer.rgba, dtype=self.dtype)  # mixed precision: float32
            rgbas.append(a.view(np.uint16) if self.dtype == np.float16 else a)
            zs.append(np.ascontiguousarray(layer.z, dtype=np.float32) if layer.z is not None
                      else np.full((1, 1), np.inf, np.float32))
        return tuple(rgbas), tuple(zs)


def _grid(layers, warn=None) -> Grid:
    if not layers:
        raise UsageError("no input layers")
    if len(layers) > MAX_LAYERS:
        raise UsageError(f"at most {MAX_LAYERS} layers can be composited at once (got {len(layers)})")
    for layer in layers:
        if isinstance(layer, DeepLayer):
            raise InputError("is a deep image; flatten it first or use 'rgbaz comp'", layer.name)
    # output colour + Z, and the N-layer kernels' stacked copies of the inputs
    window = check_union([layer.data_window for layer in layers], [layer.name for layer in layers],
                         bytes_per_pixel=24 + 20 * len(layers))
    mismatch = display_mismatch(layers)
    if mismatch and warn:
        warn(f"display windows differ from the first input's ({', '.join(mismatch)}); "
             "the first input's display window is written")
    half = all(layer.rgba.dtype == np.float16 for layer in layers)
    dtype = np.float16 if half else np.float32
    offs = np.zeros((len(layers), 2), np.int64)
    has_z = np.zeros(len(layers), np.uint8)
    for k, layer in enumerate(layers):
        has_z[k] = layer.z is not None
        if not layer.data_window.is_empty:
            offs[k] = (layer.data_window.y0 - window.y0, layer.data_window.x0 - window.x0)
    return Grid(window, layers[0].display_window, tuple(layers), has_z, offs, dtype,
                dict(layers[0].attributes or {}))


def _pair(grid: Grid):
    """The two layers' own arrays for the two-layer kernels, ((f, b) colour, (fz, bz)), or None when
    they do not both cover the output window.  Half pixels are viewed as one uint64 each (R in the
    low bits); the colours are returned also as (H, W, 4) arrays for :func:`comp2_candidates`."""
    shape = grid.window.shape
    if (len(grid.layers) != 2 or grid.offs.any()
            or any(layer.rgba.shape[:2] != shape for layer in grid.layers)):
        return None
    rgbas, zs = grid.layer_arrays()
    if grid.dtype != np.float16:
        return rgbas, zs, rgbas
    if any(a.ctypes.data % 8 for a in rgbas):
        return None  # an unaligned buffer (a slice of a file buffer): the general kernel reads it
    return tuple(a.view(np.uint64).reshape(shape) for a in rgbas), zs, rgbas


def _pixels(grid: Grid, view):
    """The output view the two-layer kernels write (uint64 per pixel for half)."""
    return view.view(np.uint64).reshape(grid.window.shape) if grid.dtype == np.float16 else view


def _lut():
    """float32 of every half bit pattern, the table the kernels decode half colour with."""
    return HALF_TO_FLOAT


def _result(grid: Grid, rgba, z) -> Layer:
    ctype = "half" if grid.dtype == np.float16 else "float"
    types = {c: ctype for c in COLOUR}
    if z is not None:
        types["Z"] = "float"
    return Layer(rgba=rgba, z=z, data_window=grid.window, display_window=grid.display,
                 channel_types=types, attributes=grid.attributes)


# --------------------------------------------------------------------------- over, zmin

# --------------------------------------------------------------------------- half that overflows

def half_overflow(result: Layer, layers) -> list[str]:
    """Colour channels of a half ``result`` that are +-inf although no input is infinite there: a
    sum of half values above 65504, which half cannot hold.

    One pass over the result's bits in the common case (every value finite and >= 0).
    """
    rgba = result.rgba
    if rgba.dtype != np.float16 or not rgba.size or int(rgba.view(np.uint16).max()) < 0x7C00:
        return []
    return [c for k, c in enumerate(COLOUR)
            if np.isinf(rgba[..., k]).any()
            and not any(np.isinf(layer.rgba[..., k]).any() for layer in layers if layer.rgba.size)]


def _as_float(layers) -> list:
    return [replace(layer, rgba=layer.rgba.astype(np.float32)) if layer.rgba.dtype == np.float16 else layer
            for layer in layers]


def _overflow_message(what: str, channels) -> str:
    return (f"{what}: {', '.join(channels)} exceed{'s' if len(channels) == 1 else ''} the half range "
            "(65504) in the result; computed and written as float instead of inf")


def over(layers, *, warn=None) -> Layer:
    """``layers[0] over layers[1] over ...`` (premultiplied Porter-Duff over, Porter & Duff 1984).

    rgb = rgb_f + (1 - a_f) rgb_b, a = a_f + (1 - a_f) a_b, associative, so
    N layers are composited front to back in one pass.  Glow (alpha 0,
    rgb > 0) adds its rgb.  Z (when any input has Z) is the depth of the
    front-most non-empty pixel whose Z is not NaN.  Nothing behind an
    exactly opaque pixel is read.  Half inputs give a half result, unless
    a channel of it would overflow half: then it is computed again in
    float (with a warning naming the channel), never written as inf.
    """
    layers = align_views(layers)
    out = _over(layers, warn)
    lost = half_overflow(out, layers)
    if lost:
        warn_message(_overflow_message("over", lost), warn)
        out = _over(_as_float(layers), None)
    return carry_over(layers, out)


def _over(layers, warn) -> Layer:
    flat = kernels("flat")

    grid = _grid(layers, warn)
    rgba, view = grid.out_rgba()
    with_z = bool(grid.has_z.any())
    z = np.empty(grid.window.shape, np.float32) if with_z else np.empty((1, 1), np.float32)
    pair = _pair(grid)
    if pair is not None and grid.has_z.all() == with_z:
        rows = flat.over2_half_rows if grid.dtype == np.float16 else flat.over2_float_rows
        (f, b), (fz, bz), _ = pair
        rows(f, fz, b, bz, _pixels(grid, view), z, with_z)
    else:
        flat.over_rows(grid.rgbas, grid.zs, grid.has_z, grid.offs, _lut(), view, z, with_z, 0, view.shape[0])
    return _result(grid, rgba, z if with_z else None)


def zmin(layers, *, warn=None) -> Layer:
    """Per pixel the rgbaz of the input with the smallest Z (Duff's zmin, Duff 1985).

    Empty pixels never win, a NaN Z loses to every real depth (but beats
    empty), ties go to the earlier input.  Every input needs Z.
    """
    flat = kernels("flat")

    layers = align_views(layers)
    require_z(layers, "zmin")
    grid = _grid(layers, warn)
    rgba, view = grid.out_rgba()
    z = np.empty(grid.window.shape, np.float32)
    pair = _pair(grid)
    if pair is not None:
        rows = flat.zmin2_half_rows if grid.dtype == np.float16 else flat.zmin2_float_rows
        (f, b), (fz, bz), _ = pair
        rows(f, fz, b, bz, _pixels(grid, view), z)
    else:
        flat.zmin_rows(grid.rgbas, grid.zs, grid.offs, view, z, 0, view.shape[0])
    return carry_zmin(layers, _result(grid, rgba, z))


# --------------------------------------------------------------------------- comp

def parse_method(method: str) -> tuple[int, int]:
    """``auto[:K]``, ``analytic[:K]`` or ``subsample:K`` -> (kernel mode, K).

    K is the sampling grid (K x K points per pixel) of ``subsample``; for
    ``auto`` and ``analytic`` it is used only where three or more layers
    overlap in one pixel.

    >>> parse_method("subsample:8")
    (2, 8)
    """
    m = re.fullmatch(r"(auto|analytic|subsample)(?::(\d+))?", (method or "auto").strip().lower())
    if not m:
        raise UsageError(f"unknown --method '{method}' (choose auto, analytic or subsample:K)")
    k = int(m.group(2)) if m.group(2) else DEFAULT_K
    if not 1 <= k <= 64:
        raise UsageError(f"--method {method}: K must be between 1 and 64")
    mode = {"auto": MODE_AUTO, "analytic": MODE_ANALYTIC, "subsample": MODE_SUBSAMPLE}[m.group(1)]
    return mode, k


@dataclass
class Coverage:
    """Where ``comp`` computed coverage: ``beta`` (fraction of the pixel where input 0 is in
    front), ``examined`` (a cluster of two or more layers) and ``confused`` (the depth
    order changes inside the pixel), all ``(H, W)`` over ``window``."""

    beta: np.ndarray
    examined: np.ndarray
    confused: np.ndarray
    window: Window
    display: Window

    def as_layer(self) -> Layer:
        """R = beta, G = confused, B = examined, A = 1: an image to look at."""
        rgba = np.empty(self.window.shape + (4,), np.float32)
        rgba[..., 0] = self.beta
        rgba[..., 1] = self.confused
        rgba[..., 2] = self.examined
        rgba[..., 3] = 1.0
        return Layer(rgba=rgba, z=None, data_window=self.window, display_window=self.display,
                     channel_types={c: "float" for c in COLOUR})


def coarse_overlap(ranges) -> bool:
    """True when some two layers' W ranges (min, max over non-empty pixels) overlap: not disjoint."""
    spans = sorted((r for r in ranges if r[0] <= r[1]), key=lambda r: -r[1])
    return any(not a[0] > b[1] for a, b in zip(spans, spans[1:], strict=False))


def depth_disjoint_order(ws, closest: bool):
    """Global depth order of the layers when they are disjoint in depth over the whole image, else None.

    Each layer's range of W = 1/Z over its non-empty pixels, widened by
    twice its largest per-pixel footprint (the depth change across one
    pixel), must not overlap any other's.  Layers without non-empty pixels
    go last (they contribute nothing).
    """
    depth_extent_rows = kernels("coverage").depth_extent_rows

    spans = []
    empty = []
    for k, wl in enumerate(ws):
        if wl.size == 0:
            empty.append(k)
            continue
        rng = np.empty((wl.shape[0], 3), np.float64)
        depth_extent_rows(wl, rng)
        lo, hi, step = rng[:, 0].min(), rng[:, 1].max(), rng[:, 2].max()
        if lo > hi:
            empty.append(k)
            continue
        margin = 2.0 * step
        if closest:
            spans.append((hi, lo - margin, k))
        else:
            spans.append((hi + 0.5 * margin, lo - 0.5 * margin, k))
    spans.sort(key=lambda s: (-s[0], s[2]))
    for (_, lo_a, _), (hi_b, _, _) in zip(spans, spans[1:], strict=False):
        if not lo_a > hi_b:
            return None
    return [s[2] for s in spans] + empty


def comp(layers, *, method: str = "auto", z_filter: str = "closest", with_coverage: bool = False,
         log=None, warn=None):
    """Duff's ``comp`` of flat layers (Duff 1985): see the module text and :mod:`rgbaz.kernels.coverage`.

    ``z_filter`` says how the renderer filtered Z: ``closest`` (minimum over
    the pixel) or ``center``.  Returns the composite :class:`Layer`, and a
    :class:`Coverage` too when ``with_coverage``.  A half result that would
    overflow is computed in float instead, as in :func:`over`.
    """
    kw = dict(method=method, z_filter=z_filter, with_coverage=with_coverage, log=log)
    layers = align_views(layers)
    out = _comp(layers, warn=warn, **kw)
    lost = half_overflow(out[0] if with_coverage else out, layers)
    if lost:
        warn_message(_overflow_message("comp", lost), warn)
        out = _comp(_as_float(layers), warn=None, **kw)
    if has_extras(layers):
        def weigh(proxies):
            return _comp(proxies, method=method, z_filter=z_filter, with_coverage=False, log=None, warn=None,
                         weights=True).rgba

        carried = carry_comp(layers, out[0] if with_coverage else out, weigh)
        return (carried, out[1]) if with_coverage else carried
    return out


def _comp(layers, *, method, z_filter, with_coverage, log, warn, weights=False):
    """comp of ``layers`` (:func:`comp`); with ``weights`` the colour is float64, unrounded (comp's
    per-layer weights, :func:`rgbaz.ops.carry.comp_weights`), and layers disjoint in depth go
    through the comp kernel too rather than through ``over``."""
    comp_rows = kernels("coverage").comp_rows
    reciprocal_depth_rows = kernels("coverage").reciprocal_depth_rows

    mode, k_sub = parse_method(method)
    if z_filter not in ("closest", "center"):
        raise UsageError(f"unknown --z-filter '{z_filter}' (closest or center)")
    closest = z_filter == "closest"
    require_z(layers, "comp")
    grid = _grid(layers, warn)
    lut = _lut()
    pair = _pair(grid) if mode != MODE_SUBSAMPLE else None
    if pair is not None and grid.window.shape[0] * grid.window.shape[1] > 0:
        rgba, z, beta, flags = _comp_pair(layers, grid, pair, mode, closest, with_coverage, log, weights)
        return _comp_result(grid, rgba, z, beta, flags, with_coverage, log)
    rgbas, zs = grid.rgbas, grid.zs  # stacked: one kernel signature for every layer count
    ws = np.empty(zs.shape, np.float32)  # W = 1/Z of every layer (NaN where empty)
    ranges = []
    for px, z, wl in zip(rgbas, zs, ws, strict=True):
        if z.size:
            rr = np.empty((z.shape[0], 2), np.float64)
            reciprocal_depth_rows(px, z, lut, wl, rr)
            ranges.append((rr[:, 0].min(), rr[:, 1].max()))
    h, w = grid.window.shape
    n = len(layers)

    if mode == MODE_AUTO and not with_coverage and not weights and n > 1 and not coarse_overlap(ranges):
        # the stored depths are disjoint; confirm with each layer's depth change across a pixel
        order = depth_disjoint_order(ws, closest)
        if order is not None:
            del grid, rgbas, zs, ws  # over stacks the layers again: never two stacked copies
            if log:
                log("comp: the layers are disjoint in depth; compositing with over in depth order "
                    f"(front to back: {', '.join(layers[k].name or str(k) for k in order)})")
            return over([layers[k] for k in order], warn=warn)

    rgba, view = _out_rgba(grid, weights)
    z = np.empty((h, w), np.float32)
    beta = np.zeros((h, w) if with_coverage else (1, 1), np.float32)
    flags = np.zeros((h, w) if with_coverage else (1, 1), np.uint8)
    comp_rows(rgbas, zs, ws, grid.offs, lut, closest, mode, k_sub, view, z,
              with_coverage, beta, flags,
              np.zeros((h, n), np.int64), np.zeros((h, n), np.float64), np.zeros((h, n), np.float64),
              np.zeros((h, n), np.float64), np.zeros((h, n), np.int64), np.zeros((h, n, 3), np.float64),
              np.zeros((h, 4), np.float64), 0, h)
    return _comp_result(grid, rgba, z, beta, flags, with_coverage, log)


def _out_rgba(grid: Grid, weights: bool):
    """The colour output and the view the kernels write: float64 for comp's weights (float32 inputs)."""
    if weights:
        rgba = np.empty(grid.window.shape + (4,), np.float64)
        return rgba, rgba
    return grid.out_rgba()


def _comp_pair(layers, grid, pair, mode, closest, with_coverage, log, weights=False):
    """comp of two layers sharing the output window: one streaming pass that composites every pixel
    with ``over`` in its depth order and lists the candidates for coverage, then the analytic kernel
    on the candidates (:func:`rgbaz.kernels.coverage.comp2_rows`).  The same bytes as comp_rows."""
    cov = kernels("coverage")
    comp2_candidates, comp2_rows = cov.comp2_candidates, cov.comp2_rows

    h, w = grid.window.shape
    rows_per_chunk = max(4, -(-h // 32))  # a chunk re-inverts two rows of Z: a few % at 32 chunks
    chunks = -(-h // rows_per_chunk)
    rgba, view = _out_rgba(grid, weights)
    z = np.empty((h, w), np.float32)
    beta = np.empty((h, w) if with_coverage else (1, 1), np.float32)
    flags = np.empty((h, w) if with_coverage else (1, 1), np.uint8)
    cand = np.empty((h, w), np.int32)  # per row: the candidate columns (pages touched only as used)
    ncand = np.empty(h, np.int64)
    wrange = np.empty((h, 2, 2), np.float64)
    (f, b), (fz, bz), (pf, pb) = pair
    comp2_rows(f, fz, b, bz, closest, mode, with_coverage, rows_per_chunk,
               _pixels(grid, view), z, beta, flags, np.empty((chunks, 2, 3, w + 2), np.float32),
               np.empty((chunks, w), np.uint8), np.empty((chunks, w), np.uint8), cand, ncand, wrange,
               0, interleaved_iterations(chunks))
    if mode == MODE_AUTO and not with_coverage:
        ranges = [(wrange[:, k, 0].min(), wrange[:, k, 1].max()) for k in (0, 1)]
        if not coarse_overlap(ranges):
            order = depth_disjoint_order(_reciprocal_depths(pair), closest)
            if order is not None:
                # disjoint: over in the per-pixel depth order (phase 1) is over in this global order
                if log:
                    log("comp: the layers are disjoint in depth; compositing with over in depth order "
                        f"(front to back: {', '.join(layers[k].name or str(k) for k in order)})")
                return rgba, z, beta, flags
    comp2_candidates(pf, fz, pb, bz, _lut(), closest, cand, ncand,
                     view, with_coverage, beta, flags, 0, interleaved_iterations(h))
    return rgba, z, beta, flags


def _reciprocal_depths(pair):
    """W = 1/Z of both layers of a :func:`_pair` (NaN where empty), as :func:`depth_disjoint_order`
    takes them."""
    reciprocal_depth_rows = kernels("coverage").reciprocal_depth_rows
    ws = []
    _, zs, rgbas = pair
    for px, z in zip(rgbas, zs, strict=True):
        wl = np.empty(z.shape, np.float32)
        reciprocal_depth_rows(px, z, _lut(), wl, np.empty((z.shape[0], 2), np.float64))
        ws.append(wl)
    return tuple(ws)


def _comp_result(grid, rgba, z, beta, flags, with_coverage, log):
    h, w = grid.window.shape
    out = _result(grid, rgba, z)
    if not with_coverage:
        return out
    cov = Coverage(beta, (flags & FLAG_EXAMINED) != 0, (flags & FLAG_CONFUSED) != 0,
                   grid.window, grid.display)
    if log:
        log(f"comp: coverage computed on {int(cov.examined.sum())} pixels, "
            f"{int(cov.confused.sum())} confused, of {h * w}")
    return out, cov


# --------------------------------------------------------------------------- inputs: mattes, offsets

@dataclass(frozen=True)
class Attachment:
    """A ``--matte`` or an ``--offset``: ``value`` (a matte's ``FILE[:CHANNEL]``, an offset's whole-pixel
    ``(dx, dy)``) attached to input ``index`` (0-based).  ``text`` is what was given, for messages."""

    index: int
    value: object
    text: str = field(default="", compare=False)


def parse_attachment(text: str, what: str, n_inputs: int | None = None, value=None) -> Attachment:
    """``[INDEX=]VALUE`` -> :class:`Attachment`; INDEX (0-based, default 0 = the front-most input),
    VALUE through ``value`` (e.g. :func:`parse_offset`; None: kept as text).  With ``n_inputs`` the
    index is checked too (:func:`check_attachments`).

    >>> parse_attachment("1=matte.exr:A", "--matte", 2)
    Attachment(index=1, value='matte.exr:A', text='1=matte.exr:A')
    >>> parse_attachment("-3,4", "--offset", value=parse_offset).value
    (-3, 4)
    """
    m = re.fullmatch(r"(\d+)=(.+)", text)
    index, v = (int(m.group(1)), m.group(2)) if m else (0, text)
    a = Attachment(index, value(v) if value is not None else v, text)
    if n_inputs is not None:
        check_attachments([a], what, n_inputs)
    return a


def parse_offset(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*([+-]?\d+)\s*,\s*([+-]?\d+)\s*", text)
    if not m:
        raise UsageError(f"--offset {text}: expected X,Y in whole pixels")
    return int(m.group(1)), int(m.group(2))


def check_attachments(attachments, what: str, n_inputs: int) -> dict:
    """``attachments`` (:class:`Attachment`) checked against ``n_inputs`` inputs (an index out of range,
    an input given two): input index -> value."""
    of = {}
    for a in attachments:
        if not 0 <= a.index < n_inputs:
            raise UsageError(f"{what} {a.text or a.index}: input index {a.index} out of range (0..{n_inputs - 1})")
        if a.index in of:
            raise UsageError(f"{what} given twice for input {a.index}")
        of[a.index] = a.value
    return of


def read_matte(spec: str) -> tuple[np.ndarray, Window]:
    """A matte ``FILE[:CHANNEL]`` as float32 (H, W) over its data window.

    CHANNEL defaults to A, else Y, else R, else the file's only channel.
    """
    path, channel = split_spec(spec)
    inp = open_input(path)
    try:
        names = list(inp.spec().channelnames)
    finally:
        inp.close()
    if channel is None:
        for c in ("A", "Y", "R"):
            if c in names:
                channel = c
                break
        else:
            if len(names) != 1:
                raise InputError(f"cannot tell which channel is the matte (have: {', '.join(names)}); "
                                 "name it as FILE:CHANNEL", path)
            channel = names[0]
    if channel not in names:
        raise InputError(f"has no channel '{channel}' for a matte (have: {', '.join(names)})", path)
    layer = read_layer(path, extra=(channel,), colour=False)
    return layer.extra[channel], layer.data_window


def apply_matte(layer: Layer, matte: np.ndarray, window: Window) -> Layer:
    """``layer in matte``: rgba (premultiplied) times the matte value; 0 outside the matte's window.

    A one-bit matte (0/1) keeps or removes pixels; a grey matte scales them.
    Pixels the matte empties get Z = +inf (empty pixels have no depth).
    """
    dw = layer.data_window
    m = np.zeros(dw.shape, np.float32)
    inter = dw.intersect(window)
    if not inter.is_empty:
        m[inter.slices_in(dw)] = matte[inter.slices_in(window)]
    rgba = (layer.rgba.astype(np.float32) * m[..., None]).astype(layer.rgba.dtype)
    z = layer.z
    if z is not None:
        z = z.copy()
        z[empty_pixels(rgba)] = np.inf
    # carried colour-like channels are premultiplied as RGB is: the matte scales them too
    extra = {n: a * m if layer.kinds.get(n, "colour") == "colour" and a.dtype != np.uint32 else a
             for n, a in layer.extra.items()}
    return replace(layer, rgba=rgba, z=z, extra=extra)


def load_input(spec: str, *, matte: str | None = None, offset: tuple[int, int] | None = None,
               need_z: bool = False, allow_deep: bool = False, read_options=None, index: int = 0):
    """Read one input ``spec`` (``FILE[:NAME]``), multiply it by ``matte`` (``FILE[:CHANNEL]``, in the
    input's own pixel coordinates), then move it (with its matte) by ``offset`` (dx, dy) pixels.
    With ``allow_deep`` a deep input comes back as :class:`DeepLayer` (and takes neither).
    ``index`` is the input's position, for messages."""
    opts = dict(read_options or {})
    layer = read(spec, require_z=need_z, **opts) if allow_deep else read_layer(spec, require_z=need_z, **opts)
    if isinstance(layer, DeepLayer) and (matte is not None or offset is not None):
        raise UsageError(f"--matte and --offset apply to flat inputs; input {index} ({spec}) is deep")
    if matte is not None:
        layer = apply_matte(layer, *read_matte(matte))
    if offset is not None:
        layer = offset_layer(layer, *offset)
    return layer


def load_inputs(specs, *, mattes=(), offsets=(), need_z: bool = False, allow_deep: bool = False,
                read_options=None) -> list:
    """Read ``specs`` (``FILE[:NAME]``) and attach mattes and sprite offsets (:func:`load_input`).

    ``mattes`` and ``offsets`` are :class:`Attachment` (the command line's, parsed by the CLI) or
    their text, ``[INDEX=]FILE[:CHANNEL]`` and ``[INDEX=]X,Y``, parsed here; INDEX is the 0-based
    input position (default 0, the front-most input).
    """
    n = len(specs)
    matte_of = check_attachments([m if isinstance(m, Attachment) else parse_attachment(m, "--matte")
                                  for m in mattes], "--matte", n)
    offset_of = check_attachments([o if isinstance(o, Attachment)
                                   else parse_attachment(o, "--offset", value=parse_offset) for o in offsets],
                                  "--offset", n)
    return [load_input(spec, matte=matte_of.get(k), offset=offset_of.get(k), need_z=need_z, allow_deep=allow_deep,
                       read_options=read_options, index=k) for k, spec in enumerate(specs)]


def over_files(specs, *, mattes=(), offsets=(), read_options=None, log=None, warn=None) -> Layer:
    """Read, attach mattes/offsets (:func:`load_inputs`), ``over``: the Python call for files."""
    return over(load_inputs(specs, mattes=mattes, offsets=offsets, read_options=read_options), warn=warn)


def zmin_files(specs, *, mattes=(), offsets=(), read_options=None, log=None, warn=None) -> Layer:
    """Read, attach mattes/offsets (:func:`load_inputs`), ``zmin``: the Python call for files."""
    return zmin(load_inputs(specs, mattes=mattes, offsets=offsets, need_z=True,
                            read_options=read_options), warn=warn)
