"""The reference layer of a card: its camera, windows and attributes, from the header alone.

A card layer (:mod:`rgbaz.ops.cards`) is rendered with the camera of a
reference layer (``--like``): its ``worldToCamera`` / ``worldToNDC``
(:class:`rgbaz.core.camera.Camera`), its display and data windows, and the
header attributes the card layer carries.  No pixels are decoded.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.camera import Camera
from ..core.model import Window


@dataclass
class Reference:
    """What a card layer takes from its reference layer: the camera, the windows and the camera attributes."""

    camera: Camera
    display_window: Window
    data_window: Window
    attributes: dict
    name: str = ""

    @property
    def region(self) -> Window:
        """Where cards are rendered: the display window and the reference's data window (overscan)."""
        return self.display_window.union(self.data_window)


@dataclass
class _HeaderOnly:
    attributes: dict
    display_window: Window
    name: str


def read_reference(spec: str, *, fov: float | None = None, matrix=None) -> Reference:
    """The camera and windows of ``FILE[:NAME]`` from its header alone (no pixels are decoded).

    A missing ``worldToCamera`` or ``worldToNDC`` is an :class:`InputError`
    naming the attribute (and the flags that can stand in for it).
    """
    from .exr import choose_part, open_input, read_attributes, spec_windows, split_spec

    path, name = split_spec(spec)
    inp = open_input(path)
    try:
        choice = choose_part(inp, path, name)
        data_w, disp_w = spec_windows(choice.spec)
    finally:
        inp.close()
    attrs = read_attributes(spec)
    cam = Camera.of_layer(_HeaderOnly(attrs, disp_w, path), fov=fov, matrix=matrix)
    # the card layers carry the reference's attributes (frame rate, chromaticities...), with the camera used
    keep = dict(attrs)
    for k, m in (("worldToCamera", cam.world_to_camera), ("worldToNDC", cam.world_to_ndc)):
        same = k in attrs and np.shape(attrs[k]) == np.shape(m) and np.array_equal(np.asarray(attrs[k], float), m)
        if not same:  # the file's own (type and bytes) when the camera is the file's
            keep[k] = m
    ref = Reference(cam, disp_w, data_w, keep, path)
    from ..core.limits import check_window

    # the card layer covers the display window and the reference's overscan: refused before any render
    check_window(ref.region, path, what="the reference's display and data windows (what the cards cover)",
                 bytes_per_pixel=20)
    return ref
