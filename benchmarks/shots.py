#!/usr/bin/env python3
"""Shots: a 100-frame 2K sequence through rgbaz's frame pipeline, against oiiotool and the I/O floor.

    python benchmarks/shots.py --out bench-out [--frames 100] [--size 2048x1080] [--no-dask]

Generates, in a temporary folder, N distinct frames of a foreground
(a soft moving disc with noise, half RGBA + float Z, ZIP) and of a
background (an opaque drifting gradient, the same format), then times
``over fg bg`` for the whole sequence, each way in one run:

* the serial in-process loop (read, compute, write, frame after frame);
* the double-buffered pipeline (``rgbaz over fg.####.exr bg.####.exr``'s
  default: read ahead and write behind on two threads), in process and as
  the whole ``rgbaz`` command;
* the in-process I/O floor: reading both inputs and writing one output per
  frame with rgbaz.io, no compositing; and reading alone;
* ``oiiotool --frames 1-N fg.#.exr bg.#.exr --over -o out.#.exr``, and the
  same with ``--parallel-frames``;
* ``--parallel 2`` worker processes, and a Dask LocalCluster with 1 and
  2 single-threaded workers (when distributed is installed);
* a static background (``bg.exr``, read once) against a background
  sequence;
* peak RSS of the pipeline in a child process over 1 frame and over N
  frames, against the size of one frame's buffers in memory.

Every rgbaz output is checked to be the same bytes as the serial loop's.
Prints a markdown table and writes ``OUT/shots.md`` and ``OUT/shots.json``.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run from a checkout without installing

from rgbaz.io import read_layer, write_layer  # noqa: E402
from rgbaz.core.model import Layer, Window  # noqa: E402
from rgbaz.shot import ShotRequest, plan, run_items  # noqa: E402


def say(msg: str) -> None:
    print(f"bench: {msg}", file=sys.stderr, flush=True)


def exe(name: str) -> str | None:
    p = Path(sys.executable).with_name(name)
    return str(p) if p.exists() else shutil.which(name)


# --------------------------------------------------------------------------- the sequence

def frames_layers(f: int, w: int, h: int):
    """Frame f's foreground and background: distinct every frame, deterministic."""
    rng = np.random.default_rng(f)
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    cx, cy, r = w * (0.2 + 0.6 * (f % 50) / 50), h * 0.5, h * 0.3
    d = np.sqrt((x - cx) ** 2 + (y - cy) ** 2)
    a = np.clip((r - d) / 8.0, 0, 1) * 0.9
    noise = rng.normal(0, 0.01, (h, w)).astype(np.float32)
    fg = np.stack([a * (0.8 + noise), a * (0.3 + x / w * 0.4), a * (0.2 + noise), a], axis=-1)
    fz = np.where(a > 0, 5.0 + d / r, np.inf).astype(np.float32)
    t = f * 0.01
    bgc = np.stack([0.2 + 0.6 * ((x / w + t) % 1.0), 0.3 + 0.4 * (y / h), 0.5 + noise, np.ones_like(x)], axis=-1)
    bz = (20.0 + y / h * 5.0).astype(np.float32)
    win = Window(0, 0, w - 1, h - 1)
    types = {c: "half" for c in "RGBA"} | {"Z": "float"}
    return (Layer(fg.astype(np.float16), fz, win, win, channel_types=types),
            Layer(bgc.astype(np.float16), bz, win, win, channel_types=types))


def make_sequence(folder: Path, n: int, w: int, h: int):
    for f in range(1, n + 1):
        fg, bg = frames_layers(f, w, h)
        write_layer(fg, str(folder / f"fg.{f:04d}.exr"))
        write_layer(bg, str(folder / f"bg.{f:04d}.exr"))
    shutil.copy(folder / "bg.0001.exr", folder / "bg.exr")


# --------------------------------------------------------------------------- timings

def request(folder: Path, out: str, bg: str = "bg.####.exr", frames: str | None = None) -> ShotRequest:
    return ShotRequest("over", [str(folder / "fg.####.exr"), str(folder / bg)], str(folder / out),
                       options=dict(offsets=[], read_options={}, write_options={}), files=dict(mattes=[]),
                       frames=frames)


def in_process(scheduler: str, bg="bg.####.exr", **kw):
    """A timed run of the chunk ``frames`` through :func:`rgbaz.shot.run_items`."""
    def run(folder: Path, stem: str, frames: range) -> float:
        items = plan(request(folder, f"{stem}.####.exr", bg, f"{frames[0]}-{frames[-1]}")).items
        bad = []
        t = time.perf_counter()
        run_items(items, lambda o: bad.append(o) if o.status != "done" else None, scheduler=scheduler, **kw)
        dt = time.perf_counter() - t
        if bad:
            raise SystemExit(f"bench: {stem}: frame {bad[0].frame} {bad[0].status}: {bad[0].error}")
        return dt
    return run


def io_floor(write: bool = True):
    def run(folder: Path, stem: str, frames: range) -> float:
        t = time.perf_counter()
        for f in frames:
            a = read_layer(str(folder / f"fg.{f:04d}.exr"))
            read_layer(str(folder / f"bg.{f:04d}.exr"))
            if write:
                write_layer(a, str(folder / f"{stem}.{f:04d}.exr"))
        return time.perf_counter() - t
    return run


def process(*cmd: str):
    """A whole command over the chunk; FIRST and LAST in ``cmd`` are replaced by the chunk's frames."""
    def run(folder: Path, stem: str, frames: range) -> float:
        args = [c.replace("FIRST", str(frames[0])).replace("LAST", str(frames[-1])).replace("STEM", stem)
                for c in cmd]
        t = time.perf_counter()
        p = subprocess.run(args, cwd=folder, capture_output=True, text=True)
        dt = time.perf_counter() - t
        if p.returncode != 0:
            raise SystemExit(f"bench: {' '.join(args)} failed: {p.stderr.strip()[-400:]}")
        return dt
    return run


def digests(folder: Path, stem: str, n: int) -> list[str]:
    """The frames' digests less rgbaz:commandLine (the command's outputs record their arguments)."""
    from rgbaz.io.metadata import content_without_command_line

    return [hashlib.sha1(content_without_command_line((folder / f"{stem}.{f:04d}.exr").read_bytes())).hexdigest()
            for f in range(1, n + 1)]


_RSS_CHILD = r"""
import resource, sys
from pathlib import Path
sys.path.insert(0, sys.argv[4])
from rgbaz.shot import ShotRequest, plan, run_items
folder, n, scheduler = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
def req(out, frames):
    return ShotRequest("over", [str(folder / "fg.####.exr"), str(folder / "bg.####.exr")], str(folder / out),
                       options=dict(offsets=[], read_options={}, write_options={}), files=dict(mattes=[]),
                       frames=frames)
import OpenEXR, OpenImageIO  # noqa: F401 - the libraries and kernels are loaded before the baseline
from rgbaz.kernels.aot import kernels
from rgbaz.shot import commands, runner  # noqa: F401
kernels("flat")
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
run_items(plan(req("rss.####.exr", f"1-{n}")).items, lambda o: None, scheduler=scheduler)
print(base, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def peak_rss(folder: Path, n: int, scheduler: str) -> tuple[float, float]:
    """(MB before the run, with the libraries and kernels loaded; peak MB over the run) of a child process."""
    p = subprocess.run([sys.executable, "-c", _RSS_CHILD, str(folder), str(n), scheduler, str(HERE.parent)],
                       capture_output=True, text=True, check=True)
    base, peak = (int(v) / 1024 for v in p.stdout.split())
    return base, peak


def dask_clusters(workers_list, stack):
    """Running LocalClusters with 1 and 2 single-threaded workers (None when distributed is missing)."""
    try:
        import distributed
    except ImportError:
        return {}
    out = {}
    for n in workers_list:
        c = stack.enter_context(distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                         dashboard_address=None, silence_logs=40))
        client = stack.enter_context(distributed.Client(c))
        client.run(lambda: __import__("rgbaz.shot.commands"))
        out[n] = client
    return out


# --------------------------------------------------------------------------- main

def main(argv=None):
    import contextlib

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="Write shots.md and shots.json here.")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--chunk", type=int, default=20,
                    help="Frames per timed run; the runs of every way alternate, chunk after chunk, so "
                         "the load of a shared machine falls on all of them alike.")
    ap.add_argument("--size", default="2048x1080")
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    n = args.frames
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from harness import find_oiiotool  # the native binary, not the wheel's Python launcher

    rgbaz, (oiiotool, _) = exe("rgbaz"), find_oiiotool()
    with tempfile.TemporaryDirectory(prefix="rgbaz-shots-") as tmp, contextlib.ExitStack() as stack:
        d = Path(tmp)
        say(f"writing {n} frames of fg and bg, {w}x{h} half RGBA + float Z, ZIP")
        make_sequence(d, n, w, h)
        frame_mb = (2 * (w * h * (8 + 4)) + w * h * (8 + 4)) / 2**20  # two inputs and one output, in memory
        ways = {
            "I/O floor: read fg + bg, write one (in process, serial)": ("floor", io_floor()),
            "reading fg + bg only (in process)": ("read", io_floor(write=False)),
            "serial in-process loop": ("serial", in_process("serial")),
            "pipeline, in process": ("pipe", in_process("pipeline")),
            "pipeline, static bg.exr (read once)": ("static", in_process("pipeline", bg="bg.exr")),
            "serial loop, static bg.exr": ("sstatic", in_process("serial", bg="bg.exr")),
        }
        if rgbaz:
            ways["rgbaz over fg.####.exr bg.####.exr --frames A-B -o out.####.exr (whole process)"] = (
                "cli", process(rgbaz, "over", "fg.####.exr", "bg.####.exr", "--frames", "FIRST-LAST",
                               "-o", "STEM.####.exr", "-q"))
            ways["the same with --parallel 2"] = (
                "par", process(rgbaz, "over", "fg.####.exr", "bg.####.exr", "--frames", "FIRST-LAST",
                               "-o", "STEM.####.exr", "-q", "--parallel", "2"))
        if oiiotool:
            ways["oiiotool --frames A-B fg.#.exr bg.#.exr --over -o out.#.exr"] = (
                "oiio", process(oiiotool, "--frames", "FIRST-LAST", "fg.#.exr", "bg.#.exr", "--over",
                                "-o", "STEM.#.exr"))
            ways["the same with --parallel-frames"] = (
                "oiiop", process(oiiotool, "--frames", "FIRST-LAST", "--parallel-frames", "fg.#.exr", "bg.#.exr",
                                 "--over", "-o", "STEM.#.exr"))
        clients = {} if args.no_dask else dask_clusters((1, 2), stack)
        for k, client in clients.items():
            ways[f"Dask LocalCluster, {k} worker{'s' if k > 1 else ''} (1 thread each)"] = (
                f"dask{k}", in_process("dask", address=client))
        say("warming up: one frame each way")
        for stem, fn in ways.values():
            fn(d, f"warm{stem}", range(1, 2))
        chunks = [range(a, min(a + args.chunk, n + 1)) for a in range(1, n + 1, args.chunk)]
        per_frame = {name: [] for name in ways}
        names = list(ways)
        for i, frames in enumerate(chunks):
            order = names[i % len(names):] + names[:i % len(names)]  # rotate: no way always runs first
            for name in order:
                stem, fn = ways[name]
                per_frame[name].append(fn(d, stem, frames) / len(frames))
            say(f"frames {frames[0]}-{frames[-1]}: " + ", ".join(f"{ways[k][0]} {per_frame[k][-1]:.3f}" for k in names))
        ref = digests(d, "serial", n)
        same = {stem: digests(d, stem, n) == ref for stem in ("pipe", "cli", "par", "dask1", "dask2")
                if (d / f"{stem}.0001.exr").exists()}
        say(f"same bytes as the serial loop: {same}")
        base1, peak1 = peak_rss(d, 1, "pipeline")
        base_n, peak_n = peak_rss(d, n, "pipeline")
        base_serial, peak_serial = peak_rss(d, n, "serial")

    rows = []
    for name in names:
        v = sorted(per_frame[name])
        rows.append(dict(how=name, per_frame=float(np.median(v)), min=v[0], max=v[-1], runs=len(v)))
    by = {r["how"]: r["per_frame"] for r in rows}

    def pf(key):
        return next((v for k, v in by.items() if k.startswith(key)), None)

    pipe, floor, oiio = pf("pipeline, in process"), pf("I/O floor"), pf("oiiotool --frames")
    summary = dict(
        frames=n, chunk=args.chunk, size=f"{w}x{h}", frame_buffers_mb=frame_mb,
        pipeline_vs_io_floor=pipe / floor, pipeline_vs_oiiotool=(pipe / oiio) if oiio else None,
        command_vs_oiiotool=(pf("rgbaz over") / oiio) if (oiio and pf("rgbaz over")) else None,
        pipeline_vs_serial=pipe / pf("serial in-process"),
        static_saving_s_per_frame=pipe - pf("pipeline, static"),
        static_saving_serial_s_per_frame=pf("serial in-process") - pf("serial loop, static"),
        dask_2_vs_1=(pf("Dask LocalCluster, 2") / pf("Dask LocalCluster, 1")) if clients else None,
        rss_mb=dict(before=base_n, pipeline_1_frame=peak1 - base1, pipeline_n_frames=peak_n - base_n,
                    serial_n_frames=peak_serial - base_serial),
        same_bytes=same, load_average=os.getloadavg(), cpus=os.cpu_count())
    md = [f"## Shots: `over` of {n} distinct {w}x{h} frames (half RGBA + float Z, ZIP), {os.cpu_count()} cores",
          "", f"Median seconds per frame over {len(chunks)} alternating runs of {args.chunk} frames (min-max).", "",
          "| how | s per frame | vs oiiotool --frames | vs I/O floor |", "|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['how']} | {r['per_frame']:.3f} ({r['min']:.3f}-{r['max']:.3f}) | "
                  + (f"{r['per_frame'] / oiio:.2f}x" if oiio else "-") + f" | {r['per_frame'] / floor:.2f}x |")
    rss = summary["rss_mb"]
    md += ["", "Targets: pipeline <= 0.4x oiiotool --frames per frame (measured "
               + (f"{summary['pipeline_vs_oiiotool']:.2f}x" if oiio else "n/a")
               + f"); within 1.2x of the I/O floor (measured {summary['pipeline_vs_io_floor']:.2f}x).",
           f"Static background read once saves {summary['static_saving_s_per_frame'] * 1000:.0f} ms per frame "
           f"in the pipeline ({summary['static_saving_serial_s_per_frame'] * 1000:.0f} ms in the serial loop).",
           "Peak RSS growth over a process with its libraries loaded: pipeline "
           f"{rss['pipeline_1_frame']:.0f} MB for 1 frame, "
           f"{rss['pipeline_n_frames']:.0f} MB for {n} frames; serial loop {rss['serial_n_frames']:.0f} MB; "
           f"one frame's buffers (2 inputs + output) are {frame_mb:.0f} MB.",
           f"Same bytes as the serial loop: {same}. Load average at the end: "
           + ", ".join(f"{v:.1f}" for v in summary["load_average"]) + "."]
    text = "\n".join(md)
    (out / "shots.md").write_text(text + "\n")
    (out / "shots.json").write_text(json.dumps(dict(rows=rows, summary=summary), indent=2) + "\n")
    print(text)


if __name__ == "__main__":
    main()
