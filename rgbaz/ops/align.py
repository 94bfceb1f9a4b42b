"""Bringing layers onto one pixel grid: the union of their data windows.

Pixels outside a layer's data window are empty (rgba 0, Z = +inf).  When a
layer already covers the target window its arrays are used as they are
(no copy).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..core.errors import InputError, UsageError
from ..core.model import Layer, Window, pad_array


def display_mismatch(layers) -> list[str]:
    """Names of the layers whose display window differs from the first layer's."""
    first = layers[0].display_window
    return [layer.name for layer in layers[1:] if layer.display_window != first]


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
    """Move a layer's data window by (dx, dy) pixels (a sprite offset).

    The moved window must stay inside the coordinates an EXR file can hold (+-2^30).
    """
    from ..io.exrheader import MAX_COORD

    moved = layer.data_window.offset(dx, dy)
    if max(abs(moved.x0), abs(moved.y0), abs(moved.x1), abs(moved.y1)) > MAX_COORD:
        w = moved
        raise UsageError(f"--offset {dx},{dy} moves the data window to ({w.x0},{w.y0})-({w.x1},{w.y1}), "
                         f"beyond the +-{MAX_COORD} coordinates an EXR file can hold", layer.name)
    return replace(layer, data_window=moved)


def require_z(layers, what: str):
    for layer in layers:
        if layer.z is None:
            raise InputError(f"has no Z channel, which {what} needs", layer.name)
