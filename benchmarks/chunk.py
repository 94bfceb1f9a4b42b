#!/usr/bin/env python3
"""A 30-frame 2K ``over`` chunk as one process: rgbaz against ``oiiotool --frames`` and its own I/O floors.

    python benchmarks/chunk.py [--frames 30] [--rounds 5] [--size 2048x1080] [--out DIR]

Not part of ``make bench`` (one round is about a minute and a half on the 2-core development
machine under load, oiiotool's run most of it); docs/performance.md gives the command and its
figures.  Generates N distinct frames of a foreground and a background (``benchmarks/shots.py``'s
sequence: half RGBA + float Z, ZIP), then times these whole processes over frames 1-N, taking turns
(the order rotates every round so that none always runs first), after one warm-up round of 2 frames:

* ``rgbaz over fg.####.exr bg.####.exr -o o.####.exr --frames 1-N`` (the shot pipeline: read ahead,
  write behind);
* the **pipelined I/O floor**: the same command in a process whose ``over`` stage computes nothing
  (its compute step hands the background layer, opaque like the composite, to the writer), so it
  reads both inputs and writes one layer of the same channels through the same pipeline, start-up
  included;
* the **serial I/O floor**: a Python process reading both inputs and writing the background, frame
  after frame, with rgbaz.io (what ``benchmarks/shots.py`` calls the I/O floor, here as a whole process);
* ``oiiotool --frames 1-N fg.#.exr bg.#.exr --over -o oo.#.exr`` (``#`` is four digits).

Reports the medians, the ratios of medians, and the median of the per-round ratios (each round's
rgbaz time over that round's other time: the load of the moment falls on both), with the load
average before every round.  Writes ``OUT/chunk.md`` and ``OUT/chunk.json`` when ``--out`` is given.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import harness as H  # noqa: E402
from shots import make_sequence  # noqa: E402

#: a whole ``rgbaz`` process whose over stage does no compositing: the pipeline's I/O floor
FLOOR_PIPELINE = (
    "import sys\n"
    "import rgbaz.shot.commands as C\n"
    "read, _, write = C.STAGES['over']\n"
    "C.STAGES['over'] = (read, lambda task, layers, msgs: layers[-1], write)\n"
    "from rgbaz.cli.main import main\n"
    "main(sys.argv[1:])\n")
#: a whole Python process reading fg and bg and writing bg, frame after frame
FLOOR_SERIAL = (
    "import sys\n"
    "from rgbaz.io import read_layer, write_layer\n"
    "first, last = int(sys.argv[1]), int(sys.argv[2])\n"
    "for f in range(first, last + 1):\n"
    "    read_layer(f'fg.{f:04d}.exr')\n"
    "    b = read_layer(f'bg.{f:04d}.exr')\n"
    "    write_layer(b, f'{sys.argv[3]}.{f:04d}.exr')\n")

RGBAZ = "rgbaz over --frames (pipeline)"
FLOOR_P = "I/O floor, same pipeline (no compositing)"
FLOOR_S = "I/O floor, serial read + read + write"
OIIO = "oiiotool --frames ... --over"


def say(msg: str) -> None:
    print(f"chunk: {msg}", file=sys.stderr, flush=True)


def commands(first: int, last: int, oiiotool: str | None) -> dict:
    rz = H.rgbaz_command()
    frames = f"{first}-{last}"
    over_args = ["over", "fg.####.exr", "bg.####.exr", "-o", "o.####.exr", "--frames", frames, "-q"]
    cmds = {
        RGBAZ: rz + over_args,
        FLOOR_P: [sys.executable, "-c", FLOOR_PIPELINE, "over", "fg.####.exr", "bg.####.exr",
                  "-o", "fp.####.exr", "--frames", frames, "-q"],
        FLOOR_S: [sys.executable, "-c", FLOOR_SERIAL, str(first), str(last), "fs"],
    }
    if oiiotool:
        cmds[OIIO] = [oiiotool, "--frames", frames, "fg.#.exr", "bg.#.exr", "--over", "-o", "oo.#.exr"]
    return cmds


def run(argv: list[str], cwd: Path) -> float:
    t = time.perf_counter()
    p = subprocess.run(argv, cwd=cwd, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if p.returncode:
        raise SystemExit(f"chunk: {argv[:3]}... failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    return dt


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--size", default="2048x1080")
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    w, h = (int(v) for v in a.size.lower().split("x"))
    oiiotool, oiio_desc = H.find_oiiotool()
    with tempfile.TemporaryDirectory(prefix="rgbaz-chunk-") as tmp:
        d = Path(tmp)
        say(f"writing {a.frames} frames of fg and bg, {w}x{h} half RGBA + float Z, ZIP")
        make_sequence(d, a.frames, w, h)
        say("warm-up: 2 frames each")
        for argv_ in commands(1, 2, oiiotool).values():
            run(argv_, d)
        cmds = commands(1, a.frames, oiiotool)
        names = list(cmds)
        secs = {k: [] for k in names}
        loads = []
        for r in range(a.rounds):
            loads.append(os.getloadavg()[0])
            for name in names[r % len(names):] + names[:r % len(names)]:
                secs[name].append(run(cmds[name], d))
            say(f"round {r + 1}/{a.rounds} (load {loads[-1]:.1f}): "
                + ", ".join(f"{k.split()[0]}{' ' + k.split()[2] if k.startswith('I/O') else ''} {v[-1]:.2f}"
                            for k, v in secs.items()))
        loads.append(os.getloadavg()[0])
        sizes = {k: (d / f"{stem}.0001.exr").stat().st_size
                 for k, stem in ((RGBAZ, "o"), (FLOOR_P, "fp"), (FLOOR_S, "fs"), (OIIO, "oo")) if k in cmds}
    med = {k: statistics.median(v) for k, v in secs.items()}

    def paired(k):
        return statistics.median(x / y for x, y in zip(secs[RGBAZ], secs[k], strict=True))

    rows = []
    for k in names:
        rows.append(dict(how=k, median_s=med[k], min_s=min(secs[k]), max_s=max(secs[k]),
                         per_frame_s=med[k] / a.frames, rgbaz_vs_this=med[RGBAZ] / med[k],
                         rgbaz_vs_this_paired=paired(k), frame1_bytes=sizes.get(k), seconds=secs[k]))
    res = dict(frames=a.frames, size=f"{w}x{h}", rounds=a.rounds, oiiotool=oiio_desc, cpus=os.cpu_count(),
               load_before_rounds=loads, rows=rows)
    md = [f"## A {a.frames}-frame {w}x{h} `over` chunk as one process ({a.rounds} rounds, {os.cpu_count()} cores)",
          "", f"Load average (1 min) before each round and at the end: {', '.join(f'{v:.1f}' for v in loads)}.", "",
          "| process | median s | min-max s | s per frame | rgbaz / this (medians) | rgbaz / this (per round) "
          "| frame 1 bytes |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['how']} | {r['median_s']:.2f} | {r['min_s']:.2f}-{r['max_s']:.2f} | {r['per_frame_s']:.3f} "
                  f"| {r['rgbaz_vs_this']:.2f} | {r['rgbaz_vs_this_paired']:.2f} | {r['frame1_bytes'] or 0:,} |")
    text = "\n".join(md)
    print(text)
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        (Path(a.out) / "chunk.md").write_text(text + "\n")
        (Path(a.out) / "chunk.json").write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
