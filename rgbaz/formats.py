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
