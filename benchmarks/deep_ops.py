"""``python benchmarks/deep_ops.py [--repeat 7] [--out DIR]``: the deep operations against oiiotool.

Whole processes, run in alternation (one warm-up round, then ``--repeat``
rounds of every command), median wall time, on the Weta LowResLeftView
files (``exr-images/v2/LowResLeftView``, as the tests find them):

* ``rgbaz holdout Balls Leaves --frontier`` vs ``oiiotool Balls Leaves --deepholdout`` (same rule, same bytes);
* ``rgbaz holdout Balls Leaves`` (volumetric) and ``--flatten``;
* ``rgbaz deepen composited.exr`` vs ``oiiotool composited.exr --deepen`` (a flat 1024x576 RGBA+Z frame);
* ``rgbaz recolor Balls composited.exr``;
* the I/O floors: a Python process reading the inputs with rgbaz.io and writing one deep image, and
  ``oiiotool IN -o OUT``.

Prints a markdown table (and writes ``DIR/deep_ops.md`` / ``.json`` with ``--out``).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import harness as H  # noqa: E402
from rgbaz.apps import bench as B  # noqa: E402

#: read the inputs with rgbaz.io, write the first as a deep image (a flat one as its samples, at Z = 1 without Z)
IO_FLOOR = ("import sys, dataclasses\nimport numpy as np\nfrom rgbaz.io import read, write_deep\n"
            "from rgbaz.ops.deep import from_flat\nfrom rgbaz.core.model import Layer\n"
            "ls = [read(p) for p in sys.argv[1:-1]]\nd = ls[0]\n"
            "if isinstance(d, Layer):\n"
            "    d = from_flat(d if d.z is not None else dataclasses.replace(d, z=np.ones(d.shape, np.float32)))\n"
            "write_deep(d, sys.argv[-1])\n")


def commands(d: Path, tmp: Path, oiiotool: str | None) -> tuple[dict, dict]:
    rz = H.rgbaz_command()
    balls, leaves, flat = (str(d / f) for f in ("Balls.exr", "Leaves.exr", "composited.exr"))
    cmds = {
        "rgbaz holdout --frontier": rz + ["holdout", balls, leaves, "--frontier", "-o", str(tmp / "fr.exr")],
        "rgbaz holdout": rz + ["holdout", balls, leaves, "-o", str(tmp / "ho.exr")],
        "rgbaz holdout --flatten": rz + ["holdout", balls, leaves, "--flatten", "-o", str(tmp / "hof.exr")],
        "rgbaz deepen": rz + ["deepen", flat, "-o", str(tmp / "dp.exr")],
        "rgbaz recolor": rz + ["recolor", balls, flat, "-o", str(tmp / "rc.exr")],
        "I/O floor (holdout: read 2, write deep)": [sys.executable, "-c", IO_FLOOR, balls, leaves,
                                                    str(tmp / "floor2.exr")],
        "I/O floor (deepen: read flat, write deep)": [sys.executable, "-c", IO_FLOOR, flat, str(tmp / "floor1.exr")],
    }
    pairs = {"rgbaz holdout --frontier": "oiiotool --deepholdout", "rgbaz holdout": "oiiotool --deepholdout",
             "rgbaz holdout --flatten": "oiiotool --deepholdout", "rgbaz deepen": "oiiotool --deepen"}
    if oiiotool:
        cmds["oiiotool --deepholdout"] = [oiiotool, balls, leaves, "--deepholdout", "-o", str(tmp / "oiio-fr.exr")]
        cmds["oiiotool --deepen"] = [oiiotool, flat, "--deepen", "-o", str(tmp / "oiio-dp.exr")]
        cmds["oiiotool IN -o OUT (deep)"] = [oiiotool, balls, "-o", str(tmp / "oiio-floor.exr")]
    return cmds, pairs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    d = H.find_deep_dir()
    if d is None or not (d / "composited.exr").exists():
        print("deep_ops: the Weta LowResLeftView files are not there", file=sys.stderr)
        return 2
    oiiotool, what = H.find_oiiotool()
    with tempfile.TemporaryDirectory(prefix="rgbaz-deep-ops-") as tmp:
        cmds, pairs = commands(d, Path(tmp), oiiotool)
        t = H.alternate(cmds, args.repeat, lambda m: print(f"deep_ops: {m}", file=sys.stderr, flush=True))
    med = {k: B.median_min_max(v["seconds"])[0] for k, v in t.items()}
    rows = []
    for k, v in t.items():
        m, lo, hi = B.median_min_max(v["seconds"])
        eq = pairs.get(k)
        rows.append(dict(command=k, median_s=m, min_s=lo, max_s=hi, peak_rss_mb=v["peak_rss_mb"],
                         oiiotool=eq if eq in med else None, vs_oiiotool=m / med[eq] if eq in med else None))
    lines = [f"oiiotool: {what}; {args.repeat} rounds, medians", "",
             "| command | median s | min-max s | peak MB | vs oiiotool |", "|---|---|---|---|---|"]
    for r in rows:
        ratio = f"{r['vs_oiiotool']:.2f}x ({r['oiiotool']})" if r["vs_oiiotool"] else "-"
        lines.append(f"| {r['command']} | {r['median_s']:.3f} | {r['min_s']:.3f}-{r['max_s']:.3f} | "
                     f"{r['peak_rss_mb'] or 0:.0f} | {ratio} |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "deep_ops.md").write_text(text + "\n")
        (args.out / "deep_ops.json").write_text(json.dumps(dict(rows=rows, machine=B.machine()), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
