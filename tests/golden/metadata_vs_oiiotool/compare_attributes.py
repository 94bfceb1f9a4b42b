"""compare_attributes.py INPUT RGBAZ_OUT OIIOTOOL_OUT: exit 1 unless rgbaz's output carries
every attribute of INPUT byte for byte (less the ones that describe the file's layout, which the
writer sets), holds everything oiiotool --over kept unchanged, and adds only Software and
rgbaz:commandLine.  Prints what oiiotool did differently.  Reads headers with its own walker.
"""
import struct
import sys

LAYOUT = {"channels", "compression", "dataWindow", "displayWindow", "lineOrder", "type", "chunkCount",
          "version", "tiles", "maxSamplesPerPixel", "deepImageState"}


def attributes(path):
    buf = open(path, "rb").read()
    assert buf[:4] == b"\x76\x2f\x31\x01", f"{path}: not an EXR file"
    out, pos = {}, 8
    while buf[pos] != 0:
        n = buf.index(b"\0", pos)
        t = buf.index(b"\0", n + 1)
        (size,) = struct.unpack_from("<i", buf, t + 1)
        out[buf[pos:n].decode()] = (buf[n + 1:t].decode(), buf[t + 5:t + 5 + size])
        pos = t + 5 + size
    return out


def main():
    src, ours, theirs = (attributes(p) for p in sys.argv[1:4])
    errors = []
    for name, value in src.items():
        if name not in LAYOUT and ours.get(name) != value:
            errors.append(f"rgbaz did not carry {name} ({value[0]}) exactly")
    for name, value in theirs.items():
        if name in LAYOUT or name == "Software":
            continue
        if value == src.get(name) and ours.get(name) != value:
            errors.append(f"oiiotool kept {name} ({value[0]}), rgbaz did not")
        elif value != src.get(name):
            print(f"oiiotool changed {name}: {src.get(name, ('-',))[0]} -> {value[0]}")
    for name in sorted(set(src) - set(theirs) - LAYOUT):
        print(f"oiiotool dropped {name} ({src[name][0]}); rgbaz kept it")
    extra = set(ours) - set(src) - LAYOUT
    if extra != {"Software", "rgbaz:commandLine"}:
        errors.append(f"rgbaz added {sorted(extra)}, expected Software and rgbaz:commandLine")
    if not ours.get("Software", ("", b""))[1].startswith(b"rgbaz "):
        errors.append("Software is not 'rgbaz VERSION'")
    print("\n".join(errors) or f"rgbaz carried all {len(set(src) - LAYOUT)} attributes")
    sys.exit(1 if errors else 0)


if __name__ == "__main__":
    main()
