"""Every channel through the flat operators: the channels beyond the beauty (docs/channels.md).

The operators composite the beauty (``R G B A Z``) with their kernels; this
module composites the other channels of the inputs (``Layer.extra``, which the
reader fills when it carries channels, :class:`rgbaz.core.channels.ChannelRules`)
onto the result, by the channel's kind:

* a **colour-like** channel composites with the same operator as RGB, with
  its own alpha (``diffuse.A``), its view's (``left.A``) or the beauty's
  (:func:`rgbaz.core.channels.alpha_channel`):

  - ``over``: ``c = sum_k T_k c_k``, ``T_k = prod_{j<k} (1 - a_j)``;
  - ``zmin``: the value of the input that wins the pixel;
  - ``comp``: ``c = sum_k w_k c_k``: every comp is linear in the colour given
    the layers' alpha, depth and emptiness, so the comp kernel runs once per
    two inputs with a one-hot colour (layer k's weight ``w_k`` per pixel, in
    float64), with the channels' alpha and the view's depth and emptiness,
    and every colour channel of that alpha is the weighted sum of the
    inputs' values, rounded once (to half when the comp would have been
    half): the coverage is RGB's;

* a **data** channel takes the value of the front-most input that
  contributes to the pixel: for ``over`` the first input (in input order)
  whose alpha there is non-zero and that is not behind an opaque pixel, for
  ``zmin`` and ``comp`` the nearest non-empty input (``zmin``'s winner).

Two inputs that both have a channel on the output window (the common case)
go through the one-pass kernels of :mod:`rgbaz.kernels.carry`; the other
cases through numpy, by the same rules.

A channel that an input lacks counts as 0 in it (colour) or as no value
(data: the next contributing input gives it; 0 where none does).  In a
multi-view file a channel of another view (``left.R``, ``forward.left.u``)
uses that view's alpha and Z (``left.A``, ``left.Z``).

The output has the union of the inputs' channels, each in the type it had
(half when every input that has it stored half, uint stays uint).
"""
from __future__ import annotations

import numpy as np

from ..core.channels import COLOUR_KIND, DATA_KIND, ChannelRules, alpha_channel, view_of, view_prefix
from ..core.model import Layer, Window, empty_pixels, pad_array
from ..kernels.aot import kernels

_DEFAULT_RULES = ChannelRules()


def has_extras(layers) -> bool:
    return any(getattr(layer, "extra", None) for layer in layers)


def _views(layers) -> tuple:
    views = (layers[0].attributes or {}).get("multiView") if layers else None
    return tuple(views) if isinstance(views, (tuple, list)) else ()


def channel_union(layers) -> list[str]:
    """The extra channels of every input, in order of first appearance."""
    names = []
    seen = set()
    for layer in layers:
        for n in layer.extra:
            if n not in seen:
                seen.add(n)
                names.append(n)
    return names


def kind_of(name: str, layers) -> str:
    """The kind the first input that has ``name`` gave it (its reader's rules), else by name."""
    for layer in layers:
        if name in layer.extra:
            kind = layer.kinds.get(name)
            if kind is None:
                kind = _DEFAULT_RULES.kind(name, layer.channel_types.get(name, "float"), layer.attributes)
            return kind
    return COLOUR_KIND


def out_type(name: str, layers) -> str:
    types = {layer.channel_types.get(name, "float") for layer in layers if name in layer.extra}
    if "uint" in types:
        return "uint"
    return "half" if types == {"half"} else "float"


class _Inputs:
    """The inputs' arrays on the output window (float32; padded copies only where windows differ)."""

    def __init__(self, layers, window: Window):
        self.layers = layers
        self.window = window
        self.views = _views(layers)
        self._cache: dict = {}

    def channel(self, k: int, name: str, fill=0.0):
        """Layer k's channel ``name`` (an extra, or a beauty column R G B A / Z) on the window, or None;
        ``fill`` outside the layer's data window."""
        key = (k, name, fill)
        if key not in self._cache:
            layer = self.layers[k]
            if name in "RGBA" and len(name) == 1:
                a = np.ascontiguousarray(layer.rgba[..., "RGBA".index(name)], np.float32)
            elif name == "Z":
                a = layer.z
            else:
                a = layer.extra.get(name)
            if a is not None:
                a = pad_array(a, layer.data_window, self.window, fill)
            self._cache[key] = a
        return self._cache[key]

    def own(self, k: int, name: str):
        """Layer k's extra channel ``name`` as it is (no padded copy) and the slices of the window it
        covers, or (None, None)."""
        layer = self.layers[k]
        a = layer.extra.get(name)
        if a is None:
            return None, None
        inter = layer.data_window.intersect(self.window)
        if inter.is_empty:
            return None, None
        return a[inter.slices_in(layer.data_window)], inter.slices_in(self.window)

    def alpha(self, k: int, name: str) -> np.ndarray:
        """The alpha that layer k's channel ``name`` composites with (module text)."""
        layer = self.layers[k]
        a_name = alpha_channel(name, set(layer.extra), self.views)
        if a_name is None:
            a_name = view_prefix(name, view_of(name, self.views), self.views) + "A"
            if a_name not in layer.extra:
                a_name = "A"
        return self.channel(k, a_name)

    def pair(self, name: str, dtype):
        """The two inputs' channel ``name`` as they are, when both have it on exactly the output window,
        C-contiguous and of ``dtype`` (float32 or uint32): the case of :mod:`rgbaz.kernels.carry`.
        Else None."""
        if len(self.layers) != 2 or dtype not in (np.float32, np.uint32) or not all(self.window.shape):
            return None
        got = []
        for layer in self.layers:
            a = layer.extra.get(name)
            if (a is None or layer.data_window != self.window or a.dtype != dtype or a.shape != self.window.shape
                    or not a.flags.c_contiguous):
                return None
            got.append(a)
        return tuple(got)

    def view_prefix(self, name: str) -> str:
        return view_prefix(name, view_of(name, self.views), self.views)

    def nonempty(self, k: int, prefix: str) -> np.ndarray:
        """Layer k's non-empty pixels in the view whose beauty is under ``prefix`` ('' = the beauty)."""
        key = (k, "nonempty", prefix)
        if key not in self._cache:
            layer = self.layers[k]
            if not prefix:
                ne = ~empty_pixels(layer.rgba)
                ne = pad_array(ne, layer.data_window, self.window, False)
            else:
                ne = np.zeros(self.window.shape, bool)
                for c in "RGBA":
                    a = self.channel(k, prefix + c)
                    if a is not None:
                        ne |= a != 0
            self._cache[key] = ne
        return self._cache[key]

    def depth(self, k: int, prefix: str) -> np.ndarray | None:
        """Layer k's depth in the view under ``prefix`` (+inf outside its window; the beauty's Z when
        the view has none)."""
        z = self.channel(k, prefix + "Z", np.inf) if prefix else None
        return z if z is not None else self.channel(k, "Z", np.inf)


def _fill_of(name: str, layers) -> np.ndarray:
    """The value of a channel where no input gives it one, as a 1-element array of the output's type:
    0, or +inf for a depth (an empty pixel has no depth, as the beauty's Z)."""
    if out_type(name, layers) == "uint":
        return np.zeros(1, np.uint32)
    if name.rpartition(".")[2] in ("Z", "ZBack") and kind_of(name, layers) == DATA_KIND:
        return np.full(1, np.inf, np.float32)
    return np.zeros(1, np.float32)


def _empty_out(name: str, layers, shape) -> np.ndarray:
    """The output of a channel before any input gives it a value (:func:`_fill_of`)."""
    fill = _fill_of(name, layers)
    return np.full(shape, fill[0], fill.dtype)


def no_value(name: str, layers) -> float:
    """A data channel's value where no input gives it one (as :func:`_empty_out`)."""
    return float(_empty_out(name, layers, (1,))[0])


def _finish(result: Layer, layers, values: dict) -> Layer:
    result.extra = dict(values)
    result.kinds = {n: kind_of(n, layers) for n in values}
    for n in values:
        result.channel_types[n] = out_type(n, layers)
    return result


# --------------------------------------------------------------------------- over

def carry_over(layers, result: Layer) -> Layer:
    """The extra channels of ``layers`` onto ``over``'s ``result`` (module text)."""
    if not has_extras(layers):
        return result
    inp = _Inputs(layers, result.data_window)
    shape = result.data_window.shape
    transmit: dict = {}  # alphas per input -> the transmittance in front of each input

    def transmittance(name):
        alphas = [inp.alpha(k, name) for k in range(len(layers))]
        key = tuple(id(a) for a in alphas)
        if key not in transmit:
            ts = [None]  # T_0 = 1
            t = None
            for a in alphas[:-1]:
                t = (1.0 - a) if t is None else t * (1.0 - a)
                ts.append(t)
            transmit[key] = (ts, alphas)
        return transmit[key]

    values = {}
    for name in channel_union(layers):
        data = kind_of(name, layers) == DATA_KIND
        fill = _fill_of(name, layers)
        pair = inp.pair(name, fill.dtype)
        if pair is not None and (data or fill.dtype == np.float32):
            # two inputs on the output window: one pass (rgbaz.kernels.carry), the same rules
            a, b = pair
            alpha_a, alpha_b = (np.ascontiguousarray(inp.alpha(k, name), np.float32) for k in (0, 1))
            out = np.empty(shape, fill.dtype)
            if data:
                kernels("carry").over2_data_rows(a, alpha_a, b, alpha_b, fill, out)
            else:
                kernels("carry").over2_colour_rows(a, alpha_a, b, out)
            values[name] = out
            continue
        ts, alphas = transmittance(name)
        out = _empty_out(name, layers, shape)
        # each input only over its own window (no padded copies of the channels)
        if data:
            filled = np.zeros(shape, bool)
            for k in range(len(layers)):
                c, sl = inp.own(k, name)
                if c is None:
                    continue
                take = alphas[k][sl] != 0
                take &= ~filled[sl]
                if ts[k] is not None:
                    take &= ts[k][sl] > 0
                np.copyto(out[sl], c, where=take, casting="unsafe")
                filled[sl] |= take
        else:
            for k in range(len(layers)):
                c, sl = inp.own(k, name)
                if c is None:
                    continue
                if ts[k] is None:
                    out[sl] += c
                else:
                    out[sl] += ts[k][sl] * c
        values[name] = out
    return _finish(result, layers, values)


# --------------------------------------------------------------------------- zmin and the nearest input

def nearest_input(inp: _Inputs, prefix: str) -> np.ndarray:
    """Per pixel the index of the nearest non-empty input in the view under ``prefix`` (zmin's rule:
    empty never wins, NaN loses to every depth, ties go to the earlier input), -1 where all are empty."""
    n = len(inp.layers)
    idx = np.empty(inp.window.shape, np.int8)  # at most 63 inputs (rgbaz.ops.composite.MAX_LAYERS)
    if n == 2 and idx.size:
        z = [inp.depth(k, prefix) for k in range(n)]
        if all(d is not None for d in z):  # one pass (rgbaz.kernels.carry), the same order
            ne = [inp.nonempty(k, prefix).view(np.uint8) for k in range(n)]
            z = [np.ascontiguousarray(d, np.float32) for d in z]
            kernels("carry").nearest2_rows(ne[0], z[0], ne[1], z[1], idx)
            return idx
    # float32 keys: NaN loses to every depth (the largest float), +inf depth the one below it; an
    # empty pixel is +inf (never wins); argmin gives ties to the earlier input
    big = np.finfo(np.float32).max
    below = np.nextafter(big, np.float32(0))
    keys = np.empty((n,) + inp.window.shape, np.float32)
    any_ne = np.zeros(inp.window.shape, bool)
    for k in range(n):
        ne = inp.nonempty(k, prefix)
        z = inp.depth(k, prefix)
        key = keys[k]
        if z is None:
            key.fill(below)
        else:
            np.copyto(key, z)
            key[np.isposinf(key)] = below
            key[np.isnan(key)] = big
        key[~ne] = np.inf
        any_ne |= ne
    # argmin along the first axis, in passes over whole images (numpy's is strided): strict < keeps
    # the earlier input on ties
    idx.fill(0)
    best = keys[0]
    for k in range(1, n):
        better = keys[k] < best
        idx[better] = k
        np.minimum(best, keys[k], out=best)
    idx[~any_ne] = -1
    return idx


class _Winners:
    """:func:`nearest_input` of a view and, per input, where it wins (computed once, used per channel)."""

    def __init__(self, inp: _Inputs, prefix: str):
        self.idx = nearest_input(inp, prefix)
        self._masks: dict = {}

    def mask(self, k: int, sl) -> np.ndarray:
        if k not in self._masks:
            self._masks[k] = self.idx[sl] == k
        return self._masks[k]


def _take(inp: _Inputs, name: str, winners: _Winners, layers) -> np.ndarray:
    fill = _fill_of(name, layers)
    pair = inp.pair(name, fill.dtype)
    if pair is not None:  # two inputs on the output window: one pass (rgbaz.kernels.carry)
        out = np.empty(inp.window.shape, fill.dtype)
        kernels("carry").pick2_rows(winners.idx, *pair, fill, out)
        return out
    out = _empty_out(name, layers, inp.window.shape)
    for k in range(len(layers)):
        c, sl = inp.own(k, name)
        if c is not None:
            np.copyto(out[sl], c, where=winners.mask(k, sl), casting="unsafe")
    return out


def carry_zmin(layers, result: Layer) -> Layer:
    """The extra channels onto ``zmin``'s ``result``: every channel from the input that wins the pixel."""
    if not has_extras(layers):
        return result
    inp = _Inputs(layers, result.data_window)
    winners: dict = {}
    values = {}
    for name in channel_union(layers):
        pre = inp.view_prefix(name)
        if pre not in winners:
            winners[pre] = _Winners(inp, pre)
        values[name] = _take(inp, name, winners[pre], layers)
    return _finish(result, layers, values)


# --------------------------------------------------------------------------- comp

def carry_comp(layers, result: Layer, weigh) -> Layer:
    """The extra channels onto ``comp``'s ``result``.  ``weigh(proxies)`` is the float64 colour of the
    comp of flat layers with the same method and Z filter (:func:`comp_weights`); colour channels are
    the weighted sums of the inputs with comp's per-layer weights, once per view and alpha, data
    channels from the nearest input (module text)."""
    if not has_extras(layers):
        return result
    inp = _Inputs(layers, result.data_window)
    winners: dict = {}
    values = {}
    batches: dict = {}  # (view prefix, alphas) -> colour channels
    for name in channel_union(layers):
        pre = inp.view_prefix(name)
        if kind_of(name, layers) == DATA_KIND:
            if pre not in winners:
                winners[pre] = _Winners(inp, pre)
            values[name] = _take(inp, name, winners[pre], layers)
        else:
            key = (pre, tuple(id(inp.alpha(k, name)) for k in range(len(layers))))
            batches.setdefault(key, []).append(name)
    for (pre, _), names in batches.items():
        weights = comp_weights(inp, names[0], pre, weigh)
        for name in names:
            values[name] = _weighted(inp, name, weights)
        del weights
    order = channel_union(layers)
    return _finish(result, layers, {n: values[n] for n in order})


def comp_weights(inp: _Inputs, name: str, prefix: str, weigh) -> np.ndarray:
    """Per input k and pixel the weight ``w_k`` of its colour in the comp of the inputs' view under
    ``prefix`` with the alpha of channel ``name``: ``(N, H, W)`` float64.

    ``weigh`` (the comp with float64 colour) of float32 proxies of the inputs: A the channel's alpha,
    Z the view's, and a one-hot colour: 1 where the view is non-empty in the R (G) slot of the run's
    first (second) input, in B for every other input, so that every proxy is empty exactly where its
    view is and one run gives two inputs' weights.  A value where the view is empty gets weight 0 (it
    would make the proxy non-empty there).
    """
    n = len(inp.layers)
    shape = inp.window.shape
    weights = np.zeros((n,) + shape, np.float64)
    if not all(shape):
        return weights
    rgbas, zs, ne = [], [], []
    for k in range(n):
        ne.append(inp.nonempty(k, prefix))
        rgba = np.zeros(shape + (4,), np.float32)
        rgba[..., 3] = inp.alpha(k, name)
        rgbas.append(rgba)
        z = inp.depth(k, prefix)
        zs.append(np.full(shape, np.inf, np.float32) if z is None
                  else np.ascontiguousarray(np.where(ne[k], z, np.float32(np.inf)), np.float32))
    for r in range(0, n, 2):
        run = [k for k in (r, r + 1) if k < n]
        for k in range(n):
            if r:
                rgbas[k][..., :3] = 0
            rgbas[k][..., run.index(k) if k in run else 2] = ne[k]
        got = weigh([Layer(rgba=rgbas[k], z=zs[k], data_window=inp.window, display_window=layer.display_window,
                           name=layer.name) for k, layer in enumerate(inp.layers)])
        for slot, k in enumerate(run):
            weights[k] = got[..., slot]
    return weights


def _half_comp(inp: _Inputs, name: str) -> bool:
    """True when comp would composite channel ``name`` in half: every input's beauty is half and every
    input that has the channel stored it half."""
    return all(layer.rgba.dtype == np.float16 for layer in inp.layers) and all(
        layer.channel_types.get(name) == "half" for layer in inp.layers if name in layer.extra)


def _weighted(inp: _Inputs, name: str, weights: np.ndarray) -> np.ndarray:
    """Colour channel ``name`` of the comp: ``sum_k w_k c_k`` in float64 (a term of weight 0 not read),
    rounded once to float32, or to half when comp would have been half (:func:`_half_comp`)."""
    half = _half_comp(inp, name)
    shape = inp.window.shape
    pair = inp.pair(name, np.float32)
    if pair is not None:
        out = np.empty(shape, np.float32)
        kernels("carry").weighted2_rows(weights[0], pair[0], weights[1], pair[1], half, out)
        return out
    acc = np.zeros(shape, np.float64)
    for k in range(len(inp.layers)):
        c = inp.channel(k, name)
        if c is not None:
            w = weights[k]
            acc += np.where(w != 0, w * c, 0.0)
    return acc.astype(np.float16).astype(np.float32) if half else acc.astype(np.float32)


# --------------------------------------------------------------------------- deep: the front-most sample

def front_samples(offsets_rows, z: np.ndarray, alpha: np.ndarray, pixels: int) -> np.ndarray:
    """Per pixel the index of the front-most sample with non-zero alpha (smallest Z; a tie goes to the
    earlier input), -1 where there is none.  ``offsets_rows``: each input's ``pixels + 1`` offsets into
    the stacked sample arrays ``z`` and ``alpha`` (an input's samples contiguous, in pixel order)."""
    pix = np.concatenate([np.repeat(np.arange(pixels, dtype=np.int64), np.diff(off)) for off in offsets_rows]
                         + [np.empty(0, np.int64)])
    sample = np.concatenate([np.arange(off[0], off[-1], dtype=np.int64) for off in offsets_rows]
                            + [np.empty(0, np.int64)])
    alive = alpha[sample] != 0
    pix, sample = pix[alive], sample[alive]
    order = np.lexsort((np.nan_to_num(z[sample], nan=np.inf), pix))  # stable: earlier input first on ties
    pix, sample = pix[order], sample[order]
    first_pix, first = np.unique(pix, return_index=True)
    out = np.full(pixels, -1, np.int64)
    out[first_pix] = sample[first]
    return out


def data_from_front(result: Layer, names, kinds: dict, offsets_rows, z, alpha, values: dict) -> Layer:
    """The data channels of a flattened deep ``result`` replaced by the front-most contributing sample's
    value (the flatten's over would blend them); ``values``: name -> the stacked samples' column."""
    data = [n for n in names if kinds.get(n) == DATA_KIND]
    if not data:
        return result
    h, w = result.data_window.shape
    idx = front_samples(offsets_rows, z, alpha, h * w)
    seen = idx >= 0
    for n in data:
        out = _empty_out(n, [result], (h * w,)) if n in result.extra else np.zeros(h * w, np.float32)
        out[seen] = values[n][idx[seen]]
        result.extra[n] = out.reshape(h, w)
    result.kinds = dict(kinds)
    return result
