#!/usr/bin/env python3
"""rgbaz's own EXR encoder (rgbaz/io/exrencode.py) against the OpenEXR bindings' write, side by side.

    python benchmarks/exr_write.py [--repeat 7] [--8k] [--out DIR] [--sections write,sizes,channels,engines,...]

Sections (each in one process, the two writers alternating round by round; medians and their ratio;
the load average of the machine with every figure: the numbers are only as quiet as the machine):

* ``write``: the 2K (1920x1080) half RGBA + float Z layer of ``benchmarks/run.py`` in each compression
  rgbaz encodes: rgbaz's encoder written as ``write_layer`` writes (the checked atomic write: fsync,
  header and chunk-table check; NONE and RLE too, which ``write_layer`` leaves to the bindings)
  against the same checked write through the bindings (what ``write_layer`` did before) and the
  bindings' bare ``OpenEXR.File.write``; file sizes against oiiotool's for the same compression;
* ``sizes``: ZIP from 512x512 to 4K (``--8k``: and 8K);
* ``channels``: ZIP at 960x540 with 5 to 40 channels (RGBA half, Z and extra channels float);
* ``libraries``: the deflate libraries (libdeflate, ISA-L, zlib-ng, zlib; those installed) on the 2K
  layer's 68 ZIP chunks after the byte split and predictor, per level: CPU seconds on one thread,
  wall seconds on the pool, size against OpenEXR's;
* ``engines``: the 2K ZIP write with each deflate library and level patched into rgbaz's encoder
  (libdeflate 1-4, and ISA-L 0-2, zlib-ng 1-4 and zlib 1-4 when installed: rgbaz ships only libdeflate;
  ``pip install isal zlib-ng`` into a venv for the measurement) against the bindings' write with
  threads on, all in one process taking turns, and each file's size against oiiotool's ZIP file;
* ``fsync``: what the checked write costs on top of laying the file out (fsync, the structure check);
* ``read``: inflating the ZIP chunks with libdeflate on the encoder's pool, predictor undone and
  channels scattered with numpy, against the bindings' reader with threads.

Writes ``OUT/exr_write.md`` and ``OUT/exr_write.json`` when ``--out`` is given.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import harness as H  # noqa: E402
from run import crossing_layers  # noqa: E402

from rgbaz.io import exr as X  # noqa: E402
from rgbaz.io import exrencode as E  # noqa: E402
from rgbaz.io.atomic import atomic_write  # noqa: E402
from rgbaz.io.metadata import REQUIRED_VIEWING, needs_long_names, output_records, pack_records  # noqa: E402
from rgbaz.io.validate import check_written  # noqa: E402
from rgbaz.core.model import Layer  # noqa: E402
from rgbaz.core.threads import configure_threads, configured_threads  # noqa: E402


def say(msg: str) -> None:
    print(f"exr_write: {msg}", file=sys.stderr, flush=True)


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def bindings_checked_write(layer: Layer, path: str, compression: str) -> None:
    """The flat write through the OpenEXR bindings, as ``write_layer`` did before rgbaz had its own
    encoder (and still does for PIZ, DWA, B44...): placeholder header, fill, fsync, check, rename."""
    records = output_records(layer.attributes, skip=REQUIRED_VIEWING)
    packed = pack_records(records)
    hdr = X._bindings_header(layer, compression, layer.attributes, packed)
    chans = X.layer_channels(layer)
    atomic_write(path, lambda tmp: X._write_single(tmp, hdr, chans, packed, needs_long_names(records), path),
                 check=check_written)


def own_write(layer: Layer, path: str, compression: str) -> None:
    """rgbaz's encoder whatever the compression (``write_layer`` gives NONE and RLE to the bindings,
    by this benchmark's measurement), as ``write_layer`` writes: fsync, check, rename."""
    from rgbaz.io.exrwrite import write_file

    part = X._own_part(layer, compression, None, None, None, None, output_records(layer.attributes))
    atomic_write(path, lambda tmp: write_file(tmp, [part]), check=check_written)


def bindings_bare_write(layer: Layer, path: str, compression: str) -> None:
    import OpenEXR

    hdr = {"compression": X._compression(compression), "type": OpenEXR.scanlineimage}
    OpenEXR.File(hdr, X.layer_channels(layer)).write(path)


def alternate(fns: dict, repeat: int) -> dict:
    """label -> wall seconds of each run; one warm-up round, then ``repeat`` rounds of every function."""
    out = {k: [] for k in fns}
    for rnd in range(repeat + 1):
        for label, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            if rnd:
                out[label].append(time.perf_counter() - t0)
    return out


def med(v) -> float:
    return float(statistics.median(v))


def paired(t: dict, a: str = "rgbaz", b: str = "bindings") -> float:
    """The median of the per-round ratios a / b (each round's load falls on both writers)."""
    return med([x / y for x, y in zip(t[a], t[b], strict=True)])


def wide_layer(w: int, h: int, channels: int, seed: int = 3) -> Layer:
    """RGBA half + Z float + ``channels - 5`` float extras of smooth content with some noise."""
    base = crossing_layers(w, h)[0]
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    extra = {}
    for k in range(channels - 5):
        a = np.sin(xx * (0.01 + 0.003 * k)) * np.cos(yy * 0.007) + rng.normal(0, 0.01, (h, w))
        extra[f"aov.{k:02d}"] = a.astype(np.float32)
    return Layer(rgba=base.rgba, z=base.z, data_window=base.data_window, display_window=base.display_window,
                 extra=extra, channel_types=base.channel_types)


# --------------------------------------------------------------------------- sections

def section_write(tmp: Path, repeat: int, oiiotool) -> list[dict]:
    layer = crossing_layers(1920, 1080)[0]
    src = tmp / "src.exr"
    X.write_layer(layer, str(src), compression="none")
    rows = []
    for comp in E.ENCODED:
        say(f"write 2K {comp} (load {load()})")
        ours, mine, bare = tmp / f"ours-{comp}.exr", tmp / f"bindings-{comp}.exr", tmp / f"bare-{comp}.exr"
        t = alternate({"rgbaz": lambda o=ours, c=comp: own_write(layer, str(o), c),
                       "bindings (checked)": lambda m=mine, c=comp: bindings_checked_write(layer, str(m), c),
                       "bindings (bare File.write)": lambda b=bare, c=comp: bindings_bare_write(layer, str(b), c)},
                      repeat)
        oiio_size = None
        if oiiotool:
            theirs = tmp / f"oiiotool-{comp}.exr"
            subprocess.run([oiiotool, str(src), "--compression", comp, "-o", str(theirs)], check=True,
                           capture_output=True)
            oiio_size = theirs.stat().st_size
        rows.append(dict(compression=comp, rgbaz_s=med(t["rgbaz"]), bindings_s=med(t["bindings (checked)"]),
                         bare_s=med(t["bindings (bare File.write)"]),
                         ratio=med(t["rgbaz"]) / med(t["bindings (checked)"]),
                         ratio_bare=med(t["rgbaz"]) / med(t["bindings (bare File.write)"]),
                         rgbaz_bytes=ours.stat().st_size, bindings_bytes=mine.stat().st_size,
                         oiiotool_bytes=oiio_size, load=load(), seconds=t))
    return rows


def section_sizes(tmp: Path, repeat: int, big: bool) -> list[dict]:
    sizes = [(512, 512), (1024, 1024), (1920, 1080), (3840, 2160)] + ([(7680, 4320)] if big else [])
    rows = []
    for w, h in sizes:
        say(f"sizes {w}x{h} (load {load()})")
        layer = crossing_layers(w, h)[0]
        reps = repeat if w * h <= 4096 * 2160 else max(3, repeat // 2)
        t = alternate({"rgbaz": lambda lay=layer: X.write_layer(lay, str(tmp / "s-ours.exr"), compression="zip"),
                       "bindings": lambda lay=layer: bindings_checked_write(lay, str(tmp / "s-b.exr"), "zip")}, reps)
        rows.append(dict(size=f"{w}x{h}", pixels=w * h, rgbaz_s=med(t["rgbaz"]), bindings_s=med(t["bindings"]),
                         ratio=med(t["rgbaz"]) / med(t["bindings"]),
                         rgbaz_mpix_s=w * h / 1e6 / med(t["rgbaz"]), bindings_mpix_s=w * h / 1e6 / med(t["bindings"]),
                         paired=paired(t), rounds=reps, load=load(), seconds=t))
    return rows


def section_channels(tmp: Path, repeat: int) -> list[dict]:
    rows = []
    for n in (5, 10, 20, 40):
        say(f"channels {n} (load {load()})")
        layer = wide_layer(960, 540, n)
        t = alternate({"rgbaz": lambda lay=layer: X.write_layer(lay, str(tmp / "c-ours.exr"), compression="zip"),
                       "bindings": lambda lay=layer: bindings_checked_write(lay, str(tmp / "c-b.exr"), "zip")},
                      repeat)
        rows.append(dict(channels=n, rgbaz_s=med(t["rgbaz"]), bindings_s=med(t["bindings"]),
                         ratio=med(t["rgbaz"]) / med(t["bindings"]),
                         rgbaz_bytes=(tmp / "c-ours.exr").stat().st_size,
                         bindings_bytes=(tmp / "c-b.exr").stat().st_size,
                         paired=paired(t), rounds=repeat, load=load(), seconds=t))
    return rows


def zip_chunks(layer: Layer) -> list[bytes]:
    ch = X.layer_channels(layer)
    names = sorted(ch, key=str.encode)
    h = layer.data_window.height
    rows = np.concatenate([ch[n].view(np.uint8).reshape(h, -1) for n in names], axis=1)
    return [E.predict(rows[y:y + 16].ravel()).tobytes() for y in range(0, h, 16)]


def libraries() -> dict:
    import zlib

    libs = {"zlib": (zlib.compress, range(1, 10))}
    try:
        import deflate

        libs["libdeflate"] = (deflate.zlib_compress, range(1, 13))
    except ImportError:
        pass
    try:
        from isal import isal_zlib

        libs["isal"] = (isal_zlib.compress, range(0, 4))
    except ImportError:
        pass
    try:
        from zlib_ng import zlib_ng

        libs["zlib-ng"] = (zlib_ng.compress, range(1, 10))
    except ImportError:
        pass
    return libs


def section_libraries(repeat: int) -> list[dict]:
    layers = crossing_layers(1920, 1080)
    chunk_sets = [zip_chunks(layer) for layer in layers]
    # OpenEXR's own size for the same chunks: libdeflate's level 4 is what the library uses (3.2+)
    import deflate

    ref = [sum(len(deflate.zlib_compress(c, 4)) for c in cs) for cs in chunk_sets]
    rows = []
    pool = E.pool()
    for name, (fn, levels) in libraries().items():
        for lvl in levels:
            if name == "libdeflate" and lvl > 9:
                continue  # 10-12: 10-40x the time of 9 for 1-2 % smaller files
            say(f"libraries {name} {lvl} (load {load()})")
            row = dict(library=name, level=lvl, load=load())
            for k, cs in enumerate(chunk_sets):
                cpu, wall = [], []
                for _ in range(repeat):
                    t0 = time.thread_time()
                    out = [fn(c, lvl) for c in cs]
                    cpu.append(time.thread_time() - t0)
                    t0 = time.perf_counter()
                    list(pool.map(lambda c, f=fn, v=lvl: f(c, v), cs))
                    wall.append(time.perf_counter() - t0)
                size = sum(map(len, out))
                row[f"cpu_s_{k}"], row[f"pool_s_{k}"] = med(cpu), med(wall)
                row[f"bytes_{k}"], row[f"vs_openexr_{k}"] = size, size / ref[k] - 1
            rows.append(row)
    return rows


#: (library, levels) of the engines section; the first is rgbaz's own (libdeflate)
ENGINE_LEVELS = (("libdeflate", (1, 2, 3, 4)), ("isal", (0, 1, 2)), ("zlib-ng", (1, 2, 3, 4)), ("zlib", (1, 3, 4)))


def section_engines(tmp: Path, repeat: int, oiiotool) -> list[dict]:
    """The 2K ZIP write (checked, atomic, as ``write_layer``) with each deflate library in rgbaz's
    encoder, against the bindings' checked and bare writes with threads on: every writer takes its
    turn in every round, so the load of the moment falls on all of them."""
    libs = libraries()
    layer = crossing_layers(1920, 1080)[0]
    oiio_size = None
    if oiiotool:
        src = tmp / "e-src.exr"
        X.write_layer(layer, str(src), compression="none")
        subprocess.run([oiiotool, str(src), "--compression", "zip", "-o", str(tmp / "e-oiio.exr")], check=True,
                       capture_output=True)
        oiio_size = (tmp / "e-oiio.exr").stat().st_size
    saved = E.deflate_library()

    def engine(fn, top, lvl, path):
        def write():
            E._deflate = ("patched", fn, top)
            E.set_compression_level(None if fn is saved[1] and lvl == E.DEFAULT_LEVEL else lvl)
            try:
                own_write(layer, path, "zip")
            finally:
                E._deflate = saved
                E.set_compression_level(None)
        return write

    fns, files = {}, {}
    for name, levels in ENGINE_LEVELS:
        if name not in libs:
            continue
        fn, valid = libs[name]
        for lvl in levels:
            if lvl in valid:
                label = f"rgbaz, {name} {lvl}" + (" (default)" if name == "libdeflate" and lvl == E.DEFAULT_LEVEL
                                                  else "")
                files[label] = tmp / f"e-{name}-{lvl}.exr"
                fns[label] = engine(fn, max(valid), lvl, str(files[label]))
    files["bindings (checked)"] = tmp / "e-bindings.exr"
    fns["bindings (checked)"] = lambda: bindings_checked_write(layer, str(files["bindings (checked)"]), "zip")
    files["bindings (bare File.write)"] = tmp / "e-bare.exr"
    fns["bindings (bare File.write)"] = lambda: bindings_bare_write(layer, str(files["bindings (bare File.write)"]),
                                                                    "zip")
    say(f"engines: {len(fns)} writers, {repeat} rounds (load {load()})")
    loads = [load()]
    t = alternate(fns, repeat)
    loads.append(load())
    base, bare = med(t["bindings (checked)"]), med(t["bindings (bare File.write)"])
    rows = []
    for label, secs in t.items():
        size = files[label].stat().st_size
        rows.append(dict(writer=label, s=med(secs), min_s=min(secs), max_s=max(secs), ratio=med(secs) / base,
                         ratio_bare=med(secs) / bare, bytes=size,
                         vs_oiiotool=(size / oiio_size - 1) if oiio_size else None, load=" / ".join(loads),
                         seconds=secs))
    return rows


def section_fsync(tmp: Path, repeat: int) -> dict:
    from rgbaz.io.exrwrite import write_file

    layer = crossing_layers(1920, 1080)[0]
    say(f"fsync (load {load()})")
    part = X._own_part(layer, "zip", None, None, None, None, output_records(layer.attributes))
    path = tmp / "fs.exr"

    def synced():
        write_file(str(path), [part])
        fd = os.open(path, os.O_RDONLY)
        os.fsync(fd)
        os.close(fd)

    t = alternate({"encode": lambda: X._own_part(layer, "zip", None, None, None, None,
                                                 output_records(layer.attributes)),
                   "lay out": lambda: write_file(str(path), [part]),
                   "lay out + fsync": synced,
                   "check": lambda: check_written(str(path), str(path)),
                   "write_layer": lambda: X.write_layer(layer, str(tmp / "wl.exr"), compression="zip")}, repeat)
    return dict({k: med(v) for k, v in t.items()}, load=load())


def own_read(path: str) -> dict:
    """A prototype reader of the ZIP scan-line files rgbaz writes: libdeflate on the encoder's pool."""
    import deflate

    from rgbaz.io import exrheader as eh

    buf = Path(path).read_bytes()
    p = eh.parse(buf, path).parts[0]
    h, w = p.data_window.shape
    sizes = [c.size for c in p.channels]
    row = w * sum(sizes)
    out = np.empty((h, row), np.uint8)

    def one(k_off):
        k, off = k_off
        y, n = struct.unpack_from("<ii", buf, off)
        y -= p.data_window.y0
        lines = min(16, h - y)
        raw = lines * row
        data = memoryview(buf)[off + 8:off + 8 + n]
        if n == raw:
            t = np.frombuffer(data, np.uint8)
            out[y:y + lines] = t.reshape(lines, row)
            return
        t = np.frombuffer(deflate.zlib_decompress(data, raw), np.uint8).copy()
        t[1:] += np.uint8(128)
        np.cumsum(t, dtype=np.uint8, out=t)
        half = (raw + 1) // 2
        dst = out[y:y + lines].reshape(-1)
        dst[0::2] = t[:half]
        dst[1::2] = t[half:]

    list(E.pool().map(one, enumerate(p.chunk_offsets.tolist())))
    chans, off = {}, 0
    for c, s in zip(p.channels, sizes, strict=True):
        chans[c.name] = np.ascontiguousarray(out[:, off:off + w * s]).view(eh.PIXEL_DTYPE[c.type]).reshape(h, w)
        off += w * s
    return chans


def section_read(tmp: Path, repeat: int) -> dict:
    import OpenEXR

    layer = crossing_layers(1920, 1080)[0]
    path = str(tmp / "r.exr")
    X.write_layer(layer, path, compression="zip")
    ref = {n: c.pixels for n, c in OpenEXR.File(path, separate_channels=True).channels().items()}
    mine = own_read(path)
    assert all(mine[n].tobytes() == ref[n].tobytes() for n in ref), "prototype reader differs"
    say(f"read (load {load()})")
    t = alternate({"own (libdeflate on the pool)": lambda: own_read(path),
                   "bindings (threads on)": lambda: OpenEXR.File(path, separate_channels=True).channels(),
                   "rgbaz read_layer": lambda: X.read_layer(path)}, repeat)
    return dict({k: med(v) for k, v in t.items()}, load=load(), threads=configured_threads())


# --------------------------------------------------------------------------- report

def table(rows: list[dict], cols: list[tuple[str, str, str]]) -> str:
    lines = ["| " + " | ".join(c[1] for c in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for key, _, fmt in cols:
            v = r.get(key)
            cells.append("-" if v is None else format(v, fmt) if fmt else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def report(res: dict) -> str:
    out = [f"# rgbaz's EXR encoder against the OpenEXR bindings ({res['threads']} threads, "
           f"{res['deflate']}, default level {E.DEFAULT_LEVEL})", ""]
    if "write" in res:
        out += ["## 2K half RGBA + float Z, each compression (checked atomic writes; medians)", "",
                table(res["write"], [("compression", "compression", ""), ("rgbaz_s", "rgbaz s", ".3f"),
                                     ("bindings_s", "bindings checked s", ".3f"), ("ratio", "ratio", ".2f"),
                                     ("bare_s", "bindings bare s", ".3f"), ("ratio_bare", "ratio to bare", ".2f"),
                                     ("rgbaz_bytes", "rgbaz bytes", ",d"), ("bindings_bytes", "bindings bytes", ",d"),
                                     ("oiiotool_bytes", "oiiotool bytes", ",d"), ("load", "load", "")]), ""]
    if "sizes" in res:
        out += ["## ZIP by image size", "",
                table(res["sizes"], [("size", "size", ""), ("rgbaz_s", "rgbaz s", ".3f"),
                                     ("bindings_s", "bindings s", ".3f"), ("ratio", "ratio", ".2f"),
                                     ("paired", "per-round ratio", ".2f"), ("rounds", "rounds", ""),
                                     ("rgbaz_mpix_s", "rgbaz Mpx/s", ".1f"),
                                     ("bindings_mpix_s", "bindings Mpx/s", ".1f"), ("load", "load", "")]), ""]
    if "channels" in res:
        out += ["## ZIP by channel count (960x540)", "",
                table(res["channels"], [("channels", "channels", ""), ("rgbaz_s", "rgbaz s", ".3f"),
                                        ("bindings_s", "bindings s", ".3f"), ("ratio", "ratio", ".2f"),
                                        ("paired", "per-round ratio", ".2f"), ("rounds", "rounds", ""),
                                        ("rgbaz_bytes", "rgbaz bytes", ",d"),
                                        ("bindings_bytes", "bindings bytes", ",d"), ("load", "load", "")]), ""]
    if "libraries" in res:
        rows = [dict(r, v0=f"{100 * r['vs_openexr_0']:+.1f} %", v1=f"{100 * r['vs_openexr_1']:+.1f} %")
                for r in res["libraries"]]
        out += ["## Deflate libraries on the 2K layers' 68 ZIP chunks (layer 0 / layer 1 of run.py)", "",
                table(rows, [("library", "library", ""), ("level", "level", ""),
                             ("cpu_s_0", "CPU s 1 thread, 0", ".3f"), ("pool_s_0", "pool s, 0", ".3f"),
                             ("v0", "size vs OpenEXR, 0", ""), ("cpu_s_1", "CPU s 1 thread, 1", ".3f"),
                             ("pool_s_1", "pool s, 1", ".3f"), ("v1", "size vs OpenEXR, 1", ""),
                             ("load", "load", "")]), ""]
    if "engines" in res:
        rows = [dict(r, v=("-" if r["vs_oiiotool"] is None else f"{100 * r['vs_oiiotool']:+.1f} %"))
                for r in res["engines"]]
        out += ["## 2K ZIP write with each deflate library (checked writes, one process, taking turns; medians)",
                "", f"Load average (1, 5, 15 min) before and after: {rows[0]['load'] if rows else '-'}.", "",
                table(rows, [("writer", "writer", ""), ("s", "s", ".3f"), ("min_s", "min s", ".3f"),
                             ("max_s", "max s", ".3f"), ("ratio", "vs bindings checked", ".2f"),
                             ("ratio_bare", "vs bindings bare", ".2f"), ("bytes", "bytes", ",d"),
                             ("v", "size vs oiiotool", "")]), ""]
    if "fsync" in res:
        f = res["fsync"]
        out += ["## The checked write's parts (2K ZIP, medians)", "",
                "| step | s |", "|---|---|"] + [f"| {k} | {v:.4f} |" for k, v in f.items() if k != "load"] + [
                f"| load | {f['load']} |", ""]
    if "read" in res:
        r = res["read"]
        out += ["## Reading the 2K ZIP file (medians)", "", "| reader | s |", "|---|---|"] + [
            f"| {k} | {v:.4f} |" for k, v in r.items() if k not in ("load", "threads")] + [
            f"| load | {r['load']} |", ""]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--8k", dest="big", action="store_true", help="add 7680x4320 to the sizes")
    ap.add_argument("--sections", default="write,sizes,channels,libraries,engines,fsync,read")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--out", help="write exr_write.md and exr_write.json here")
    a = ap.parse_args(argv)
    configure_threads(a.threads or None)
    oiiotool, _ = H.find_oiiotool()
    wanted = a.sections.split(",")
    res = dict(threads=configured_threads(), deflate=E.deflate_library()[0], load_start=load())
    with tempfile.TemporaryDirectory(prefix="rgbaz-exr-write-") as d:
        tmp = Path(d)
        if "write" in wanted:
            res["write"] = section_write(tmp, a.repeat, oiiotool)
        if "sizes" in wanted:
            res["sizes"] = section_sizes(tmp, a.repeat, a.big)
        if "channels" in wanted:
            res["channels"] = section_channels(tmp, max(3, a.repeat // 2))
        if "libraries" in wanted:
            res["libraries"] = section_libraries(max(3, a.repeat // 2))
        if "engines" in wanted:
            res["engines"] = section_engines(tmp, a.repeat, oiiotool)
        if "fsync" in wanted:
            res["fsync"] = section_fsync(tmp, a.repeat)
        if "read" in wanted:
            res["read"] = section_read(tmp, a.repeat)
    text = report(res)
    print(text)
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        (Path(a.out) / "exr_write.md").write_text(text + "\n")
        (Path(a.out) / "exr_write.json").write_text(json.dumps(res, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
