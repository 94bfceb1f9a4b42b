"""Which channels of a layer stack are colour-like and which are data (docs/channels.md).

rgbaz composites the beauty (``R G B A Z``) and carries every other channel
of its inputs through the operator, by one of two rules:

* **colour-like** channels (light AOVs: ``diffuse.R``, ``specular.*``,
  ``emission.*``, masks) are premultiplied by their alpha and composite
  exactly as RGB does.  Their alpha is the layer's own (``diffuse.A`` for
  ``diffuse.*``), else the alpha of their view (``left.A`` for
  ``forward.left.u``...), else the beauty ``A``;
* **data** channels (normals, positions, UVs, motion vectors, disparity, IDs,
  Cryptomatte, depth of other views, any ``uint`` channel) are never
  blended: a pixel takes the value of the front-most input that contributes
  to it.

The classification goes by name (renderer and Nuke conventions, below), by
OpenEXR channel type (``uint`` is data) and by a ``<layer>Type`` header
attribute where a renderer wrote one; ``--data-channels`` and
``--colour-channels`` (glob patterns) override it, and ``--channels``
chooses which channels are carried at all.

>>> rules = ChannelRules()
>>> [rules.kind(c) for c in ("diffuse.R", "N.x", "forward.left.u", "crypto00.R", "mask", "objectId")]
['colour', 'data', 'data', 'data', 'colour', 'data']
>>> rules.kind("id", "uint"), ChannelRules(colour=("N.*",)).kind("N.x")
('data', 'colour')
>>> rules.kind("left.Z", attributes={"multiView": ("right", "left")}), rules.kind("XYZ.Z")
('data', 'colour')
"""
from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass

from .errors import UsageError

COLOUR_KIND = "colour"
DATA_KIND = "data"

#: the beauty: composited by the operator itself, never an "extra"
BEAUTY = ("R", "G", "B", "A", "Z", "ZBack", "AR", "AG", "AB")

# Layer (or whole-name) words that mean data, case-insensitive: renderers' and Nuke's usual names.
_DATA_LAYERS = re.compile(
    r"^(n|nn|ng|ns|nref|nworld|ncam|normals?|p|pp|pref|pworld|pobj|pcam|position|world(position|normal)?"
    r"|uv|uvs|st|texcoord|motion|motionvectors?|mv|mvec|vel|velocity|forward|backward|disparity\w*"
    r"|depth|z|zback|id|ids|\w+_ids?|object_?id|material_?id|instance_?id|shader_?id"
    r"|crypto\w*|prim_?id|element_?id)$", re.IGNORECASE)
# Attribute values of ``<layer>Type`` that say data / colour
_DATA_TYPES = ("vector", "point", "normal", "uv", "id", "integer", "data", "position")
_COLOUR_TYPES = ("color", "colour", "rgb", "light")


def split_name(name: str) -> tuple[str, str]:
    """``(layer, component)``: ``forward.left.u`` -> ``('forward.left', 'u')``, ``R`` -> ``('', 'R')``."""
    layer, _, comp = name.rpartition(".")
    return layer, comp


def view_of(name: str, views) -> str | None:
    """The view a channel belongs to in a single-part multi-view file (OpenEXR's rule): a one-part name
    (``R``) is the default view's (``views[0]``), else the component before the last when it is a view
    name (``left.R``, ``forward.left.u``), else no view (None: shared by all views).

    >>> [view_of(c, ("right", "left")) for c in ("R", "left.Z", "forward.left.u", "disparityL.x")]
    ['right', 'left', 'left', None]
    """
    if not views:
        return None
    parts = name.split(".")
    if len(parts) == 1:
        return views[0]
    if parts[-2] in views:
        return parts[-2]
    return None


def insert_view(name: str, view: str, views) -> str:
    """The single-part multi-view name of channel ``name`` of view ``view`` (OpenEXR's
    ``insertViewName``): a one-part name of the default view (``views[0]``) stays as it is, any other
    name gets the view as its last but one component.

    >>> [insert_view(c, v, ("right", "left")) for c, v in (("R", "right"), ("R", "left"), ("forward.u", "right"))]
    ['R', 'left.R', 'forward.right.u']
    """
    layer, comp = split_name(name)
    if not layer and views and view == views[0]:
        return name
    return f"{layer}.{view}.{comp}" if layer else f"{view}.{comp}"


def remove_view(name: str, view: str | None) -> str:
    """``name`` without its view component (OpenEXR's ``removeViewName``): the channel's name in a part
    of view ``view`` of a multi-part file.

    >>> remove_view("left.R", "left"), remove_view("forward.right.u", "right"), remove_view("R", "right")
    ('R', 'forward.u', 'R')
    """
    parts = name.split(".")
    if view and len(parts) > 1 and parts[-2] == view:
        del parts[-2]
    return ".".join(parts)


def view_prefix(name: str, view: str | None, views) -> str:
    """The prefix under which view ``view``'s beauty channels sit: '' for the default view, ``left.`` else."""
    if not view or not views or view == views[0]:
        return ""
    return view + "."


def _patterns(text) -> tuple[str, ...]:
    if text is None:
        return ()
    if isinstance(text, str):
        text = text.split(",")
    return tuple(p.strip() for p in text if p and p.strip())


def _matches(name: str, patterns) -> bool:
    return any(fnmatch.fnmatchcase(name, p) for p in patterns)


@dataclass(frozen=True)
class ChannelRules:
    """How to treat the channels beyond the beauty: which are carried (``carry``: glob patterns, None =
    all, ``()`` = none) and the overrides of the classification (``data``/``colour``: glob patterns).

    Made once from the command line (:meth:`parse`) and handed to the readers, which keep the
    carried channels, and to the operators, which classify them.
    """

    carry: tuple | None = None
    data: tuple = ()
    colour: tuple = ()

    @classmethod
    def parse(cls, channels: str | None = None, data: str | None = None, colour: str | None = None):
        """From ``--channels LIST`` (``all``, ``none`` or comma-separated globs), ``--data-channels`` and
        ``--colour-channels`` (comma-separated globs).

        >>> ChannelRules.parse("none").carries("N.x"), ChannelRules.parse("N.*,uv.*").carries("N.x")
        (False, True)
        """
        if channels is None or channels.strip().lower() in ("", "all", "*"):
            carry = None
        elif channels.strip().lower() in ("none", "beauty"):
            carry = ()
        else:
            carry = _patterns(channels)
        return cls(carry, _patterns(data), _patterns(colour))

    def carries(self, name: str) -> bool:
        """True when channel ``name`` (beyond the beauty) is carried to the output."""
        return self.carry is None or _matches(name, self.carry)

    def kind(self, name: str, stored: str = "half", attributes: dict | None = None) -> str:
        """``'colour'`` or ``'data'`` for channel ``name`` of stored type ``stored`` (module text)."""
        in_data, in_colour = _matches(name, self.data), _matches(name, self.colour)
        if in_data and in_colour:
            raise UsageError(f"channel {name} matches both --data-channels and --colour-channels")
        if in_data:
            return DATA_KIND
        if in_colour:
            return COLOUR_KIND
        if stored == "uint":
            return DATA_KIND
        layer, comp = split_name(name)
        declared = _declared_type(layer, attributes)
        if declared is not None:
            return declared
        views = (attributes or {}).get("multiView")
        if comp in ("Z", "ZBack") and isinstance(views, (tuple, list)) and layer in views:
            return DATA_KIND  # another view's depth (left.Z); XYZ.Z is colour, P.Z data by its layer
        words = [w for w in layer.split(".") if w] or [comp]
        return DATA_KIND if any(_DATA_LAYERS.match(w) for w in words) else COLOUR_KIND


def _declared_type(layer: str, attributes: dict | None) -> str | None:
    """The kind a ``<layer>Type`` (or ``<layer>.type``) header attribute declares, if any."""
    if not layer or not attributes:
        return None
    base = layer.split(".")[0]
    for key in (f"{layer}Type", f"{layer}.type", f"{base}Type", f"{base}.type"):
        value = attributes.get(key)
        if isinstance(value, str):
            v = value.lower()
            if any(t in v for t in _COLOUR_TYPES):
                return COLOUR_KIND
            if any(t in v for t in _DATA_TYPES):
                return DATA_KIND
    return None


def alpha_channel(name: str, available, views=()) -> str | None:
    """The channel that is ``name``'s alpha: its layer's own ``A`` (``diffuse.A``), else its view's
    (``left.A`` for ``forward.left.u``), else None (the beauty's A).  ``available``: the channels there are.

    >>> alpha_channel("diffuse.R", {"diffuse.R", "diffuse.A"}), alpha_channel("left.R", {"left.A"})
    ('diffuse.A', 'left.A')
    >>> alpha_channel("forward.left.u", {"left.A"}, ("right", "left")), alpha_channel("spec.R", {"A"})
    ('left.A', None)
    """
    layer, _ = split_name(name)
    while layer:
        own = f"{layer}.A"
        if own in available:
            return own
        layer, _ = split_name(layer)
    view = view_of(name, views)
    if view:
        pre = view_prefix(name, view, views)
        if pre and f"{pre}A" in available:
            return f"{pre}A"
    return None
