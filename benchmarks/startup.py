"""Start-up time of rgbaz commands beside oiiotool's: ``python benchmarks/startup.py [--runs N]``.

Each command runs on two 8x8 EXR files (so the time is start-up, not
work) ``--runs`` times after one warm-up run; the table gives the median
wall time of a whole process, as a shell script or a farm job pays it.
rgbaz and oiiotool are taken from the running Python's bin folder (the
venv), else from PATH.  Prints a markdown table on stdout.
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
    from rgbaz.model import Layer, Window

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


def median_seconds(cmd: list[str], runs: int) -> float:
    """The median wall time of ``runs`` runs of ``cmd`` (after one warm-up run); raises if it fails."""
    subprocess.run(cmd, check=True, capture_output=True)
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/startup.py", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=9, help="timed runs per command (default 9)")
    args = ap.parse_args(argv)
    rgbaz, oiiotool = _tool("rgbaz"), _tool("oiiotool")
    if rgbaz is None:
        print("rgbaz: error: no rgbaz command next to this Python or on PATH", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory(prefix="rgbaz-startup-") as d:
        folder = Path(d)
        fg, bg = _write_inputs(folder)
        out = str(folder / "out.exr")
        rows = [
            ("over of two 8x8 files", [rgbaz, "over", fg, bg, "-o", out],
             [oiiotool, fg, bg, "--over", "-o", out] if oiiotool else None),
            ("info of one file", [rgbaz, "info", fg], [oiiotool, "--info", "-v", fg] if oiiotool else None),
            ("--help", [rgbaz, "--help"], [oiiotool, "--help"] if oiiotool else None),
            ("--version", [rgbaz, "--version"], [oiiotool, "--version"] if oiiotool else None),
        ]
        print(f"Median wall time of a whole process, {args.runs} runs each (seconds).\n")
        print("| command | rgbaz | oiiotool | ratio |")
        print("|---|---:|---:|---:|")
        for label, ours, theirs in rows:
            a = median_seconds(ours, args.runs)
            b = median_seconds(theirs, args.runs) if theirs else None
            print(f"| {label} | {a:.3f} | {'' if b is None else f'{b:.3f}'} | "
                  f"{'' if b is None else f'{a / b:.1f}x'} |")
    kernels = subprocess.run([rgbaz, "--version"], capture_output=True, text=True).stdout.strip().splitlines()[-1]
    print(f"\n{kernels}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
