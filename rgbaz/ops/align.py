"""Bringing layers onto one pixel grid: the union of their data windows.

Pixels outside a layer's data window are empty (rgba 0, Z = +inf).  When a
layer already covers the target window its arrays are used as they are
(no copy).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..model import Layer, Window, union_window


def target_windows(layers) -> tuple[Window, Window]:
    """The union data window and the display window to write.

    The display window is the first input's; mismatched display windows are
    allowed (the union data window still covers every input) but reported
    by :func:`display_mismatch`.
    """
    data = union_window(l.data_window for l in layers)
    return data, layers[0].display_window


def display_mismatch(layers) -> list[str]:
    first = layers[0].display_window
    return [l.name for l in layers[1:] if l.display_window != first]


def pad_array(a: np.ndarray | None, src: Window, dst: Window, fill) -> np.ndarray | None:
    if a is None:
        return None
    if src == dst:
        return a
    out = np.full(dst.shape + a.shape[2:], fill, dtype=a.dtype)
    inter = src.intersect(dst)
    if not inter.is_empty:
        out[inter.slices_in(dst)] = a[inter.slices_in(src)]
    return out


def pad_layer(layer: Layer, window: Window) -> Layer:
    """``layer`` with arrays covering ``window`` (empty outside its own data window)."""
    if layer.data_window == window:
        return layer
    src = layer.data_window
    return replace(
        layer,
        rgba=pad_array(layer.rgba, src, window, 0),
        z=pad_array(layer.z, src, window, np.inf),
        zback=pad_array(layer.zback, src, window, np.inf),
        alpha_rgb=pad_array(layer.alpha_rgb, src, window, 0),
        extra={k: pad_array(v, src, window, 0) for k, v in layer.extra.items()},
        data_window=window,
    )


def offset_layer(layer: Layer, dx: int, dy: int) -> Layer:
    """Move a layer's data window by (dx, dy) pixels (a sprite offset, seed A.3)."""
    return replace(layer, data_window=layer.data_window.offset(dx, dy))


def require_z(layers, what: str):
    for l in layers:
        if l.z is None:
            raise InputError(f"has no Z channel, which {what} needs", l.name)


def common_colour_dtype(layers):
    """float16 if every input's colour is half, else float32 (keep the inputs' precision)."""
    return np.float16 if all(l.rgba.dtype == np.float16 for l in layers) else np.float32
