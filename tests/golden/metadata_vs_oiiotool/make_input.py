"""Write every_attribute.exr: a 4x3 uncompressed RGBA half image whose header holds one
attribute of every EXR attribute type (standard names included, an opaque studio type too).

Self-contained (struct and numpy only), so the input does not depend on the code under test.
"""
import struct

import numpy as np


def record(name, typ, data):
    return name.encode() + b"\0" + typ.encode() + b"\0" + struct.pack("<i", len(data)) + data


def strings(*xs):
    return b"".join(struct.pack("<i", len(x)) + x.encode() for x in xs)


W, H = 4, 3
CHANNELS = ("A", "B", "G", "R")  # EXR stores channels sorted by name
ATTRIBUTES = [
    ("channels", "chlist", b"".join(c.encode() + b"\0" + struct.pack("<iB3xii", 1, 0, 1, 1) for c in CHANNELS) + b"\0"),
    ("compression", "compression", b"\0"),
    ("dataWindow", "box2i", struct.pack("<4i", 0, 0, W - 1, H - 1)),
    ("displayWindow", "box2i", struct.pack("<4i", 0, 0, W - 1, H - 1)),
    ("lineOrder", "lineOrder", b"\0"),
    ("pixelAspectRatio", "float", struct.pack("<f", 2.0)),
    ("screenWindowCenter", "v2f", struct.pack("<2f", 0.25, -0.5)),
    ("screenWindowWidth", "float", struct.pack("<f", 1.5)),
    ("chromaticities", "chromaticities",
     struct.pack("<8f", 0.713, 0.293, 0.165, 0.830, 0.128, 0.044, 0.32168, 0.33767)),
    ("whiteLuminance", "float", struct.pack("<f", 100)),
    ("framesPerSecond", "rational", struct.pack("<iI", 24000, 1001)),
    ("timeCode", "timecode", struct.pack("<II", 0x01020304, 0x0A0B0C0D)),
    ("keyCode", "keycode", struct.pack("<7i", 1, 2, 3, 4, 5, 4, 64)),
    ("owner", "string", b"Studio"),
    ("comments", "string", b"a comment"),
    ("capDate", "string", b"2024:01:02 03:04:05"),
    ("utcOffset", "float", struct.pack("<f", -3600)),
    ("envmap", "envmap", b"\x01"),
    ("multiView", "stringvector", strings("main")),
    ("worldToCamera", "m44f", struct.pack("<16f", *np.eye(4).ravel())),
    ("worldToNDC", "m44f", struct.pack("<16f", *(2 * np.eye(4)).ravel())),
    ("aBox2i", "box2i", struct.pack("<4i", -1, 2, 3, 4)),
    ("aBox2f", "box2f", struct.pack("<4f", -1.5, 2, 3, 4.25)),
    ("aBytes", "bytes", struct.pack("<i", 4) + b"blob" + b"\x00\x01\x02\xff"),
    ("aDouble", "double", struct.pack("<d", 1 / 3)),
    ("aFloat", "float", struct.pack("<f", 0.1)),
    ("aFloatVector", "floatvector", struct.pack("<3f", 1, 2, 3.5)),
    ("aInt", "int", struct.pack("<i", -7)),
    ("aM33f", "m33f", struct.pack("<9f", *range(9))),
    ("aM33d", "m33d", struct.pack("<9d", *[x / 3 for x in range(9)])),
    ("aM44f", "m44f", struct.pack("<16f", *range(16))),
    ("aM44d", "m44d", struct.pack("<16d", *[x / 7 for x in range(16)])),
    ("aStringVector", "stringvector", strings("one", "two", "")),
    ("aV2i", "v2i", struct.pack("<2i", 1, -2)),
    ("aV2f", "v2f", struct.pack("<2f", 1.5, -2)),
    ("aV2d", "v2d", struct.pack("<2d", 1 / 3, -2)),
    ("aV3i", "v3i", struct.pack("<3i", 1, 2, 3)),
    ("aV3f", "v3f", struct.pack("<3f", 1, 2, 3.5)),
    ("aV3d", "v3d", struct.pack("<3d", 1 / 3, 2, 3)),
    ("aOpaque", "myStudioType", b"\x00opaque\xffbytes"),
    ("renderer:version", "string", b"x1"),
    ("aLongAttributeNameThatNeedsTheLongNamesFlag", "string", b"long"),
]


def main():
    head = b"\x76\x2f\x31\x01" + struct.pack("<I", 2 | 0x400) + b"".join(record(*a) for a in ATTRIBUTES) + b"\0"
    px = (np.arange(H * W * 4, dtype=np.float32).reshape(H, W, 4) / (H * W * 4)).astype(np.float16)
    px[..., :3] *= px[..., 3:4]  # premultiplied
    index = {"R": 0, "G": 1, "B": 2, "A": 3}
    lines = []
    for y in range(H):
        data = b"".join(px[y, :, index[c]].tobytes() for c in CHANNELS)
        lines.append(struct.pack("<ii", y, len(data)) + data)
    offsets, at = [], len(head) + 8 * H
    for line in lines:
        offsets.append(at)
        at += len(line)
    with open("every_attribute.exr", "wb") as fh:
        fh.write(head + struct.pack(f"<{H}Q", *offsets) + b"".join(lines))


if __name__ == "__main__":
    main()
