"""Inputs of several views put on the first input's names, so that a channel means one view in all.

In a layer of several views (``multiView``; a single-part multi-view file, or
a multi-part one as :mod:`rgbaz.io.views` reads it) the default view, the
first of ``multiView``, is the beauty (``R``...) and every other view's
channels carry the view's name (``left.R``, ``forward.left.u``).  Two inputs
whose default views differ (one file lists ``right`` first, the other
``left``) would composite the right eye of one with the left eye of the
other: :func:`align_views` renames the channels of every later input to the
first input's default view first (OpenEXR's ``removeViewName`` then
``insertViewName``), moving that view's channels into the beauty and the
input's own default view's out of it.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..core.channels import BEAUTY, ChannelRules, insert_view, remove_view, view_of
from ..core.model import ALPHA_RGB, COLOUR, DEPTH, Layer, empty_pixels


def layer_views(layer) -> tuple[str, ...]:
    """The views of a layer (its ``multiView`` attribute), ``()`` for a layer of one view."""
    views = (getattr(layer, "attributes", None) or {}).get("multiView")
    return tuple(views) if isinstance(views, (tuple, list)) else ()


def align_views(layers) -> list:
    """``layers`` with every later flat input's channels named as the first input's views name them
    (module text); inputs already named so (or of one view) are returned as they are.

    >>> import numpy as np
    >>> left_first = Layer.from_arrays(np.full((1, 1, 4), 0.5, np.float32), z=np.ones((1, 1)))
    >>> left_first.attributes["multiView"] = ("left", "right")
    >>> left_first.extra = {"right.R": np.ones((1, 1), np.float32), "right.A": np.ones((1, 1), np.float32)}
    >>> right_first = Layer.from_arrays(np.zeros((1, 1, 4), np.float32))
    >>> right_first.attributes["multiView"] = ("right", "left")
    >>> got = align_views([right_first, left_first])[1]
    >>> got.rgba[0, 0].tolist(), sorted(got.extra), float(got.extra["left.Z"][0, 0])
    ([1.0, 0.0, 0.0, 1.0], ['left.A', 'left.B', 'left.G', 'left.R', 'left.Z'], 1.0)
    """
    first = layer_views(layers[0]) if layers else ()
    if not first:
        return list(layers)
    return [layers[0]] + [_renamed(layer, first) if isinstance(layer, Layer) else layer for layer in layers[1:]]


def _renamed(layer: Layer, first: tuple) -> Layer:
    own = layer_views(layer)
    if not own or own[0] == first[0]:
        return layer
    views = first + tuple(v for v in own if v not in first)

    def name_in_first(n: str) -> str:
        v = view_of(n, own)
        return insert_view(remove_view(n, v), v, views) if v else n

    chans = {c: layer.rgba[..., k] for k, c in enumerate(COLOUR)}
    chans.update({c: a for c, a in (("Z", layer.z), ("ZBack", layer.zback)) if a is not None})
    if layer.alpha_rgb is not None:
        chans.update({c: layer.alpha_rgb[..., k] for k, c in enumerate(ALPHA_RGB)})
    chans.update(layer.extra)
    renamed = {name_in_first(n): (n, a) for n, a in chans.items()}
    types = {new: layer.channel_types.get(old, "float") for new, (old, _) in renamed.items()}
    colour = [c for c in COLOUR if c in renamed]
    half = all(types[c] == "half" for c in colour) and layer.rgba.dtype == np.float16
    rgba = np.zeros(layer.rgba.shape, np.float16 if half else np.float32)
    for k, c in enumerate(COLOUR):
        if c in renamed:
            rgba[..., k] = renamed[c][1]
    if "A" not in renamed and colour:
        rgba[..., 3] = 1.0  # a view with colour and no alpha is opaque, as the reader makes it
    depth = {c: np.array(renamed[c][1], np.float32) for c in DEPTH if c in renamed}
    if "Z" in depth:
        depth["Z"][empty_pixels(rgba)] = np.inf  # an empty pixel has no depth (as the reader does)
    alpha_rgb = (np.stack([renamed[c][1] for c in ALPHA_RGB], axis=-1).astype(np.float32)
                 if all(c in renamed for c in ALPHA_RGB) else None)
    attributes = {**layer.attributes, "multiView": views}
    rules = ChannelRules()
    extra, kinds = {}, {}
    for new, (old, a) in renamed.items():
        if new in BEAUTY:
            continue
        extra[new] = a if a.dtype == np.uint32 else np.asarray(a, np.float32)
        kinds[new] = layer.kinds.get(old) or rules.kind(new, types[new], attributes)
    return replace(layer, rgba=rgba, z=depth.get("Z"), zback=depth.get("ZBack"), alpha_rgb=alpha_rgb,
                   extra=extra, kinds=kinds, attributes=attributes,
                   channel_types={**{c: types[c] for c in renamed if c in BEAUTY},
                                  **{n: types[n] for n in extra}})
