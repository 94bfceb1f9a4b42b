"""Names of the EXR compressions, importable without numpy (the command line's choices use them).

>>> "zips" in DEEP_WRITE_COMPRESSIONS and "zip" not in DEEP_WRITE_COMPRESSIONS
True
"""

#: every compression OpenEXR writes for flat parts
COMPRESSIONS = ("none", "rle", "zips", "zip", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab")

#: deep compressions the chunk decoder reads ("OpenEXR File Layout": deep data is NONE, RLE, ZIPS or ZIP)
DEEP_READ_COMPRESSIONS = ("none", "rle", "zips", "zip")

#: what OpenEXR accepts when writing deep parts (its ``isValidDeepCompression``: not ZIP, whose
#: 16-line chunks the reader still decodes)
DEEP_WRITE_COMPRESSIONS = ("none", "rle", "zips")


def deep_compression_default(env_value: str | None) -> tuple[str, str | None]:
    """What a deep output is compressed with when no ``--compression`` is given: ``(name, note)``.

    ``RGBAZ_COMPRESSION`` (``env_value``) where OpenEXR writes it for deep parts, ``zip`` as ``zips``
    (the same deflate, one scan line per chunk); any other flat compression (lossy or flat-only)
    leaves the deep default, ``zips``, with a note saying so.  A value that is no compression at all
    is a usage error naming the variable, as for every other command.

    >>> deep_compression_default("RLE"), deep_compression_default("zip"), deep_compression_default(None)
    (('rle', None), ('zips', None), ('zips', None))
    >>> deep_compression_default("piz")[0]
    'zips'
    """
    if not env_value:
        return "zips", None
    name = env_value.strip().lower()
    if name in DEEP_WRITE_COMPRESSIONS:
        return name, None
    if name == "zip":
        return "zips", None
    if name in COMPRESSIONS:
        return "zips", (f"RGBAZ_COMPRESSION={env_value} is not a deep compression (OpenEXR writes deep parts "
                        f"{', '.join(DEEP_WRITE_COMPRESSIONS)} only): writing zips")
    from .errors import UsageError
    raise UsageError(f"RGBAZ_COMPRESSION={env_value}: not a compression (choose from {', '.join(COMPRESSIONS)})")


#: how a card turns (rgbaz.ops.cards), where --at puts it, how its texture is encoded, how densely it
#: is sampled; ``centre`` is accepted for ``center``
FACINGS = ("camera", "cylindrical", "view-plane", "fixed")
ANCHORS = ("center", "bottom")
ANCHOR_ALIASES = {"centre": "center"}
COLORSPACES = ("auto", "linear", "srgb")
QUALITIES = ("draft", "normal", "high")

#: shutter weight shapes (``--shutter``)
SHAPES = ("box", "tent", "gaussian")
#: where the open interval sits relative to the frame time (``--shutter-offset``; centre = center)
OFFSETS = ("start", "centre", "center", "end")
#: how a static layer joins the moving ones (``--static-op``)
STATIC_OPS = ("auto", "over", "under", "zmin")
#: which way motion vectors point (``--vector-direction``): to the next frame, or to the previous one
VECTOR_DIRECTIONS = ("forward", "backward")
