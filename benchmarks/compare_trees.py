#!/usr/bin/env python3
"""Two rgbaz source trees side by side, in one run: has a change made whole commands slower?

    python benchmarks/compare_trees.py OLD_TREE [NEW_TREE] [--runs 5] [--oiiotool]

Each tree is a checkout (its ``rgbaz/`` package, with its ahead-of-time kernels built or copied in) run
with this Python as ``PYTHONPATH=TREE python -m rgbaz``; NEW_TREE defaults to this checkout.  A tree
from before the package held ``cli/`` (rgbaz 0.1 before the floors) needs ``rgbaz/cli`` as a symlink to
its ``cli/``.  The cases: ``over`` and ``comp`` of two 2K half RGBA + float Z ZIP files, ``over`` of two
8x8 files (start-up), and a 10-frame 2K ``over`` shot with a static background; ``--oiiotool`` adds
oiiotool's native binary as a third column.  The commands take turns (run k of each, then run k+1), one
warm-up run each; the table gives medians and the ratio NEW / OLD, and the load average before and
after (the machine is shared: read the ratios).
"""
from __future__ import annotations

import argparse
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


def _layer(h: int, w: int, phase: float):
    import numpy as np

    from rgbaz.core.model import Layer, Window

    yy, xx = np.mgrid[0:h, 0:w]
    a = (0.5 + 0.5 * np.sin(xx / 37.0 + phase)) * (yy % 97 > 10)
    rgba = np.stack([a * 0.8, a * 0.5, a * 0.2, a], -1).astype(np.float16)
    z = (phase + 3 + np.cos(yy / 51.0) + xx / w).astype(np.float32)
    win = Window(0, 0, w - 1, h - 1)
    return Layer(rgba=rgba, z=z, data_window=win, display_window=win,
                 channel_types={**{c: "half" for c in "RGBA"}, "Z": "float"})


def make_inputs(folder: Path) -> None:
    from rgbaz.io.exr import write_layer

    for name, (h, w) in {"big": (1080, 1920), "tiny": (8, 8)}.items():
        write_layer(_layer(h, w, 0.0), str(folder / f"{name}_fg.exr"))
        write_layer(_layer(h, w, 0.3), str(folder / f"{name}_bg.exr"))
    for f in range(1, 11):
        write_layer(_layer(1080, 1920, f * 0.01), str(folder / f"fg.{f:04d}.exr"))


CASES = {
    "over, two 2K files": (["over", "big_fg.exr", "big_bg.exr", "-o", "o.exr"],
                           ["big_fg.exr", "big_bg.exr", "--over", "-o", "oo.exr"]),
    "comp, two 2K files (oiiotool: --zover)": (["comp", "big_fg.exr", "big_bg.exr", "-o", "o.exr"],
                                               ["big_fg.exr", "big_bg.exr", "--zover", "-o", "oo.exr"]),
    "over, two 8x8 files": (["over", "tiny_fg.exr", "tiny_bg.exr", "-o", "o.exr"],
                            ["tiny_fg.exr", "tiny_bg.exr", "--over", "-o", "oo.exr"]),
    "10-frame 2K over shot": (["over", "fg.####.exr", "big_bg.exr", "-o", "s.####.exr"],
                              ["--frames", "1-10", "fg.#.exr", "big_bg.exr", "--over", "-o", "so.#.exr"]),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("old")
    ap.add_argument("new", nargs="?", default=str(HERE.parent))
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--oiiotool", action="store_true")
    args = ap.parse_args(argv)
    oiio = None
    if args.oiiotool:
        from harness import find_oiiotool

        oiio = find_oiiotool()[0]
    folder = Path(tempfile.mkdtemp(prefix="rgbaz-compare-"))
    make_inputs(folder)
    trees = {"old": args.old, "new": args.new}
    print(f"load average at start: {os.getloadavg()[0]:.1f}\n")
    print("| case | old s | new s | new / old |" + (" oiiotool s | new / oiiotool |" if oiio else ""))
    print("|---|---|---|---|" + ("---|---|" if oiio else ""))
    for label, (rgbaz_args, oiio_args) in CASES.items():
        cmds = {k: ([sys.executable, "-m", "rgbaz", *rgbaz_args], dict(os.environ, PYTHONPATH=t))
                for k, t in trees.items()}
        if oiio:
            cmds["oiiotool"] = ([oiio, *oiio_args], None)
        times = {k: [] for k in cmds}
        failed = {k: [] for k in cmds}
        for r in range(args.runs + 1):
            for k, (cmd, env) in cmds.items():
                t = time.perf_counter()
                done = subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True)
                if done.returncode:  # a failed run is reported, not timed (an old tree may fail at random)
                    failed[k].append(done.stderr.strip().splitlines()[-1] if done.stderr.strip() else "")
                elif r:
                    times[k].append(time.perf_counter() - t)
        med = {k: statistics.median(v) if v else float("nan") for k, v in times.items()}
        row = f"| {label} | {med['old']:.3f} | {med['new']:.3f} | {med['new'] / med['old']:.2f} |"
        if oiio:
            row += f" {med['oiiotool']:.3f} | {med['new'] / med['oiiotool']:.2f} |"
        print(row, flush=True)
        for k, lines in failed.items():
            if lines:
                print(f"|  | {k}: {len(lines)} of {args.runs + 1} runs failed: {lines[0][:120]} |", flush=True)
    print(f"\nload average at end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
