"""Motion blur: a frame is an interval of time, not an instant (docs/design.md, "Motion blur").

Two ways in:

* :func:`blur_subframes` accumulates sub-frame renders of one frame,
  ``out = sum_i w_i rgba_i`` with normalised shutter weights ``w_i``, in
  premultiplied colour and float64, streaming (one sub-frame in memory at a
  time, one frame-sized accumulator covering the union of the data
  windows, found from the headers before any pixel is read).  With box
  weights the result is the mean of the inputs.  Output Z is the nearest Z
  over the sub-frames.
* :func:`blur_vectors` smears one frame along its motion-vector channels:
  each pixel is scattered to ``p + t (u, v)`` for ``samples`` times ``t``
  across the shutter, samples landing on a pixel are composited front to
  back by Z (near fast objects smear over the far background, not the
  other way round), and the slices are averaged with the shutter weights.

A static layer (rendered once) joins either without being in
every sub-frame.  ``over`` is linear in the front layer's premultiplied
colour and alpha, so for normalised weights

    sum_i w_i (M_i over S) = sum_i w_i (M_i + (1 - a_i) S) = (sum_i w_i M_i) over S

exactly: the static layer is composited once, after accumulation
(``static_op="over"``; likewise ``"under"``, ``S over M``).  When the static
layer is in front of moving parts somewhere, the per-sub-frame result
depends on Z pixel by pixel and is not linear; ``"zmin"`` composites every
sub-frame with the static layer by depth (the nearer ``over`` the farther,
Duff's zmin for opaque pixels) and accumulates that.  ``"auto"`` uses
``"zmin"`` when the sub-frames and the static layer all have Z (it equals
``"over"`` wherever the static layer is behind), else ``"over"``.

Shutter (the names of renderers and Nuke's TimeBlur): an interval
``[open, close]`` in frames relative to the frame's time, from
``--shutter-angle`` (degrees; 360 = the whole frame interval) and
``--shutter-offset start|centre|end`` or given directly.  Sub-frame times default
to the centres of N equal slices of that interval.  Weights: ``box`` 1,
``tent`` ``1 - |t - c| / (L / 2)``, ``gaussian`` ``exp(-(t - c)^2 / (2 (L/6)^2))``
(centre ``c``, length ``L``; 0 outside the interval), normalised to sum 1.

>>> s = make_shutter("box", angle=180, offset="start")
>>> (s.open, s.close), s.slice_times(2).tolist()
((0.0, 0.5), [0.125, 0.375])
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError, UsageError
from ..kernels.aot import kernels
from ..kernels.codes import HALF_TO_FLOAT
from ..core.limits import check_union, check_window
from ..core.model import Layer, Window, union_window
from .carry_blur import SubframeCarry, vector_carry

# the choices of blur's options (core.formats, where the command line reads them without this module)
from ..core.formats import OFFSETS, SHAPES, STATIC_OPS, VECTOR_DIRECTIONS  # noqa: E402,F401


# --------------------------------------------------------------------------- shutter

@dataclass(frozen=True)
class Shutter:
    """Shutter interval ``[open, close]`` (frames, relative to the frame time) and weight shape."""

    open: float = -0.5
    close: float = 0.5
    shape: str = "box"

    @property
    def length(self) -> float:
        return self.close - self.open

    @property
    def centre(self) -> float:
        return 0.5 * (self.open + self.close)

    def slice_times(self, n: int) -> np.ndarray:
        """Centres of ``n`` equal slices of the interval."""
        return self.open + (np.arange(n, dtype=np.float64) + 0.5) * (self.length / n)

    def weight(self, t) -> np.ndarray:
        """Un-normalised shutter function at times ``t`` (0 outside ``[open, close]``)."""
        t = np.asarray(t, dtype=np.float64)
        inside = (t >= self.open - 1e-12) & (t <= self.close + 1e-12)
        if self.shape == "box":
            w = np.ones_like(t)
        elif self.shape == "tent":
            half = 0.5 * self.length
            w = np.clip(1.0 - np.abs(t - self.centre) / half, 0.0, None) if half > 0 else np.ones_like(t)
        elif self.shape == "gaussian":
            sigma = self.length / 6.0
            w = np.exp(-0.5 * ((t - self.centre) / sigma) ** 2) if sigma > 0 else np.ones_like(t)
        else:
            raise UsageError(f"unknown shutter shape '{self.shape}' (choose from {', '.join(SHAPES)})")
        return np.where(inside, w, 0.0)

    def weights(self, times) -> np.ndarray:
        """Normalised weights (sum 1) of samples at ``times``."""
        w = self.weight(times)
        total = w.sum()
        if not total > 0:
            raise UsageError(f"no sub-frame time lies inside the shutter [{self.open:g}, {self.close:g}] "
                             f"with non-zero {self.shape} weight")
        return w / total


def make_shutter(shape: str = "box", angle: float | None = None, offset: str = "centre",
                 open: float | None = None, close: float | None = None) -> Shutter:
    """Shutter from a renderer's / TimeBlur's terms.

    ``angle`` degrees (default 360) opens for ``angle / 360`` of a frame,
    starting at the frame time (``start``), centred on it (``centre``) or
    ending at it (``end``); ``open``/``close`` give the interval directly.
    """
    if shape not in SHAPES:
        raise UsageError(f"unknown shutter shape '{shape}' (choose from {', '.join(SHAPES)})")
    if (open is None) != (close is None):
        raise UsageError("--open and --close go together")
    if open is not None:
        if angle is not None:
            raise UsageError("give either --shutter-angle or --open/--close, not both")
        if not close > open:
            raise UsageError(f"--close ({close:g}) must be after --open ({open:g})")
        return Shutter(float(open), float(close), shape)
    angle = 360.0 if angle is None else float(angle)
    if not angle > 0:
        raise UsageError("--shutter-angle must be positive")
    length = angle / 360.0
    key = {"center": "centre", "centered": "centre", "centred": "centre"}.get(offset, offset)
    if key == "start":
        return Shutter(0.0, length, shape)
    if key == "centre":
        return Shutter(-0.5 * length, 0.5 * length, shape)
    if key == "end":
        return Shutter(-length, 0.0, shape)
    raise UsageError(f"unknown --shutter-offset '{offset}' (choose from {', '.join(OFFSETS)})")


def parse_times(text: str, n: int) -> np.ndarray:
    """``--times``: a comma list of ``n`` times, or ``A:B`` for the centres of ``n`` slices of ``[A, B]``.

    >>> parse_times("0:1", 4).tolist()
    [0.125, 0.375, 0.625, 0.875]
    """
    text = str(text).strip()
    try:
        if ":" in text:
            a, b = (float(x) for x in text.split(":"))
            return Shutter(a, b).slice_times(n)
        times = np.array([float(x) for x in text.split(",") if x.strip()], dtype=np.float64)
    except ValueError:
        raise UsageError(f"bad --times '{text}' (a comma list, or START:END)") from None
    if len(times) != n:
        raise UsageError(f"--times gives {len(times)} times for {n} sub-frames")
    return times


# --------------------------------------------------------------------------- results

@dataclass
class BlurResult:
    """The blurred layer, messages for stderr (warnings; notes worth saying by default; details
    for -v), the strobing analysis and facts."""

    layer: Layer
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    details: list = field(default_factory=list)
    analysis: dict | None = None
    info: dict = field(default_factory=dict)


@dataclass
class _Header:
    spec: str
    path: str
    data: Window
    display: Window
    has_z: bool
    half: bool


def read_header(spec_str: str, every_view: bool = False) -> _Header:
    """Windows and channel facts of ``FILE[:NAME]`` from its header only (no pixels are decoded).
    ``every_view``: the reader carries channels, so a multi-part multi-view file is read whole, on
    the union of its parts' windows (:mod:`rgbaz.io.views`)."""
    from ..io.exr import _subimage_specs, choose_part, open_input, spec_channel_types, spec_windows, split_spec
    from ..io.views import file_views, part_names

    path, name = split_spec(spec_str)
    inp = open_input(path)
    try:
        choice = choose_part(inp, path, name)
        spec = choice.spec
        if spec.deep:
            raise InputError("is a deep image; blur needs flat sub-frames (flatten it first)", path)
        names = list(spec.channelnames)
        types = spec_channel_types(spec)
        pre = choice.prefix
        data, disp = spec_windows(spec)
        if every_view and name is None:
            specs = _subimage_specs(inp)
            views = file_views(specs) if len(specs) > 1 else ()
            if views:  # every part, under the single-part names (the default view's beauty unprefixed)
                names = [n for sp in specs for n in part_names(sp, views)]
                types = [t for sp in specs for t in spec_channel_types(sp)]
                data = union_window([spec_windows(sp)[0] for sp in specs])
        colour = [types[names.index(pre + c)] for c in ("R", "G", "B", "A", "Y") if pre + c in names]
        return _Header(spec_str, path, data, disp, (pre + "Z") in names,
                       bool(colour) and all(t == "half" for t in colour))
    finally:
        inp.close()


def _colour_dtype(halves) -> type:
    return np.float16 if all(halves) else np.float32


def _nan_warning(name: str, count: int, what: str) -> str:
    return f"{name}: {count} pixel(s) with NaN colour left out of the {what} at those pixels"


# --------------------------------------------------------------------------- accumulation

def _times_and_weights(shutter: Shutter, times, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n`` sub-frame times (default: the centres of ``n`` slices of the shutter) and their
    normalised weights."""
    times = shutter.slice_times(n) if times is None else np.asarray(times, dtype=np.float64)
    if len(times) != n:
        raise UsageError(f"{len(times)} times for {n} sub-frames")
    if n > 1 and not np.all(np.diff(times) > 0):
        raise UsageError("sub-frame times must increase (give the sub-frames in time order)")
    return times, shutter.weights(times)


@dataclass
class _Plan:
    """What the headers decide before any pixel is read."""

    headers: list            # of the sub-frames that are read (weight > 0), in time order
    static: _Header | None
    union: Window            # the accumulator's window: the union of every data window
    op: str                  # the static op, ``auto`` resolved
    all_z: bool              # every sub-frame has Z (the output has Z)
    dtype: type              # the output colour type
    warnings: list


def _plan(specs, used, static: str | None, static_op: str, every_view: bool = False) -> _Plan:
    headers = [read_header(specs[i], every_view) for i in used]
    static_hdr = read_header(static, every_view) if static else None
    windows = [h.data for h in headers] + ([static_hdr.data] if static_hdr else [])
    union = check_union(windows, [h.spec for h in headers] + ([static] if static_hdr else []),
                        bytes_per_pixel=60)  # float64 accumulators, Z, weights, the output
    warnings = []
    odd = [h.spec for h in headers[1:] if h.display != headers[0].display]
    if odd:
        warnings.append(f"{odd[0]}: display window differs from {headers[0].spec}'s "
                        f"({len(odd)} sub-frame(s)); keeping the first")
    all_z = all(h.has_z for h in headers)
    no_z = [h.spec for h in headers if not h.has_z]
    if no_z and len(no_z) < len(headers):
        warnings.append(f"{no_z[0]}: no Z channel ({len(no_z)} of {len(headers)} sub-frames have none); "
                        "the output has no Z")
    op = static_op
    if static_hdr is not None and op == "auto":
        op = "zmin" if (all_z and static_hdr.has_z) else "over"
    if static_hdr is not None and op == "zmin" and not (all_z and static_hdr.has_z):
        missing = next(h.spec for h in headers + [static_hdr] if not h.has_z)
        raise InputError("has no Z channel, which --static-op zmin needs", missing)
    dtype = _colour_dtype([h.half for h in headers] + ([static_hdr.half] if static_hdr else []))
    return _Plan(headers, static_hdr, union, op, all_z, dtype, warnings)


class _Accumulator:
    """``sum_i w_i rgba_i`` in float64 over the union window, the nearest Z and the weight left out
    at each pixel (NaN colour), filled by :mod:`rgbaz.kernels.blur`.

    With ``depth_static`` each sub-frame is composited with the static layer by depth as it is added
    (``static_op="zmin"``), so the kernels get the static pixels; otherwise they get 1-pixel dummies.
    """

    def __init__(self, union: Window, depth_static: bool, srgba: np.ndarray, sz: np.ndarray):
        h, w = union.shape
        self.union = union
        self.acc = np.zeros((h, w, 4), dtype=np.float64)
        self.zacc = np.full((h, w), np.inf, dtype=np.float32)
        self.missing = np.zeros((h, w), dtype=np.float64)
        self.depth_static = depth_static
        if depth_static:
            self.srgba, self.sz = srgba, sz
        else:
            self.srgba, self.sz = np.zeros((1, 1, 4), np.float32), np.full((1, 1), np.inf, np.float32)

    def add(self, layer: Layer, weight: float, with_z: bool) -> int:
        """Add ``weight`` times a sub-frame (a non-empty data window inside the union); returns how
        many of its pixels have a NaN colour (left out)."""
        kb = kernels("blur")
        dw = layer.data_window
        if dw.intersect(self.union) != dw:  # the kernels do not check their bounds
            raise InputError(f"data window {dw.as_list()} is not the one its header gave before (outside "
                             f"{self.union.as_list()}): did the file change while it was read?", layer.name or None)
        oy, ox = dw.y0 - self.union.y0, dw.x0 - self.union.x0
        has_z = layer.z is not None and with_z
        z = np.ascontiguousarray(layer.z) if has_z else np.zeros((1, 1), dtype=np.float32)
        nan_rows = np.zeros(dw.height, dtype=np.int64)
        if layer.rgba.dtype == np.float16:
            bits = np.ascontiguousarray(layer.rgba).view(np.uint16)
            kb.accumulate_half(self.acc, self.zacc, self.missing, bits, HALF_TO_FLOAT, z, has_z, weight,
                               oy, ox, self.depth_static, self.srgba, self.sz, nan_rows)
        else:
            rgba = np.ascontiguousarray(layer.rgba, dtype=np.float32)
            kb.accumulate_float(self.acc, self.zacc, self.missing, rgba, z, has_z, weight,
                                oy, ox, self.depth_static, self.srgba, self.sz, nan_rows)
        return int(nan_rows.sum())

    def finish(self) -> np.ndarray:
        """The accumulated colour renormalised where weight was left out (``+ S`` with a static layer
        composited by depth); the accumulator is released."""
        out = np.empty(self.acc.shape, dtype=np.float64)
        kernels("blur").finish_accumulation(self.acc, self.missing, self.depth_static, self.srgba, out)
        self.acc = None
        return out


def _read_static(spec: str, union: Window, op: str, read_options: dict):
    """The static layer padded to the union window, its colour and its Z as the kernels take them."""
    from ..io.exr import read_layer
    from .align import pad_layer

    layer = pad_layer(read_layer(spec, **read_options), union)
    srgba = np.ascontiguousarray(layer.rgba, dtype=np.float32)
    if layer.z is not None:
        sz = np.ascontiguousarray(layer.z, dtype=np.float32)
    elif op == "zmin":
        sz = np.full(union.shape, np.inf, dtype=np.float32)
    else:
        sz = np.full((1, 1), np.inf, dtype=np.float32)
    return layer, srgba, sz


def _with_static(out: np.ndarray, srgba: np.ndarray, op: str) -> np.ndarray:
    """The accumulated moving layers ``M`` and the static layer ``S`` composited once (exact for a
    normalised shutter, see the module text): ``M over S`` or ``S over M``."""
    s = srgba.astype(np.float64)
    if op == "over":
        out += (1.0 - out[..., 3:4]) * s
        return out
    return s + (1.0 - s[..., 3:4]) * out


def blur_subframes(specs, *, shutter: Shutter | None = None, times=None, static: str | None = None,
                   static_op: str = "auto", read_options: dict | None = None, analyse: bool = True,
                   progress=None, alpha_threshold: float = 0.1) -> BlurResult:
    """Accumulate sub-frames ``specs`` (in time order) into one motion-blurred frame.

    ``out = sum_i w_i rgba_i`` with ``w = shutter.weights(times)`` (times
    default to the centres of ``len(specs)`` slices of the shutter);
    sub-frames with weight 0 are not read.  Colour is accumulated in
    float64 and written in the inputs' precision; Z is the nearest over
    the sub-frames (empty pixels are ignored).  A NaN colour in a sub-frame
    pixel is left out there and the remaining weights are renormalised;
    each such file is named in :attr:`BlurResult.warnings`.  ``static`` is a
    layer rendered once, composited with ``static_op`` (see module doc).
    ``progress(done, total)`` is called after each sub-frame.

    Example: two sub-frames with alpha 1 and 0 at a pixel give alpha 0.5.
    """
    from ..io.exr import read_layer
    from .strobe import StrobeAnalyser, report_messages

    specs = list(specs)
    if not specs:
        raise UsageError("blur needs at least one sub-frame")
    if static_op not in STATIC_OPS:
        raise UsageError(f"unknown --static-op '{static_op}' (choose from {', '.join(STATIC_OPS)})")
    shutter = shutter or Shutter()
    n = len(specs)
    times, weights = _times_and_weights(shutter, times, n)
    used = [i for i in range(n) if weights[i] > 0]
    read_options = dict(read_options or {})

    rules = read_options.get("channels")
    every_view = rules is not None and rules.carry != ()  # as the reader decides (io.exr._carries_any)
    plan = _plan(specs, used, static, static_op, every_view)  # headers first: the accumulator covers every window
    union, display, op = plan.union, plan.headers[0].display, plan.op
    warnings = list(plan.warnings)
    static_layer = None
    srgba, sz = np.zeros((1, 1, 4), np.float32), np.full((1, 1), np.inf, np.float32)
    if plan.static is not None:
        static_layer, srgba, sz = _read_static(static, union, op, read_options)
    accumulator = _Accumulator(union, op == "zmin", srgba, sz)
    carry = SubframeCarry(union, shutter.centre, static_layer, op == "zmin")  # the channels beyond the beauty
    analyser = (StrobeAnalyser(shutter.length, alpha_threshold=alpha_threshold)
                if analyse and len(used) > 1 else None)
    attributes = {}
    nan_total = 0
    for k, i in enumerate(used):
        hdr = plan.headers[k]
        layer = read_layer(specs[i], **read_options)
        if k == 0:
            attributes = layer.attributes
        dw = layer.data_window
        if not dw.is_empty:
            nans = accumulator.add(layer, float(weights[i]), plan.all_z)
            carry.add(layer, float(weights[i]), float(times[i]))
            if nans:
                nan_total += nans
                warnings.append(_nan_warning(hdr.spec, nans, "accumulation"))
        if analyser is not None:
            alpha = layer.rgba[..., 3] if not dw.is_empty else np.zeros((0, 0), np.float32)
            rgb = layer.rgba[..., :3] if not dw.is_empty else None  # used only for opaque sub-frames
            analyser.add(alpha, dw, display, float(times[i]), hdr.spec, rgb=rgb, z=layer.z)
        del layer
        if progress is not None:
            progress(k + 1, len(used))

    out = accumulator.finish()
    joined = op if static_layer is not None and op in ("over", "under") else None
    moving = out.copy() if joined and carry.active else None  # _with_static composites in place
    if joined:
        out = _with_static(out, srgba, op)
    z_out = None
    if plan.all_z:
        z_out = accumulator.zacc
        if static_layer is not None and static_layer.z is not None:
            z_out = np.fmin(z_out, static_layer.z)
    channel_types = {c: ("half" if plan.dtype == np.float16 else "float") for c in "RGBA"}
    if z_out is not None:
        channel_types["Z"] = "float"
    layer = Layer(rgba=out.astype(plan.dtype), z=z_out, data_window=union, display_window=display,
                  channel_types=channel_types, attributes=attributes, name="blur")
    layer = carry.finish(layer, moving, accumulator.missing, joined)
    notes: list[str] = []
    details: list[str] = []
    analysis = None
    if analyser is not None:
        analysis = analyser.report()
        w2, notes, details = report_messages(analysis)
        warnings.extend(w2)
    info = dict(mode="accumulate", subframes=n, read=len(used), skipped=n - len(used),
                shutter=dict(open=shutter.open, close=shutter.close, shape=shutter.shape),
                times=[float(t) for t in times], weights=[float(w) for w in weights],
                static_op=(op if plan.static else None), window=union.as_list(), nan_pixels=nan_total)
    return BlurResult(layer, warnings, notes, details, analysis, info)


# --------------------------------------------------------------------------- vector blur

#: vector blur moves an opaque surface's edge pixels as straight edges (:func:`rgbaz.kernels.blur.edge_planes`)
#: where a pixel moves at most this far between time samples, as uniform boxes where it moves further
EDGE_STEP_PX = 1.0


def vector_blur(layer: Layer, u: np.ndarray, v: np.ndarray, *, shutter: Shutter | None = None,
                samples: int = 16, static: Layer | None = None, static_op: str = "auto",
                fill_holes: bool = True, edges: bool = True, progress=None) -> tuple[Layer, dict]:
    out, info, _ = _vector_blur(layer, u, v, shutter=shutter, samples=samples, static=static, static_op=static_op,
                                fill_holes=fill_holes, edges=edges, progress=progress)
    return out, info


def _vector_blur(layer: Layer, u: np.ndarray, v: np.ndarray, *, shutter: Shutter | None = None,
                 samples: int = 16, static: Layer | None = None, static_op: str = "auto",
                 fill_holes: bool = True, edges: bool = True, progress=None, proxies=()):
    """Blur ``layer`` along per-pixel motion ``(u, v)`` (pixels per frame, v down the rows).

    For each of ``samples`` times ``t`` (centres of equal slices of the
    shutter, relative to the frame's time) every non-empty pixel's unit box
    moves to ``p + t (u, v)`` and is split over the pixels it overlaps by
    area (bilinear weights; an edge pixel of an opaque surface that moves at most
    :data:`EDGE_STEP_PX` between samples, with ``edges``, as the straight edge
    its coverage says, :func:`rgbaz.kernels.blur.edge_plane_pixel`); the footprints on each pixel are sorted by Z
    and composited front to back by area (ties keep scan order; see
    :func:`rgbaz.kernels.blur.area_over`).  The part of a pixel nothing moved
    onto after its object moved away is the background that object leaves
    behind: with a static layer, the static layer; otherwise the nearest
    farther (or empty) pixel behind the object along its motion (see
    :func:`rgbaz.kernels.blur.fill_hole`).  The slices are averaged with the
    shutter weights.  Without Z, faster pixels
    count as nearer (moving objects over their background).  A static layer
    is placed behind every sample (``over``) or among them by its Z
    (``zmin``; ``auto`` = ``zmin`` when both have Z).  Returns the layer
    and facts (window, largest step between samples in pixels).
    ``progress(done, total)`` is called after each time sample.

    Zero vectors give back the input: ``vector_blur(l, 0 * u, 0 * v)`` == ``l``.

    ``proxies`` (:func:`_vector_blur`): pairs of layers (on ``layer``'s and ``static``'s windows) that
    are empty exactly where ``layer`` and ``static`` are and hold other channels in their colour
    slots; each is composited from the same footprints (one scatter pass per time sample for all),
    and their float64 accumulations are returned after the layer and the facts.
    """
    from .align import pad_layer

    if samples < 1:
        raise UsageError("--samples must be at least 1")
    if static_op not in STATIC_OPS:
        raise UsageError(f"unknown --static-op '{static_op}' (choose from {', '.join(STATIC_OPS)})")
    shutter, times, weights, rgba, u, v, z = _vector_inputs(layer, u, v, shutter, samples)
    nonempty = np.any(rgba != 0, axis=-1)
    src = layer.data_window
    # output window: the source window grown by the furthest displacement
    if nonempty.any() and not src.is_empty:
        tmin, tmax = float(times.min()), float(times.max())
        uu, vv = u[nonempty], v[nonempty]
        ext = [np.floor(min(0.0, tmin * uu.max(), tmin * uu.min(), tmax * uu.max(), tmax * uu.min())),
               np.floor(min(0.0, tmin * vv.max(), tmin * vv.min(), tmax * vv.max(), tmax * vv.min())),
               np.ceil(max(0.0, tmin * uu.max(), tmin * uu.min(), tmax * uu.max(), tmax * uu.min())),
               np.ceil(max(0.0, tmin * vv.max(), tmin * vv.min(), tmax * vv.max(), tmax * vv.min()))]
        out_w = Window(src.x0 + int(ext[0]), src.y0 + int(ext[1]), src.x1 + int(ext[2]), src.y1 + int(ext[3]))
        speed = float(np.hypot(uu, vv).max())
    else:
        out_w, speed = src, 0.0
    op = static_op
    if static is not None:
        out_w = out_w.union(static.data_window)
        if op == "auto":
            op = "zmin" if (layer.z is not None and static.z is not None) else "over"
        if op == "under":
            raise UsageError("--static-op under is not offered with --vectors (use zmin with Z)")
        if op == "zmin" and (layer.z is None or static.z is None):
            raise InputError("has no Z channel, which --static-op zmin needs",
                             layer.name if layer.z is None else static.name)
    # 60 bytes per output pixel, and the 32 of the edge planes per source pixel (a subset of the window)
    check_window(out_w, layer.name, what="the window the vectors smear into", bytes_per_pixel=92)
    H, W = out_w.shape
    acc = np.zeros((H, W, 4), dtype=np.float64)
    zacc = np.full((H, W), np.inf, dtype=np.float32)
    if static is not None:
        sp = pad_layer(static, out_w)
        srgba = np.ascontiguousarray(sp.rgba, dtype=np.float32)
        sz = (np.ascontiguousarray(sp.z, dtype=np.float32) if sp.z is not None
              else np.full((H, W), np.inf, np.float32))
        static_mode = 2 if op == "zmin" else 1
    else:
        srgba, sz, static_mode = np.zeros((1, 1, 4), np.float32), np.full((1, 1), np.inf, np.float32), 0
    offsets, order, target, wts, cover = _scatter_buffers(src, out_w)
    scratch = np.zeros((H, 5), dtype=np.float64)
    oy, ox = src.y0 - out_w.y0, src.x0 - out_w.x0
    kb = kernels("blur")
    planes = _edge_planes(rgba, u, v, shutter, samples, edges)
    extra = []  # the proxies' colour, static colour and accumulator (their Z is the layer's)
    for p, sp in proxies:
        ps = (np.ascontiguousarray(pad_layer(sp, out_w).rgba, dtype=np.float32) if sp is not None
              else np.zeros((1, 1, 4), np.float32))
        extra.append((np.ascontiguousarray(p.rgba, dtype=np.float32), ps, np.zeros((H, W, 4), np.float64)))
    pz = np.full((H, W), np.inf, dtype=np.float32) if extra else None
    for k, (t, wt) in enumerate(zip(times, weights, strict=True)):
        if wt != 0:
            kb.bucket_samples(rgba, z, u, v, float(t), oy, ox, H, W, offsets, order, target, wts, cover, planes)
            kb.composite_slice(rgba, z, u, v, 1.0 if t >= 0 else -1.0, oy, ox, offsets, order, wts, cover,
                               float(wt), static_mode, srgba, sz, bool(fill_holes), acc, zacc, scratch, planes)
            for prgba, psrgba, pacc in extra:
                kb.composite_slice(prgba, z, u, v, 1.0 if t >= 0 else -1.0, oy, ox, offsets, order, wts, cover,
                                   float(wt), static_mode, psrgba, sz, bool(fill_holes), pacc, pz, scratch, planes)
        if progress is not None:
            progress(k + 1, len(times))
    dtype = layer.rgba.dtype if static is None else _colour_dtype(
        [layer.rgba.dtype == np.float16, static.rgba.dtype == np.float16])
    dtype = dtype if dtype in (np.float16, np.float32) else np.float32
    has_z = layer.z is not None or (static is not None and static.z is not None)
    out = Layer(rgba=acc.astype(dtype), z=zacc if has_z else None, data_window=out_w,
                display_window=layer.display_window,
                channel_types={**{c: ("half" if dtype == np.float16 else "float") for c in "RGBA"},
                               **({"Z": "float"} if has_z else {})},
                attributes=layer.attributes, name="vector blur")
    step = speed * shutter.length / samples
    info = dict(mode="vectors", samples=samples, window=out_w.as_list(),
                shutter=dict(open=shutter.open, close=shutter.close, shape=shutter.shape),
                static_op=(op if static is not None else None), max_speed_px=speed,
                max_step_px=step, smooth_samples=max(1, math.ceil(speed * shutter.length - 1e-9)))
    return out, info, [e[2] for e in extra]


def _vector_inputs(layer: Layer, u, v, shutter: Shutter | None, samples: int):
    """The shutter, its time samples and weights, and the arrays the vector-blur kernels take: colour,
    vectors and depth (without Z, faster = nearer)."""
    shutter = shutter or Shutter()
    times = shutter.slice_times(samples)
    rgba = np.ascontiguousarray(layer.rgba, dtype=np.float32)
    u = np.ascontiguousarray(u, dtype=np.float32)
    v = np.ascontiguousarray(v, dtype=np.float32)
    z = layer.z if layer.z is not None else -np.hypot(u, v)
    return shutter, times, shutter.weights(times), rgba, u, v, np.ascontiguousarray(z, dtype=np.float32)


def _scatter_buffers(src: Window, out_w: Window):
    """The scatter kernel's buffers (:func:`rgbaz.kernels.blur.bucket_samples`): offsets, order,
    target, weights and cover."""
    H, W = out_w.shape
    h, w = src.shape
    entries = max(1, 4 * h * w)  # a footprint overlaps at most four output pixels
    return (np.zeros(H * W + 1, dtype=np.int64), np.zeros(entries, dtype=np.int64),
            np.zeros(entries, dtype=np.int64), np.zeros(entries, dtype=np.float64),
            np.zeros(H * W, dtype=np.float64))


def _edge_planes(rgba: np.ndarray, u, v, shutter: Shutter, samples: int, edges: bool) -> np.ndarray:
    """The edge planes of the source pixels that move as straight edges (:func:`vector_blur`)."""
    h, w = rgba.shape[:2]
    planes = np.zeros((h, w, 4), dtype=np.float64)
    # while a pixel steps more than EDGE_STEP_PX between samples, the uniform box's softer edge hides
    # some of the strobing between the copies (measured on moving_disc: the edges lose at 8-32 samples
    # of a 63 px motion, win from 64 on); below it the edge is where the frame says
    fast = np.hypot(u, v) * (shutter.length / samples) > EDGE_STEP_PX
    if edges and not fast.all():
        kernels("blur").edge_planes(rgba, planes)
        planes[fast] = (0.0, 0.0, 0.0, 1.0)
    else:  # no pixel moves as an edge: the planes pass is not run
        planes[..., 3] = 1.0
    return planes


def front_footprints(layer: Layer, u: np.ndarray, v: np.ndarray, live: np.ndarray, out_w: Window, *,
                     shutter: Shutter | None = None, samples: int = 16, edges: bool = True):
    """Per pixel of ``out_w`` (flattened) the source index (row-major in ``layer``'s window; -1: none)
    and the Z of the front-most footprint of a ``live`` source pixel that lands on it at any time
    sample with non-zero weight: the footprints of :func:`vector_blur` (its scatter kernel, edge
    planes and depth order: smallest Z, then the lower source index), the earlier time sample on a
    tie.  What a data channel takes (:func:`rgbaz.ops.carry_blur.vector_carry`)."""
    shutter, times, weights, rgba, u, v, z = _vector_inputs(layer, u, v, shutter, samples)
    planes = _edge_planes(rgba, u, v, shutter, samples, edges)
    only = np.ascontiguousarray(np.where(live[..., None], rgba, np.float32(0)))  # the others as empty
    src = layer.data_window
    H, W = out_w.shape
    offsets, order, target, wts, cover = _scatter_buffers(src, out_w)
    best_z = np.full(H * W, np.inf, np.float32)
    best = np.full(H * W, -1, np.int64)
    zflat = z.ravel()
    kb = kernels("blur")
    for t, wt in zip(times, weights, strict=True):
        if wt == 0:
            continue
        kb.bucket_samples(only, z, u, v, float(t), src.y0 - out_w.y0, src.x0 - out_w.x0, H, W, offsets, order,
                          target, wts, cover, planes)
        p = np.flatnonzero(offsets[1:] > offsets[:-1])
        s = order[offsets[p]] >> 2  # each bucket is sorted nearest first
        zs = zflat[s]
        better = zs < best_z[p]  # strict: an earlier time sample keeps a tie
        best_z[p[better]] = zs[better]
        best[p[better]] = s[better]
    return best, best_z


def blur_vectors(spec: str, vectors: str = "motion", *, shutter: Shutter | None = None, samples: int = 16,
                 vector_scale: float = 1.0, y_up: bool = False, direction: str = "forward",
                 static: str | None = None, static_op: str = "auto", read_options: dict | None = None,
                 fill_holes: bool = True, edges: bool = True, progress=None) -> BlurResult:
    """Read ``FILE[:NAME]`` with channels ``VECTORS.u``/``VECTORS.v`` and :func:`vector_blur` it.

    Vectors are pixels per frame.  ``vector_scale`` multiplies them (e.g.
    renderers that store displacement per half frame, or per second:
    1/fps); ``y_up`` flips v for vectors whose v points up the image (Nuke's
    and most renderers' convention: their y axis points up); ``direction``
    ``backward`` negates both for vectors that point to where the pixel was
    a frame earlier (Nuke's ``backward`` layer) rather than to where it will
    be a frame later (``forward``, the default).  NaN vectors count as no
    motion and NaN colours as empty; both are reported.
    ``progress`` as for :func:`vector_blur`.
    """
    from ..io.exr import read_layer

    if direction not in VECTOR_DIRECTIONS:
        raise UsageError(f"unknown vector direction '{direction}' (choose from {', '.join(VECTOR_DIRECTIONS)})")
    read_options = dict(read_options or {})
    names = (f"{vectors}.u", f"{vectors}.v")
    layer = read_layer(spec, extra=names, **read_options)
    su = np.float32(vector_scale if direction == "forward" else -vector_scale)
    u = layer.extra[names[0]] * su
    v = layer.extra[names[1]] * (-su if y_up else su)
    warnings = []
    bad_vec = ~(np.isfinite(u) & np.isfinite(v))
    if bad_vec.any():
        warnings.append(f"{spec}: {int(bad_vec.sum())} pixel(s) with NaN or infinite motion vectors "
                        "treated as not moving")
        u = np.where(bad_vec, 0, u)
        v = np.where(bad_vec, 0, v)
    rgba = layer.rgba
    bad_col = np.isnan(rgba).any(axis=-1)
    if bad_col.any():
        warnings.append(_nan_warning(spec, int(bad_col.sum()), "vector blur (treated as empty)"))
        rgba = np.where(bad_col[..., None], 0, rgba).astype(layer.rgba.dtype)
    from dataclasses import replace
    rules = read_options.get("channels")  # the channels it carries (the vectors too, unless the rules say not)
    full = replace(layer, rgba=rgba, extra={n: c for n, c in layer.extra.items()
                                            if rules is not None and rules.carries(n)})
    layer = replace(full, extra={})
    static_layer = read_layer(static, **read_options) if static else None
    carry = bool(full.extra or (static_layer is not None and static_layer.extra))
    if not carry:
        out, info = vector_blur(layer, u, v, shutter=shutter, samples=samples, static=static_layer,
                                static_op=static_op, fill_holes=fill_holes, edges=edges, progress=progress)
    else:
        def run(proxies):  # the blur, and from the same footprints that of layers holding other channels
            return _vector_blur(layer, u, v, shutter=shutter, samples=samples, static=static_layer,
                                static_op=static_op, fill_holes=fill_holes, edges=edges, progress=progress,
                                proxies=proxies)

        def fronts(live, out_w):
            return front_footprints(layer, u, v, live, out_w, shutter=shutter, samples=samples, edges=edges)

        out, info = vector_carry(full, run, fronts, static=static_layer)
    details = [f"vector blur: {samples} samples are up to {info['max_step_px']:.2f} px apart at the fastest "
               f"pixel; {info['smooth_samples']} samples give 1-pixel steps"]
    return BlurResult(out, warnings, [], details, None, info)
