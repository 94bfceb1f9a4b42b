#!/usr/bin/env python3
"""Flat kernels (``over``, ``zmin``, ``comp``) against the memory floor, and whole commands against oiiotool.

    .venv/bin/python benchmarks/flat_kernels.py [--repeats 21] [--size 1920x1080]
    .venv/bin/python benchmarks/flat_kernels.py --process [--runs 7]
    .venv/bin/python benchmarks/flat_kernels.py --startup

In-process (default): two half RGBA + float Z layers in memory.  Every
round times, one after the other, the **memory floor** (``numpy.copyto`` of
the input bytes plus the output bytes into preallocated arrays: the least a
kernel that reads its inputs once and writes its output once could cost)
and each public wrapper (``rgbaz.ops.composite.over`` etc., allocation of
the output included).  Ratios are per round (kernel / floor of the same
round, so the noise of a shared machine largely cancels); the table gives
the median and the minimum of the per-round ratios and the median times.
``comp`` is also given against ``zmin`` of the same round.

Scenes: ``translucent`` (random alpha), ``opaque`` (alpha 1) and the comp
scene: a tilted plane and a rippled surface crossing it along vertical
curves, about 1% of the pixels confused (printed).

``--process``: the whole command on two 1920x1080 half ZIP files made with
the OpenEXR bindings in a temporary folder, ``rgbaz over/zmin/comp`` and
``oiiotool --over/--zover`` alternating run by run, median of ``--runs``.

``--startup``: ``python -X importtime`` of the command path and the first
call of each kernel (numba dispatch and loading from the on-disk cache).
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

#: ripple period (pixels) of the comp scene's back layer: about 1% of the pixels are confused
COMP_PERIOD = 96.0


def make_layers(w, h, seed=0):
    """(translucent f, b), (opaque f, b), (comp f, b) as rgbaz Layers, half colour, float Z."""
    from rgbaz.core.model import Layer, Window

    win = Window(0, 0, w - 1, h - 1)
    rng = np.random.default_rng(seed)

    def layer(opaque, z):
        a = np.ones((h, w), np.float32) if opaque else rng.random((h, w)).astype(np.float32)
        rgba = np.empty((h, w, 4), np.float32)
        rgba[..., :3] = rng.random((h, w, 3)) * a[..., None]
        rgba[..., 3] = a
        return Layer(rgba.astype(np.float16), z.astype(np.float32), win, win)

    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    zf = 10.0 + 0.001 * xx
    zb = zf + 0.05 * np.sin(2 * np.pi * xx / COMP_PERIOD) + 0.0001 * yy
    trans = (layer(False, zf), layer(False, zb))
    opaque = (layer(True, zf), layer(True, zb))
    return trans, opaque, trans


def in_process(args):
    from rgbaz.ops import composite as C

    w, h = (int(v) for v in args.size.split("x"))
    trans, opaque, scene = make_layers(w, h)
    _, cov = C.comp(list(scene), with_coverage=True)
    print(f"{w}x{h}, two half RGBA + float Z layers; comp scene: {cov.examined.mean() * 100:.2f}% examined, "
          f"{cov.confused.mean() * 100:.2f}% confused")

    f, b = trans
    src = [f.rgba, f.z, b.rgba, b.z, np.empty_like(f.rgba), np.empty_like(f.z)]  # inputs + output bytes
    dst = [np.empty_like(a) for a in src]
    nbytes = sum(a.nbytes for a in src)

    def floor():
        for d, s in zip(dst, src, strict=True):
            np.copyto(d, s)

    jobs = {
        "over translucent": lambda: C.over(list(trans)),
        "over opaque": lambda: C.over(list(opaque)),
        "zmin": lambda: C.zmin(list(trans)),
        "comp auto": lambda: C.comp(list(scene)),
    }
    if args.all_methods:
        jobs["comp analytic"] = lambda: C.comp(list(scene), method="analytic")
        jobs["comp subsample:4"] = lambda: C.comp(list(scene), method="subsample:4")
    for fn in jobs.values():  # compile / load from cache, first-touch the pages
        fn()
    floor()
    times = {k: [] for k in ["floor", *jobs]}
    for _ in range(args.repeats):
        for name, fn in [("floor", floor), *jobs.items()]:
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    fl = np.array(times["floor"])
    zm = np.array(times["zmin"])
    print(f"memory floor: copy of {nbytes / 1e6:.1f} MB (inputs + output), median "
          f"{np.median(fl) * 1e3:.2f} ms, min {fl.min() * 1e3:.2f} ms; {args.repeats} interleaved rounds")
    print(f"{'kernel':18} {'median ms':>9} {'x floor (median)':>17} {'x floor (min)':>14} {'x zmin (median)':>16}")
    for name in jobs:
        t = np.array(times[name])
        r = t / fl
        rz = f"{np.median(t / zm):16.2f}" if name.startswith("comp") else " " * 16
        print(f"{name:18} {np.median(t) * 1e3:9.2f} {np.median(r):17.2f} {t.min() / fl.min():14.2f} {rz}")


# --------------------------------------------------------------------------- whole processes

def write_half_zip(path, layer):
    import OpenEXR

    rgba = layer.rgba
    chans = {c: np.ascontiguousarray(rgba[..., k]) for k, c in enumerate("RGBA")}
    chans["Z"] = np.ascontiguousarray(layer.z, np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, chans) as f:
        f.write(str(path))


def process(args):
    trans, _, scene = make_layers(1920, 1080)
    tmp = Path(tempfile.mkdtemp(prefix="rgbaz-flatbench-"))
    files = {}
    for name, (f, b) in (("t", trans),):
        files[name] = (tmp / f"{name}_f.exr", tmp / f"{name}_b.exr")
        write_half_zip(files[name][0], f)
        write_half_zip(files[name][1], b)
    ff, fb = (str(p) for p in files["t"])
    rgbaz = str(Path(sys.executable).with_name("rgbaz"))
    from harness import find_oiiotool  # the native binary, not the wheel's Python launcher

    oiio = find_oiiotool()[0]
    out = str(tmp / "out.exr")
    cmds = {
        "rgbaz over": [rgbaz, "over", ff, fb, "-o", out],
        "oiiotool --over": [oiio, ff, fb, "--over", "-o", out],
        "rgbaz zmin": [rgbaz, "zmin", ff, fb, "-o", out],
        "oiiotool --zover": [oiio, ff, fb, "--zover", "-o", out],
        "rgbaz comp": [rgbaz, "comp", ff, fb, "-o", out],
        "oiiotool copy (I/O floor)": [oiio, ff, "-o", out],
    }
    for c in cmds.values():  # warm the caches (numba, page cache)
        subprocess.run(c, check=True, capture_output=True)
    times = {k: [] for k in cmds}
    for _ in range(args.runs):
        for name, c in cmds.items():
            t = time.perf_counter()
            subprocess.run(c, check=True, capture_output=True)
            times[name].append(time.perf_counter() - t)
    print(f"whole processes, two 1920x1080 half ZIP files (RGBA + float Z), median of {args.runs} alternating runs")
    for name, ts in times.items():
        print(f"{name:28} {statistics.median(ts) * 1e3:8.1f} ms   (min {min(ts) * 1e3:.1f})")
    for a, b in (("rgbaz over", "oiiotool --over"), ("rgbaz zmin", "oiiotool --zover")):
        print(f"{a} / {b}: {statistics.median(times[a]) / statistics.median(times[b]):.2f}")


STARTUP = r"""
import sys, time
t0 = time.perf_counter()
import numpy as np
from rgbaz.core.model import Layer, Window
from rgbaz.ops import composite as C
t1 = time.perf_counter()
w = Window(0, 0, 7, 7)
def L(z):
    rgba = np.full((8, 8, 4), 0.5, np.float16)
    return Layer(rgba, np.full((8, 8), z, np.float32), w, w)
f, b = L(1.0), L(2.0)
res = {}
for name, fn in (("over", lambda: C.over([f, b])), ("zmin", lambda: C.zmin([f, b])),
                 ("comp", lambda: C.comp([f, b]))):
    t = time.perf_counter(); fn(); res[name] = time.perf_counter() - t
print("import %.1f ms; first calls: " % ((t1 - t0) * 1e3)
      + ", ".join("%s %.1f ms" % (k, v * 1e3) for k, v in res.items()))
"""


def startup(args):
    runs = []
    for _ in range(args.runs):
        r = subprocess.run([sys.executable, "-c", STARTUP], capture_output=True, text=True, check=True)
        runs.append(r.stdout.strip())
    print("first call of each wrapper in a fresh process (numba cache warm):")
    for r in runs:
        print("  " + r)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--all-methods", action="store_true", help="also comp analytic and subsample:4")
    ap.add_argument("--process", action="store_true")
    ap.add_argument("--startup", action="store_true")
    ap.add_argument("--runs", type=int, default=7)
    args = ap.parse_args()
    if args.process:
        process(args)
    elif args.startup:
        startup(args)
    else:
        in_process(args)


if __name__ == "__main__":
    main()
