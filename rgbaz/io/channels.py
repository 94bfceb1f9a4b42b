"""Which file channel feeds which canonical channel: the one plan of the flat and the deep reader.

rgbaz keeps a layer's channels under canonical names: ``R G B A`` (the
colour columns), ``AR AG AB`` (per-channel alpha), ``Z ZBack``, and any
other channel asked for by name (an *extra*, found with or without the
layer prefix).  The canonical channels are looked up under the layer prefix
(``left.`` finds ``left.R`` ...).  Two rules fill in what a part leaves out:

* **Y means grey**: a part with luminance ``Y`` and none of R, G, B has
  grey colour, R = G = B = Y (A still comes from A);
* **no A means opaque**: a part with colour (R, G, B or Y) but no A has
  A = 1 everywhere.

Colour channels that are still missing are 0.  In a deep part Z and ZBack
may also come from the base layer (``Z`` for the prefix ``left.``): deep
files keep one depth for all their layers.

>>> plan = plan_channels(["A", "Y", "Z"], ["half", "half", "float"])
>>> plan.sources, plan.grey, plan.opaque
({'A': 0, 'Y': 1, 'Z': 2}, True, False)
>>> plan.colour_columns
((0, 'Y'), (1, 'Y'), (2, 'Y'), (3, 'A'))
>>> plan.channel_types
{'A': 'half', 'Z': 'float', 'R': 'half', 'G': 'half', 'B': 'half'}
"""
from __future__ import annotations

from dataclasses import dataclass

from ..core.channels import BEAUTY
from ..core.errors import InputError
from ..core.model import ALPHA_RGB, COLOUR, DEPTH

GREY = "Y"


@dataclass(frozen=True)
class ChannelPlan:
    """The channels to decode and how they become a layer's.

    ``sources`` maps canonical (and extra) names to the index of the file
    channel that feeds them; ``stored`` gives those channels' types
    (``half``, ``float``, ``uint``).  ``grey``: Y feeds R, G and B;
    ``opaque``: there is no A, so A is 1.
    """

    sources: dict
    stored: dict
    grey: bool = False
    opaque: bool = False
    colour: bool = True

    @property
    def colour_columns(self) -> tuple[tuple[int, str], ...]:
        """``(rgba column, source name)`` of every colour column read from the file, in fill order."""
        cols = [(k, GREY) for k in range(3)] if self.grey else []
        return tuple(cols + [(k, c) for k, c in enumerate(COLOUR) if c in self.sources])

    @property
    def colour_complete(self) -> bool:
        """True when :func:`fill_colour` writes every rgba column (the array needs no zero fill)."""
        return len({k for k, _ in self.colour_columns} | ({3} if self.opaque else set())) == 4

    @property
    def colour_types(self) -> list[str]:
        """Stored types of the colour channels read (R, G, B, A, Y): what sets the colour precision."""
        return [self.stored[c] for c in COLOUR + (GREY,) if c in self.stored]

    @property
    def channel_types(self) -> dict:
        """Canonical name -> type as a layer reports it: R, G, B take Y's type when grey; a missing
        A takes R's (half when there is no colour)."""
        types = {c: t for c, t in self.stored.items() if c != GREY}
        if self.grey:
            types.update({c: self.stored[GREY] for c in "RGB"})
        if self.colour and "A" not in self.sources:
            types.setdefault("A", types.get("R", "half"))
        return types


def plan_channels(names, types, prefix: str = "", *, colour: bool = True, alpha_rgb: bool = False,
                  depth_from_base: bool = False, extra: tuple = (), path: str = "") -> ChannelPlan:
    """Plan the reading of a part with channel ``names`` (and their ``types``) under ``prefix``.

    ``colour=False`` reads only depth and the extras; ``alpha_rgb`` also
    reads AR, AG, AB; ``depth_from_base`` lets Z and ZBack come from the
    base layer when the prefix has none (deep parts).  A missing extra
    channel is an :class:`InputError`.

    >>> plan_channels(["left.R", "left.G", "left.B", "Z"], ["half"] * 3 + ["float"], "left.",
    ...               depth_from_base=True).sources
    {'R': 0, 'G': 1, 'B': 2, 'Z': 3}
    """
    lookup = {n: i for i, n in enumerate(names)}
    sources: dict[str, int] = {}

    def take(name: str, base: bool = False) -> None:
        i = lookup.get(prefix + name)
        if i is None and base and prefix:
            i = lookup.get(name)
        if i is not None:
            sources[name] = i

    if colour:
        for c in COLOUR + (ALPHA_RGB if alpha_rgb else ()):
            take(c)
        if not any(c in sources for c in "RGB"):
            take(GREY)
    if colour and not any(c in sources for c in COLOUR + (GREY,)):
        _refuse_colour_elsewhere(names, prefix, path)
    grey = GREY in sources  # before the extras: Y asked for by name is not grey colour
    for c in DEPTH:
        take(c, base=depth_from_base)
    for e in extra:
        i = lookup.get(e, lookup.get(prefix + e))
        if i is None:
            raise InputError(f"has no channel '{e}' (have: {', '.join(names)})", path)
        sources[e] = i
    opaque = colour and "A" not in sources and (grey or any(c in sources for c in "RGB"))
    return ChannelPlan(sources, {c: types[i] for c, i in sources.items()}, grey, opaque, colour)


def _refuse_colour_elsewhere(names, prefix: str, path: str) -> None:
    """A part whose colour is all under other layer names (``rgba.R`` ...) is not an empty layer:
    say which layers there are instead of reading nothing."""
    bases = set(COLOUR + (GREY,))
    layers = sorted({n.rsplit(".", 1)[0] for n in names
                     if "." in n and n.rsplit(".", 1)[1] in bases and not (prefix and n.startswith(prefix))})
    if layers:
        where = f"under '{prefix[:-1]}'" if prefix else "at the top level"
        raise InputError(f"no R, G, B, A or Y channel {where}; layers in this file: {', '.join(layers)} "
                         f"(use {path or 'FILE'}:{layers[0]})", path)


def fill_colour(rgba, raw: dict, plan: ChannelPlan) -> None:
    """Write the planned colour columns of ``rgba`` (last axis R G B A) from ``raw`` (name -> array).

    Works for flat ``(H, W, 4)`` and deep ``(N, 4)`` colour alike; columns
    the plan does not feed are left as they are (0 in a zeroed array).
    """
    for k, name in plan.colour_columns:
        a = raw.get(name)
        if a is not None:
            rgba[..., k] = a
    if plan.opaque:
        rgba[..., 3] = 1.0


def carried_channels(names, prefix: str, rules) -> dict:
    """The channels beyond the beauty that ``rules`` carry: file name -> the layer's name for it
    (without ``prefix``; none when ``rules`` is None)."""
    if rules is None:
        return {}
    out = {}
    for n in names:
        if prefix and not n.startswith(prefix):
            continue
        short = n[len(prefix):]
        if short not in BEAUTY and short != "Y" and rules.carries(short):
            out[n] = short
    return out
