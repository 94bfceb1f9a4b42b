"""Multi-part multi-view files: the parts of every view as one layer, and an output cut back into them.

OpenEXR keeps a stereo (multi-view) image in one of two layouts:

* **single-part**: ``multiView`` lists the views, the first is the default;
  the default view's beauty has plain names (``R``), every other channel of
  a view has the view as its last but one name component (``left.R``,
  ``forward.left.u``, ``forward.right.u``);
* **multi-part**: each part has a ``view`` attribute and its channels are
  named without it (``R`` in part ``rgba_left``); a part without ``view``
  holds channels every view shares (``disparityL.x``).  Parts need not share
  a data window.

The operators composite the single-part layout, each view with its own alpha
and Z (:mod:`rgbaz.ops.carry`).  The reader turns a multi-part multi-view file
into it (:func:`part_names`: OpenEXR's ``insertViewName``; the default view is
the first part's view, as OpenEXR's multi-part convention has it), on the
union of the parts' data windows, and keeps the file's layout in the layer
attribute :data:`~rgbaz.io.metadata.PARTS` (never written as an attribute).
An output whose layer carries a layout is written as a multi-part file again
(:func:`split_views`: ``removeViewName``), a part per part of the layout.

>>> layout = (PartLayout("rgba_right", "right", ("R", "G", "B", "A")),
...           PartLayout("rgba_left", "left", ("left.R", "left.A")))
>>> chans = dict.fromkeys(["R", "A", "left.A", "left.Z", "mask", "disparityL.x"])
>>> [(n, v, sorted(c)) for n, v, c, _ in split_views(chans, layout, ("right", "left"))]
[('rgba_right', 'right', ['A', 'R', 'mask']), ('rgba_left', 'left', ['A', 'Z']), ('disparityL', None, ['disparityL.x'])]
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ..core.channels import insert_view, remove_view, split_name, view_of


@dataclass(frozen=True)
class PartLayout:
    """One part of a multi-part multi-view file: its name, its view (None: shared by every view), its
    channels under their single-part names (:func:`part_names`) and its header attributes as a layer
    carries them (:func:`rgbaz.io.metadata.layer_attributes`)."""

    name: str
    view: str | None
    channels: tuple
    attributes: dict = field(default_factory=dict, compare=False)


def part_view(spec) -> str | None:
    """The `view` attribute of an OpenImageIO ImageSpec, or None."""
    v = spec.getattribute("view")
    return v if isinstance(v, str) and v else None


def file_views(specs) -> tuple[str, ...]:
    """The views of a multi-part file whose parts say their ``view`` (the first part's view first: the
    default), or ``()`` when it is not one the reader combines: a single part, a deep part, no
    ``view`` attribute (parts that are AOV layers, read one at a time), or two channels that would get
    one name."""
    if len(specs) < 2 or any(s.deep for s in specs):
        return ()
    views: list[str] = []
    for s in specs:
        v = part_view(s)
        if v and v not in views:
            views.append(v)
    if not views:
        return ()
    names = [n for s in specs for n in part_names(s, views)]
    return tuple(views) if len(set(names)) == len(names) else ()


def part_names(spec, views) -> list[str]:
    """The single-part multi-view names of the channels of part ``spec`` (module text)."""
    v = part_view(spec)
    if v is None:
        return list(spec.channelnames)
    return [insert_view(n, v, views) for n in spec.channelnames]


def split_views(channels: dict, layout, views) -> list[tuple]:
    """``channels`` (single-part names -> arrays) cut into the parts of ``layout``:
    ``(part name, view, {name in the part: array}, PartLayout or None)`` in the layout's order,
    parts left without a channel dropped.

    A channel no part of the layout held (another input's) joins a part of its view that holds its
    layer, else a new part named after its layer and view (``diffuse_left``; ``rgba`` for the
    beauty's layer; None for a new part of shared channels)."""
    parts = [[p.name, p.view, {}, p] for p in layout]
    home = {n: k for k, p in enumerate(layout) for n in p.channels}
    taken = {p.name for p in layout}

    def layer_of(name, view):
        return split_name(remove_view(name, view))[0]

    for n, arr in channels.items():
        k = home.get(n)
        if k is None:
            view = view_of(n, views)
            layer = layer_of(n, view)
            k = next((i for i, p in enumerate(parts) if p[1] == view
                      and any(layer_of(c, view) == layer for c in (*(p[3].channels if p[3] else ()), *p[2]))),
                     None)
            if k is None:
                base = (layer or "rgba").replace(".", "_") + (f"_{view}" if view else "")
                name, i = base, 1
                while name in taken:
                    i += 1
                    name = f"{base}{i}"
                taken.add(name)
                parts.append([name, view, {}, None])
                k = len(parts) - 1
        parts[k][2][remove_view(n, parts[k][1])] = arr
    return [tuple(p) for p in parts if p[2]]
