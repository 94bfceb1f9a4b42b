"""Every channel through motion blur (docs/channels.md, "blur"): the channels beyond the beauty.

:mod:`rgbaz.ops.blur` blurs the beauty (``R G B A Z``) with its kernels; this
module blurs the other channels of the inputs (``Layer.extra``) alongside, by
the channel's kind (:mod:`rgbaz.ops.carry` picks a channel's alpha and view):

* **accumulation** from sub-frames (:class:`SubframeCarry`): a colour-like
  channel accumulates as RGB, ``c = sum_i w_i c_i`` in float64, left out and
  renormalised where the sub-frame's beauty is NaN, and composited with a
  static layer as RGB is (``zmin``: per sub-frame by depth; ``over``/``under``:
  once, after accumulation, by :func:`rgbaz.ops.carry.carry_over`).  A data
  channel is never averaged: it takes the value of the sub-frame nearest the
  shutter centre (``|t_i - centre|``; the earlier on ties) whose alpha for
  the channel is non-zero at the pixel.  With a static layer by depth, the
  static layer's value wins where it is nearer than that sub-frame (or no
  sub-frame covers the pixel); with ``over`` it gives the value only where
  no sub-frame does (``under``: where it has alpha).
* **vector blur** (:func:`vector_carry`): a colour-like channel is smeared by
  the same kernel run, with the channel in the colour slots and the same
  alpha, depth, vectors and edge planes, so that its footprints, their
  depth order, their coverage and the hole filling are RGB's (two channels
  a run).  A data channel takes the value of the front-most footprint (the
  smallest Z, the earlier time sample and the lower source pixel on ties) of
  any time sample that lands on the pixel with a non-zero alpha and weight;
  the static layer competes by depth (``zmin``) or fills what no footprint
  reaches (``over``).

The output has the union of the inputs' channels, typed as :mod:`rgbaz.ops.carry` types them.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..core.channels import DATA_KIND
from ..core.model import Layer, Window, pad_array
from .carry import _empty_out, _Inputs, carry_over, kind_of, out_type


@dataclass
class _Seen:
    """What the sub-frames said about their channels (a sub-frame is released after it is added):
    enough for :func:`rgbaz.ops.carry.kind_of` and :func:`rgbaz.ops.carry.out_type`."""

    extra: dict = field(default_factory=dict)
    kinds: dict = field(default_factory=dict)
    channel_types: dict = field(default_factory=dict)
    attributes: dict = field(default_factory=dict)


class SubframeCarry:
    """The extra channels of the sub-frames of :func:`rgbaz.ops.blur.blur_subframes` (module text).

    ``static`` is the static layer (its own window) or None; ``depth_static``: it is composited
    with each sub-frame by depth (``zmin``), else once after accumulation; ``centre`` the shutter's.
    """

    def __init__(self, union: Window, centre: float, static: Layer | None, depth_static: bool):
        self.union = union
        self.centre = float(centre)
        self.static = static
        self.depth_static = depth_static and static is not None
        self.names: list[str] = []
        self.seen: list[_Seen] = []
        self.acc: dict = {}      # colour name -> float64 sum
        self.value: dict = {}    # data name -> the chosen sub-frame's value
        self.rank: dict = {}     # data name -> that sub-frame's distance from the centre (inf: none)
        self.depth: dict = {}    # data name -> that sub-frame's depth there (for a static layer by depth)
        self._static_inp = _Inputs([self.static], union) if self.static is not None else None
        if self.static is not None:
            for n in self.static.extra:
                self._new(n, self.static)

    @property
    def active(self) -> bool:
        return bool(self.names)

    def _layers(self):
        return self.seen + ([self.static] if self.static is not None else [])

    def _new(self, name: str, layer: Layer) -> None:
        self.names.append(name)
        if name not in self.acc and name not in self.value:
            kind = kind_of(name, [layer])
            if kind == DATA_KIND:
                self.value[name] = None  # typed when first given (uint stays uint)
                self.rank[name] = np.full(self.union.shape, np.inf)
                self.depth[name] = np.full(self.union.shape, np.inf, np.float32)
            else:
                self.acc[name] = np.zeros(self.union.shape, np.float64)

    def add(self, layer: Layer, weight: float, time: float) -> None:
        """Add a sub-frame (its data window inside the union) with its shutter weight and time."""
        if not layer.extra or layer.data_window.is_empty:
            return
        self.seen.append(_Seen(extra=dict.fromkeys(layer.extra, True), kinds=dict(layer.kinds),
                               channel_types=dict(layer.channel_types), attributes=layer.attributes or {}))
        for n in layer.extra:
            if n not in self.acc and n not in self.value:
                self._new(n, layer)
        dw = layer.data_window
        sl = dw.slices_in(self.union)
        inp = _Inputs([layer], dw)
        valid = ~np.isnan(np.asarray(layer.rgba, np.float32)).any(axis=-1)  # the beauty's NaN rule
        dist = abs(float(time) - self.centre)
        names = list(layer.extra)
        if self.depth_static:  # the sub-frame hides the static layer's channels it lacks where it is in front
            names += [n for n in self.static.extra if n in self.acc and n not in layer.extra]
        for n in names:
            c = layer.extra.get(n)
            a = inp.alpha(0, n)
            pre = inp.view_prefix(n)
            if n in self.acc:
                v = np.where(valid, 0.0 if c is None else c, 0.0).astype(np.float64)
                if self.depth_static:
                    z = inp.depth(0, pre)
                    z = np.full(dw.shape, np.inf, np.float32) if z is None else z
                    sc, sa, sz = self._static_at(n, pre, sl)
                    front = (z <= sz) | np.isnan(sz)  # the kernel's: ties go to the sub-frame
                    a64 = np.where(valid, a, 0.0).astype(np.float64)
                    v = np.where(front, v - a64 * sc, (1.0 - sa) * v)
                self.acc[n][sl] += weight * v
            else:
                take = valid & (a != 0) & (dist < self.rank[n][sl])
                if self.value[n] is None:
                    self.value[n] = _empty_out(n, self._layers(), self.union.shape)
                np.copyto(self.value[n][sl], c, where=take, casting="unsafe")
                self.rank[n][sl][take] = dist
                z = inp.depth(0, pre)
                if z is not None:
                    np.copyto(self.depth[n][sl], z, where=take)

    def _static_at(self, name: str, prefix: str, sl):
        inp = self._static_inp
        c = inp.channel(0, name)
        sc = np.zeros(self.union.shape, np.float64) if c is None else c.astype(np.float64)
        sa = inp.alpha(0, name).astype(np.float64)
        sz = inp.depth(0, prefix)
        sz = np.full(self.union.shape, np.inf, np.float32) if sz is None else sz
        return sc[sl], sa[sl], sz[sl]

    def finish(self, result: Layer, moving: np.ndarray, missing: np.ndarray, op: str | None) -> Layer:
        """The channels onto the blurred ``result`` (the union window).  ``moving`` is the accumulated
        colour before a static layer joins once (``op`` ``over``/``under``; None: no static layer, or
        joined by depth); ``missing`` the weight left out per pixel (NaN colour)."""
        if not self.active:
            return result
        layers = self._layers()
        valid = 1.0 - missing
        whole = (slice(None), slice(None))
        values = {}
        for n in self.names:
            if n in self.acc:
                with np.errstate(invalid="ignore", divide="ignore"):
                    out = np.where(valid > 1e-12, self.acc[n] / valid, np.nan)  # finish_accumulation's
                if self.depth_static:
                    out = out + self._static_at(n, self._static_inp.view_prefix(n), whole)[0]
                values[n] = out.astype(np.float32)
                continue
            out = self.value[n]
            if out is None:
                out = _empty_out(n, layers, self.union.shape)
            c = self._static_inp.channel(0, n) if self.static is not None else None
            if c is not None:
                _, sa, sz = self._static_at(n, self._static_inp.view_prefix(n), whole)
                none = np.isinf(self.rank[n])
                if self.depth_static:  # the moving value wins ties and a NaN static depth, as in the kernel
                    win = (sa != 0) & (none | (sz < self.depth[n]))
                elif op == "under":
                    win = sa != 0
                else:
                    win = (sa != 0) & none
                np.copyto(out, c, where=win, casting="unsafe")
            values[n] = out
        kinds = {n: kind_of(n, layers) for n in values}
        types = {n: out_type(n, layers) for n in values}
        if op in ("over", "under"):
            # colour-like channels: the static layer joins as over joins it (the data ones are above)
            colour = [n for n in values if kinds[n] != DATA_KIND]
            m = Layer(rgba=moving, z=result.z, data_window=self.union, display_window=result.display_window,
                      extra={n: values[n] for n in colour}, kinds={n: kinds[n] for n in colour},
                      channel_types={n: types[n] for n in colour}, attributes=result.attributes)
            s = replace(self.static, extra={n: v for n, v in self.static.extra.items() if n in colour})
            joined = carry_over([m, s] if op == "over" else [s, m], result).extra
            values = {n: joined.get(n, values[n]) for n in values}
        result.extra = values
        result.kinds = kinds
        for n in values:
            result.channel_types[n] = types[n]
        return result


# --------------------------------------------------------------------------- vector blur

def _proxy(layer: Layer, names, alpha: np.ndarray, nonempty: np.ndarray) -> Layer:
    """A layer that the vector-blur kernels treat exactly as ``layer`` (the same empty pixels, alpha,
    depth) and that holds ``names`` (one or two channels) in R and G: B marks the non-empty pixels."""
    shape = layer.data_window.shape
    rgba = np.zeros(shape + (4,), np.float32)
    for j, n in enumerate(names):
        c = layer.extra.get(n)
        if c is not None:
            rgba[..., j] = c
    rgba[..., 3] = alpha
    rgba[~nonempty] = 0  # a value where the beauty is empty would make the proxy non-empty there
    rgba[..., 2] = nonempty
    return Layer(rgba=rgba, z=layer.z, data_window=layer.data_window, display_window=layer.display_window,
                 name=layer.name)


def _nonempty(layer: Layer) -> np.ndarray:
    return np.any(np.asarray(layer.rgba) != 0, axis=-1)


def vector_carry(layer: Layer, run, fronts, *, static: Layer | None = None) -> tuple[Layer, dict]:
    """:func:`rgbaz.ops.blur.vector_blur` of ``layer`` with its extra channels (and ``static``'s;
    module text).  ``run(proxies)`` is :func:`rgbaz.ops.blur._vector_blur` of the layer with the
    vectors, shutter, samples and options (``proxies``: pairs of layers holding channels in their
    colour slots); ``fronts(live, window)`` is :func:`rgbaz.ops.blur.front_footprints` with them.
    Returns the blurred layer and the blur's facts."""
    layers = [layer] + ([static] if static is not None else [])
    names = []
    for L in layers:
        names += [n for n in L.extra if n not in names]
    inp = _Inputs([layer], layer.data_window)
    sinp = _Inputs([static], static.data_window) if static is not None else None
    ne = _nonempty(layer)
    sne = _nonempty(static) if static is not None else None
    batches: dict = {}
    for n in names:
        if kind_of(n, layers) != DATA_KIND:
            key = (id(inp.alpha(0, n)), id(sinp.alpha(0, n)) if sinp is not None else None)
            batches.setdefault(key, []).append(n)
    pairs, proxies = [], []
    for group in batches.values():
        for i in range(0, len(group), 2):
            pair = group[i:i + 2]
            pairs.append(pair)
            proxies.append((_proxy(layer, pair, inp.alpha(0, pair[0]), ne),
                            _proxy(static, pair, sinp.alpha(0, pair[0]), sne) if static is not None else None))
    result, info, accs = run(proxies)
    values = {}
    for pair, acc in zip(pairs, accs, strict=True):
        for j, n in enumerate(pair):
            values[n] = acc[..., j].astype(np.float32)
    data = [n for n in names if n not in values]
    if data:
        values.update(_front_values(layer, result.data_window, data, inp, ne, fronts, layers, static, sinp,
                                    info["static_op"]))
    result.extra = {n: values[n] for n in names}
    result.kinds = {n: kind_of(n, layers) for n in names}
    for n in names:
        result.channel_types[n] = out_type(n, layers)
    return result, info


def _front_values(layer, out_w: Window, data, inp, ne, fronts, layers, static, sinp, static_op) -> dict:
    """Data channels through vector blur: the value of the front-most footprint landing on each pixel
    (:func:`rgbaz.ops.blur.front_footprints` of the pixels with the channel's alpha), or the static
    layer's (module text)."""
    H, W = out_w.shape
    groups: dict = {}
    for n in data:
        a = inp.alpha(0, n)
        groups.setdefault(id(a), (a, []))[1].append(n)
    out = {}
    for a, names in groups.values():
        best_src, best_z = fronts(ne & (a != 0), out_w)
        for n in names:
            vals = _empty_out(n, layers, (H * W,))
            c = layer.extra.get(n)
            got = best_src >= 0 if c is not None else np.zeros(H * W, bool)  # a static-only channel
            if c is not None:
                vals[got] = np.asarray(c).ravel()[best_src[got]]
            vals, got = vals.reshape(H, W), got.reshape(H, W)
            if static is not None and n in static.extra:
                sw = static.data_window
                sc = pad_array(static.extra[n], sw, out_w, 0)
                sa = pad_array(sinp.alpha(0, n), sw, out_w, 0) != 0
                if static_op == "zmin":
                    sz = pad_array(static.z, sw, out_w, np.inf)
                    win = sa & (~got | (sz < best_z.reshape(H, W)))  # a footprint wins a tie, as in the kernel
                else:
                    win = sa & ~got
                np.copyto(vals, sc, where=win, casting="unsafe")
            out[n] = vals
    return out
