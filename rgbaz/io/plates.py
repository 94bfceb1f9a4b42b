"""Plates: flat layers from any image OpenImageIO reads (PNG, TIFF, JPEG, DPX...), wherever an EXR
layer is accepted.

A plate is read linear and premultiplied by its colour-space metadata, as a
card's texture is (:func:`rgbaz.io.texture.read_image`: integer formats are
sRGB unless the header names a linear space, float formats linear unless it
says sRGB; ``input_colorspace`` ``linear``/``srgb`` overrides), with A = 1
where it has no alpha.  A plate has no depth: its Z is +inf everywhere, so
that it counts as infinitely far for ``zmin`` and ``comp`` (behind every
layer with a depth) and ``over`` leaves the front layers' Z.
"""
from __future__ import annotations

import os

import numpy as np

from ..core.errors import InputError, UsageError
from ..core.model import Layer, Window
from .paths import local_path

EXR_MAGIC = b"\x76\x2f\x31\x01"
COLORSPACES = ("auto", "linear", "srgb")


def is_plate(path: str) -> bool:
    """True when ``path`` is a readable, non-empty file that is not an OpenEXR file (standard input and
    missing files are the EXR reader's, which says what is wrong)."""
    if path == "-":
        return False
    real = local_path(path)
    if not os.path.isfile(real):
        return False
    with open(real, "rb") as fh:
        magic = fh.read(4)
    return bool(magic) and magic != EXR_MAGIC


def read_plate(path: str, input_colorspace: str = "auto") -> Layer:
    """The plate ``path`` as a flat :class:`Layer` (module text).  A file OpenImageIO cannot read
    either is the one-line InputError the EXR reader gives, naming both."""
    from .texture import read_image

    if input_colorspace not in COLORSPACES:
        raise UsageError(f"unknown --input-colorspace '{input_colorspace}' (choose auto, linear or srgb)")
    try:
        img = read_image(local_path(path), input_colorspace, what="plate")
    except InputError as e:
        raise InputError(f"not an OpenEXR file (bad magic number), nor an image OpenImageIO reads ({e.message})",
                         path) from None
    spec = img.spec
    rgba = img.rgba
    data = Window(spec.x, spec.y, spec.x + spec.width - 1, spec.y + spec.height - 1)
    disp = Window(spec.full_x, spec.full_y, spec.full_x + max(1, spec.full_width) - 1,
                  spec.full_y + max(1, spec.full_height) - 1)
    return Layer(rgba=np.ascontiguousarray(rgba, np.float32), z=np.full(data.shape, np.inf, np.float32),
                 data_window=data, display_window=disp,
                 channel_types={**{c: "float" for c in "RGBA"}, "Z": "float"}, name=path)
