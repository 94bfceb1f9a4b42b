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

#: how a card turns (rgbaz.ops.cards), where --at puts it, how its texture is encoded, how densely it
#: is sampled; ``centre`` is accepted for ``center``
FACINGS = ("camera", "cylindrical", "view-plane", "fixed")
ANCHORS = ("center", "bottom")
ANCHOR_ALIASES = {"centre": "center"}
COLORSPACES = ("auto", "linear", "srgb")
QUALITIES = ("draft", "normal", "high")
