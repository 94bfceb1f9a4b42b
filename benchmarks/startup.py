"""Start-up time of rgbaz commands beside oiiotool's: ``python benchmarks/startup.py [--runs N]``.

Each command runs on two 8x8 EXR files (so the time is start-up, not
work) ``--runs`` times after one warm-up run; the table gives the median
wall time of a whole process, as a shell script or a farm job pays it.
rgbaz is taken from the running Python's bin folder (the venv), else from
PATH; oiiotool is the native binary (the OpenImageIO wheel's ``oiiotool`` is
a Python launcher that adds about 0.2 s of Python start-up to every run).  Prints a markdown table on stdout.
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _tool(name: str) -> str | None:
    here = Path(sys.executable).with_name(name)
    return str(here) if here.exists() else shutil.which(name)


def _write_inputs(folder: Path) -> tuple[str, str]:
    import numpy as np

    from rgbaz.io.exr import write_layer
    from rgbaz.core.model import Layer, Window

    rng = np.random.default_rng(0)
    w = Window(0, 0, 7, 7)
    files = []
    for name in ("fg.exr", "bg.exr"):
        rgba = rng.random((8, 8, 4)).astype(np.float32)
        rgba[..., :3] *= rgba[..., 3:]
        z = (rng.random((8, 8)) + 1).astype(np.float32)
        write_layer(Layer(rgba=rgba, z=z, data_window=w, display_window=w), str(folder / name))
        files.append(str(folder / name))
    return files[0], files[1]


def median_seconds(cmds: list[list[str]], runs: int) -> list[float]:
    """The median wall time of ``runs`` runs of each of ``cmds``, after one warm-up run each; the commands
    take turns (run k of every command, then run k+1), so a noisy machine slows them alike.  Raises if one
    fails."""
    for cmd in cmds:
        subprocess.run(cmd, check=True, capture_output=True)
    times = [[] for _ in cmds]
    for _ in range(runs):
        for cmd, t in zip(cmds, times, strict=True):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            t.append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/startup.py", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=9, help="timed runs per command (default 9)")
    ap.add_argument("--also", action="append", default=[], metavar="NAME=RGBAZ",
                    help="another rgbaz executable to time beside (e.g. a wheel installed in another venv)")
    args = ap.parse_args(argv)
    from harness import find_oiiotool  # the native binary, not the OpenImageIO wheel's Python launcher

    rgbaz, (oiiotool, _) = _tool("rgbaz"), find_oiiotool()
    if rgbaz is None:
        print("rgbaz: error: no rgbaz command next to this Python or on PATH", file=sys.stderr)
        return 1
    others = [tuple(a.split("=", 1)) for a in args.also]
    with tempfile.TemporaryDirectory(prefix="rgbaz-startup-") as d:
        folder = Path(d)
        fg, bg = _write_inputs(folder)
        out = str(folder / "out.exr")
        rows = [
            ("over of two 8x8 files", ["over", fg, bg, "-o", out], [fg, bg, "--over", "-o", out]),
            ("info of one file", ["info", fg], ["--info", "-v", fg]),
            ("--help", ["--help"], ["--help"]),
            ("--version", ["--version"], ["--version"]),
        ]
        # the floor any numpy-based tool pays: Python starting and importing what an EXR command must
        floor = [sys.executable, "-c", "import numpy, OpenEXR, click"]
        print(f"Median wall time of a whole process, {args.runs} runs each, taking turns (seconds).\n")
        names = ["rgbaz"] + [n for n, _ in others]
        head = " | ".join(names + (["oiiotool"] if oiiotool else []))
        ratios = " | ".join(f"{n} / oiiotool" for n in names) if oiiotool else ""
        print(f"| command | {head} |{f' {ratios} |' if ratios else ''}")
        print("|---|" + "---:|" * (len(names) * (2 if oiiotool else 1) + bool(oiiotool)))
        for label, ours, theirs in rows:
            cmds = [[rgbaz, *ours]] + [[exe, *ours] for _, exe in others] + ([[oiiotool, *theirs]] if oiiotool else [])
            t = median_seconds(cmds, args.runs)
            cells = [f"{x:.3f}" for x in t]
            if oiiotool:
                cells += [f"{x / t[-1]:.2f}x" for x in t[:-1]]
            print(f"| {label} | {' | '.join(cells)} |")
        t = median_seconds([floor] + ([[oiiotool, "--version"]] if oiiotool else []), args.runs)
        print(f"\nPython importing numpy, OpenEXR and click (no rgbaz): {t[0]:.3f} s"
              + (f", {t[0] / t[1]:.2f}x oiiotool --version" if oiiotool else ""))
    kernels = subprocess.run([rgbaz, "--version"], capture_output=True, text=True).stdout.strip().splitlines()[-1]
    print(f"\n{kernels}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
