#!/usr/bin/env python3
"""The cost of carrying the channels beyond the beauty (docs/channels.md, "Cost").

    RGBAZ_KERNELS=jit .venv/bin/python benchmarks/channels.py [--repeats 9] [--size 1920x1080]

Two half RGBA + float Z layers in memory (:func:`flat_kernels.make_layers`:
random alpha, depths crossing along vertical curves, so that ``comp``
computes coverage where they cross), with 0, 5 and 15 extra channels each,
as the reader gives them (float32 in memory, stored half): two thirds
colour-like (``diffuse.R`` ..., premultiplied), one third data (``N.x`` ...).
5 + 15 = 20 channels, as the Beachball stereo frames have.

Every round times each operator (``over``, ``zmin``, ``comp``) at each
channel count one after the other; the table gives the median times and the
medians of the per-round ratios to the 5-channel (beauty only) time, so the
noise of a shared machine largely cancels.  Linear growth: the 20-channel
time minus the 10-channel time is about twice the 10-channel time minus the
5-channel time (``per extra channel`` column: ms per channel between 10 and
20 channels).  Use the same kernel mode (``RGBAZ_KERNELS``) when comparing
two checkouts.

``--process``: the whole commands (``rgbaz over|zmin|comp F B -o OUT``, every
channel carried, read and write included) on the same layers written as half
ZIP files with 5 and 20 channels, 5- and 20-channel runs alternating, median
of ``--runs``; run from the checkout the script is in (``python -m
rgbaz.cli.main`` with that checkout first on ``PYTHONPATH``), so that
running a copy of this script in another checkout measures that one.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flat_kernels import make_layers  # noqa: E402

COLOUR = ("diffuse.R", "diffuse.G", "diffuse.B", "specular.R", "specular.G", "specular.B",
          "emission.R", "emission.G", "emission.B", "mask")
DATA = ("N.x", "N.y", "N.z", "forward.u", "forward.v")


def with_extras(layer, count, seed):
    """``layer`` with ``count`` extra channels (two colour-like for each data channel)."""
    names = [c for pair in zip(COLOUR[0::2], COLOUR[1::2], DATA, strict=True) for c in pair][:count]
    rng = np.random.default_rng(seed)
    h, w = layer.shape
    a = layer.rgba[..., 3].astype(np.float32)
    extra, kinds, types = {}, {}, dict(layer.channel_types)
    for n in names:
        kind = "data" if n in DATA else "colour"
        v = rng.random((h, w), dtype=np.float32)
        extra[n] = (v * a if kind == "colour" else v).astype(np.float16).astype(np.float32)
        kinds[n] = kind
        types[n] = "half"
    return replace(layer, extra=extra, kinds=kinds, channel_types=types)


def process(args):
    import os
    import subprocess
    import tempfile

    from rgbaz.io.exr import write_layer

    w, h = (int(v) for v in args.size.split("x"))
    (f, b), _, _ = make_layers(w, h)
    tmp = Path(tempfile.mkdtemp(prefix="rgbaz-chanbench-"))
    files = {}
    for n in (0, 15):
        files[n] = [str(tmp / f"{n}_{k}.exr") for k in "fb"]
        write_layer(with_extras(f, n, 1), files[n][0])
        write_layer(with_extras(b, n, 2), files[n][1])
    root = Path(__file__).resolve().parent.parent
    env = dict(os.environ, PYTHONPATH=str(root))
    names = args.ops.split(",")
    times = {(op, n): [] for op in names for n in (0, 15)}
    for r in range(args.runs + 1):  # the first round loads numba's caches: not counted
        for op in names:
            for n in (0, 15):
                cmd = [sys.executable, "-m", "rgbaz.cli.main", op, *files[n], "-o", str(tmp / "out.exr")]
                t = time.perf_counter()
                subprocess.run(cmd, env=env, check=True, capture_output=True)
                if r:
                    times[(op, n)].append(time.perf_counter() - t)
    print(f"whole commands, {w}x{h} half ZIP inputs, median of {args.runs} alternating runs; {root}")
    print(f"{'command':8} {'5 ch s':>7} {'20 ch s':>8} {'20/5':>6}")
    for op in names:
        a, c = (np.array(times[(op, n)]) for n in (0, 15))
        print(f"{op:8} {np.median(a):7.3f} {np.median(c):8.3f} {np.median(c / a):6.2f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--ops", default="over,zmin,comp")
    ap.add_argument("--process", action="store_true", help="whole commands on files (read and write included)")
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args(argv)
    if args.process:
        return process(args)

    from rgbaz.kernels.aot import status
    from rgbaz.ops import composite as C

    w, h = (int(v) for v in args.size.split("x"))
    (f, b), _, _ = make_layers(w, h)
    counts = (0, 5, 15)
    stacks = {n: [with_extras(f, n, 1), with_extras(b, n, 2)] for n in counts}
    ops = {"over": C.over, "zmin": C.zmin, "comp": C.comp}
    names = args.ops.split(",")
    jobs = [(op, n) for op in names for n in counts]
    for op, n in jobs:  # compile / load from cache, first-touch the pages
        ops[op](stacks[n])
    times = {j: [] for j in jobs}
    for _ in range(args.repeats):
        for op, n in jobs:
            t = time.perf_counter()
            ops[op](stacks[n])
            times[(op, n)].append(time.perf_counter() - t)
    print(f"{w}x{h}, two half RGBA + float Z layers, {args.repeats} interleaved rounds; kernels: {status()}")
    print(f"{'operator':8} {'5 ch ms':>8} {'10 ch ms':>9} {'20 ch ms':>9} {'10/5':>6} {'20/5':>6} "
          f"{'per extra channel ms':>21}")
    for op in names:
        t0, t5, t15 = (np.array(times[(op, n)]) for n in counts)
        med = [statistics.median(t) * 1e3 for t in (t0, t5, t15)]
        per = statistics.median((t15 - t5) / 10) * 1e3
        print(f"{op:8} {med[0]:8.1f} {med[1]:9.1f} {med[2]:9.1f} {np.median(t5 / t0):6.2f} "
              f"{np.median(t15 / t0):6.2f} {per:21.2f}")


if __name__ == "__main__":
    main()
