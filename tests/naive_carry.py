"""The previous way ``comp`` carried colour-like channels: the comp kernel again per two channels.

The reference for the weights of :func:`rgbaz.ops.carry.comp_weights` (tests/test_carry.py): every
comp is linear in the colour given the layers' alpha, depth and emptiness, so running the comp itself
on proxies that hold the channels in their colour slots (same alpha, depth and emptiness) gives each
channel's composite directly, at the cost of one whole comp per two channels.
"""
from __future__ import annotations

import numpy as np

from rgbaz.core.channels import DATA_KIND
from rgbaz.core.model import Layer
from rgbaz.ops import carry
from rgbaz.ops import composite as C


def proxy_comp_channels(layers, window, *, method="auto", z_filter="closest") -> dict:
    """Each colour-like extra channel of ``layers`` through ``comp`` on proxies, two at a time: name ->
    (H, W) float32 on ``window`` (the comp's output window)."""
    inp = carry._Inputs(layers, window)
    batches: dict = {}
    for name in carry.channel_union(layers):
        if carry.kind_of(name, layers) != DATA_KIND:
            pre = inp.view_prefix(name)
            key = (pre, tuple(id(inp.alpha(k, name)) for k in range(len(layers))))
            batches.setdefault(key, []).append(name)
    values = {}
    for (pre, _), names in batches.items():
        for i in range(0, len(names), 2):
            pair = names[i:i + 2]
            got = C._comp(_proxies(inp, pair, pre), method=method, z_filter=z_filter, with_coverage=False,
                          log=None, warn=None)
            for j, name in enumerate(pair):
                values[name] = np.asarray(got.rgba[..., j], np.float32)
    return values


def _proxies(inp, names, prefix: str) -> list:
    """Layers that comp like the inputs' view under ``prefix`` and hold ``names`` (one or two) in R and
    G: A is the channels' alpha, Z the view's, and B marks the view's non-empty pixels so that the
    proxies are empty exactly where the view is."""
    half = all(layer.rgba.dtype == np.float16 for layer in inp.layers) and all(
        layer.channel_types.get(n) == "half" for layer in inp.layers for n in names if n in layer.extra)
    dtype = np.float16 if half else np.float32
    shape = inp.window.shape
    out = []
    for k, layer in enumerate(inp.layers):
        rgba = np.zeros(shape + (4,), dtype)
        for j, n in enumerate(names):
            c = inp.channel(k, n)
            if c is not None:
                rgba[..., j] = c
        ne = inp.nonempty(k, prefix)
        rgba[~ne] = 0  # a value where the view is empty would make the proxy non-empty there
        rgba[..., 2] = ne
        rgba[..., 3] = inp.alpha(k, names[0])
        z = inp.depth(k, prefix)
        z = np.full(shape, np.inf, np.float32) if z is None else np.where(ne, z, np.float32(np.inf))
        out.append(Layer(rgba=rgba, z=np.ascontiguousarray(z, np.float32), data_window=inp.window,
                         display_window=layer.display_window, name=layer.name))
    return out
