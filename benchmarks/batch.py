#!/usr/bin/env python3
"""100 small ``over`` commands through ``rgbaz batch`` against 100 ``oiiotool --over`` processes (issue 24).

    python benchmarks/batch.py [--out bench-out] [--repeat 5] [--commands 100]

Side by side in one run, round by round in alternation (so that machine
noise hits every way alike; one warm-up round, then the median of
``--repeat`` rounds): at 8x8 (start-up decides) and at 512x512,

* ``rgbaz batch jobs.txt``: the 100 commands in one process;
* ``rgbaz batch -j 2 jobs.txt``: on two worker processes;
* 100 ``oiiotool fg.exr bg.exr --over -o out.exr`` processes, one after another;
* 20 ``rgbaz over`` processes timed once and scaled to 100 (for scale: it is the slow way).

Targets: batch <= 0.3x oiiotool's time at 8x8, <= 0.5x at 512x512.
``benchmarks/run.py`` (``make bench``) runs :func:`section_batch` and adds
:func:`report` to bench-out/benchmarks.md.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import harness as H  # noqa: E402

SIZES = {"8x8": 8, "512x512": 512}
TARGETS = {"8x8": 0.3, "512x512": 0.5}
#: separate ``rgbaz over`` processes timed (once) for scale
ALONE = 20


def _write_inputs(folder: Path, n: int) -> None:
    import numpy as np

    import rgbaz

    rng = np.random.default_rng(24)
    for name in ("fg", "bg"):
        a = rng.random((n, n, 4)).astype(np.float32)
        a[..., :3] *= a[..., 3:]
        rgbaz.write(rgbaz.Layer.from_arrays(a.astype(np.float16), z=rng.random((n, n)).astype(np.float32) + 1),
                    folder / f"{name}.exr")


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _run(argv, cwd) -> None:
    p = subprocess.run(argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if p.returncode:
        raise RuntimeError(f"{' '.join(map(str, argv))}: exit {p.returncode}: {p.stderr.decode().strip()}")


def section_batch(tmp: Path, repeat: int, oiiotool: str | None, commands: int = 100, progress=None) -> dict:
    rgbaz = H.rgbaz_command()
    res = dict(commands=commands, repeat=repeat, sizes={})
    for label, n in SIZES.items():
        folder = tmp / f"batch-{label}"
        folder.mkdir(parents=True, exist_ok=True)
        _write_inputs(folder, n)
        (folder / "jobs.txt").write_text("".join(f"over fg.exr bg.exr -o out{k}.exr\n" for k in range(commands)))
        ways = {
            "rgbaz batch": lambda f=folder: _run([*rgbaz, "batch", "-q", "jobs.txt"], f),
            "rgbaz batch -j 2": lambda f=folder: _run([*rgbaz, "batch", "-q", "-j", "2", "jobs.txt"], f),
        }
        if oiiotool:
            ways["oiiotool --over processes"] = lambda f=folder: [
                _run([oiiotool, "fg.exr", "bg.exr", "--over", "-o", f"oiio{k}.exr"], f) for k in range(commands)]
        times = {w: [] for w in ways}
        for rnd in range(repeat + 1):
            if progress:
                progress(f"batch {label}: round {rnd}/{repeat}" + (" (warm-up)" if rnd == 0 else ""))
            for w, fn in ways.items():
                t = _timed(fn)
                if rnd:
                    times[w].append(t)
        few = min(commands, ALONE)  # the slow way, for scale: a few processes, scaled to the batch's count
        alone = _timed(lambda f=folder, few=few: [_run([*rgbaz, "over", "fg.exr", "bg.exr", "-o", f"alone{k}.exr"], f)
                                         for k in range(few)]) * commands / few
        row = {w: dict(median_s=statistics.median(t), seconds=t) for w, t in times.items()}
        row[f"rgbaz over processes ({few} timed once, x{commands / few:g})"] = dict(median_s=alone, seconds=[alone])
        if oiiotool:
            base = row["oiiotool --over processes"]["median_s"]
            for w in row:
                row[w]["vs_oiiotool"] = row[w]["median_s"] / base
        res["sizes"][label] = row
    return res


def report(res: dict) -> str:
    out = ["", f"## {res['commands']} `over` commands: one `rgbaz batch` against separate processes", "",
           f"Median of {res['repeat']} rounds in alternation (after a warm-up round); each way runs "
           f"{res['commands']} `over fg.exr bg.exr -o outK.exr` (two layers, half RGBA + float Z, ZIP). "
           "Target: `rgbaz batch` <= 0.3x oiiotool at 8x8, <= 0.5x at 512x512.", "",
           "| size | way | median s | per command ms | / oiiotool |", "|---|---|---|---|---|"]
    for label, row in res["sizes"].items():
        for w, v in row.items():
            ratio = f"{v['vs_oiiotool']:.2f}x" if "vs_oiiotool" in v else ""
            if w == "rgbaz batch" and "vs_oiiotool" in v:
                met = "met" if v["vs_oiiotool"] <= TARGETS[label] else "missed"
                ratio += f" (target <= {TARGETS[label]:.1f}x: {met})"
            out.append(f"| {label} | {w} | {v['median_s']:.2f} | {1000 * v['median_s'] / res['commands']:.1f} | "
                       f"{ratio} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="bench-out")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--commands", type=int, default=100)
    args = ap.parse_args(argv)
    oiiotool, desc = H.find_oiiotool()
    with tempfile.TemporaryDirectory(prefix="rgbaz-bench-batch-") as tmp:
        res = section_batch(Path(tmp), max(1, args.repeat), oiiotool, args.commands,
                            progress=lambda m: print(f"bench: {m}", file=sys.stderr, flush=True))
    res["oiiotool"] = desc
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "batch.json").write_text(json.dumps(res, indent=1) + "\n")
    text = report(res)
    (out / "batch.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
