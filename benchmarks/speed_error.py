#!/usr/bin/env python3
"""``rgbaz bench`` with what an installed rgbaz cannot do: the deep sample images and whole processes.

    python benchmarks/speed_error.py --out DIR [--layers DIR] [--repeat 5] [--baseline METHOD]
                                     [--no-deep] [--no-processes] [--threads N]

The rows of ``rgbaz bench`` (:func:`rgbaz.apps.bench.run_bench`: every method on
the scenes with ground truth, in-process, against truth.exr), and with them:

* deep: merge, flatten and merge+flatten of the Leaves/Balls/Trunks sample
  images (in memory), against oiiotool's ``--deepmerge --flatten`` of the
  same files, and reading them with ``rgbaz.io.deep.read_deep``;
* whole processes, side by side with ``oiiotool`` when it is installed:
  the first two-layer flat scene through ``rgbaz over/zmin/comp`` and
  ``oiiotool --over/--zover``, the deep images through ``rgbaz comp`` and
  ``oiiotool --deepmerge --flatten``, the I/O floors and the start-up
  costs, alternating the commands round by round (:func:`harness.alternate`).

Writes bench.json, bench.csv, bench.md and bench.png as ``rgbaz bench
--out`` does, with a "whole processes" section in bench.md.  Progress goes
to stderr.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run from a checkout without installing

import harness as H  # noqa: E402
from rgbaz.apps import bench as B  # noqa: E402
from rgbaz.apps.bench import Extra, Row, error_stats  # noqa: E402
from rgbaz.core.model import Layer  # noqa: E402

#: the deep family's baseline (the in-process families' are rgbaz.apps.bench.BASELINES)
DEEP_BASELINE = {"deep": "merge+flatten"}
DEEP_SCENE = "LowResLeftView"
WHOLE_PROCESS = B.WHOLE_PROCESS + " (alternating runs)"


# --------------------------------------------------------------------------- deep, in-process

def deep_rows(deep_dir: Path, repeat: int, oiiotool: str | None, tmp: Path, progress=None) -> list[Row]:
    """Deep merge, flatten and merge+flatten of Leaves/Balls/Trunks (in memory).

    Error: against oiiotool's ``--deepmerge --flatten`` of the same files
    (RGBA; oiiotool's flattened Z follows another rule, so Z is not
    compared) when oiiotool is there, and against ``composited.exr`` on
    the pixels the three layers cover opaquely (the folder's Ground.exr,
    which composited.exr also holds, is missing, so elsewhere it is not a
    meaningful truth).
    """
    import numpy as np

    from rgbaz.io.deep import read_deep
    from rgbaz.io.exr import read_layer
    from rgbaz.ops.align import pad_layer
    from rgbaz.ops.deep import flatten, merge, merge_flatten

    paths = [str(deep_dir / f) for f in H.DEEP_FILES]
    if progress:
        progress("deep: reading " + ", ".join(H.DEEP_FILES))
    read_secs, layers = B.time_call(lambda: [read_deep(p) for p in paths], repeat)
    total = sum(d.total_samples for d in layers)
    ref = None
    if oiiotool:
        target = tmp / "oiiotool-deep-flat.exr"
        subprocess.run([oiiotool, paths[0], paths[1], "--deepmerge", paths[2], "--deepmerge", "--flatten",
                        "-o", str(target)], check=True, capture_output=True)
        ref = read_layer(str(target))
    comp_path = deep_dir / "composited.exr"
    rows = []
    merged_holder = {}

    def do_merge():
        merged_holder["m"] = merge(layers)
        return merged_holder["m"]

    jobs = [("merge+flatten", lambda: merge_flatten(layers), "tidy merge then front-to-back over"),
            ("merge", do_merge, "tidy merge only (deep result)"),
            ("flatten", lambda: flatten(merged_holder["m"]), "flatten of the merged (tidy) image")]
    h, w = layers[0].shape
    timed = B.time_round_robin([(f"deep: {label}", fn) for label, fn, _ in jobs], repeat, progress)
    for (label, _, note), (secs, res) in zip(jobs, timed, strict=True):
        row = Row("deep", DEEP_SCENE, label, note=f"{note}; {len(layers)} inputs, {total} samples, {w}x{h}")
        row.set_times(secs)
        if label == "merge+flatten":
            if ref is not None:
                row.error_vs = "oiiotool --deepmerge --flatten RGBA"
                row.set_errors(error_stats(res, ref))
            if comp_path.exists():
                c = read_layer(str(comp_path))
                opaque = pad_layer(res, c.display_window).rgba[..., 3].astype(np.float32) >= 1.0
                e = error_stats(res, c, {"opaque": (opaque.astype(np.float32), c.display_window)})
                if "rmse_opaque" in e:
                    row.note += (f"; vs composited.exr on the {int(opaque.sum())} opaque pixels: "
                                 f"RMSE {e['rmse_opaque']:.2e}")
        rows.append(row)
    row = Row("deep", DEEP_SCENE, "read_deep x3", timing="in-process, reading",
              note=f"rgbaz.io.deep.read_deep of the three inputs ({total} samples)")
    row.set_times(read_secs)
    rows.append(row)
    return rows


# --------------------------------------------------------------------------- whole processes

def process_rows(family: str, scene: str, commands: dict, timings: dict, baseline: str, tmp: Path,
                 truth: Layer | None, error_vs: str, masks=None) -> list[Row]:
    """A row per command of :func:`harness.alternate`'s ``timings``; error of its output against ``truth``."""
    from rgbaz.io.exr import read_layer

    rows = []
    for label in commands:
        t = timings[label]
        row = Row(family, scene, label, timing=WHOLE_PROCESS,
                  peak_rss_mb=None if t["peak_rss_mb"] is None else round(t["peak_rss_mb"], 1),
                  baseline=baseline)
        row.set_times(t["seconds"])
        out = H.PROCESS_OUTPUTS.get(label)
        if truth is not None and out and (tmp / out).exists():
            row.error_vs = error_vs
            row.set_errors(error_stats(read_layer(str(tmp / out)), truth, masks))
        rows.append(row)
    by_label = {r.method: r for r in rows}
    for r in rows:
        other = by_label.get(H.OIIOTOOL_EQUIVALENT.get(r.method, ""))
        if other is not None and other.median_s and r.median_s:
            r.vs_oiiotool = r.median_s / other.median_s
    return rows


def _flat_pair(scenes: list[Path]) -> tuple[Path, dict] | None:
    """The first scene of two or more flat layers composited with comp, with a truth."""
    for scene in scenes:
        try:
            meta = json.loads((scene / "scene.json").read_text())
        except (OSError, ValueError):
            continue
        if meta.get("operator") == "comp" and len(meta.get("layers", [])) >= 2 and \
                (scene / meta.get("truth", "truth.exr")).exists():
            return scene, meta
    return None


def whole_process_rows(scenes: list[Path], deep_dir: Path | None, repeat: int, oiiotool: str | None,
                       tmp: Path, say) -> list[Row]:
    """The flat pair, the deep images and start-up, each a group timed by :func:`harness.alternate`."""
    from rgbaz.io.exr import read_layer

    rows = []
    pair = _flat_pair(scenes)
    if pair is not None:
        flat, meta = pair
        files = [str(flat / f) for f in meta["layers"]]
        cmds = H.flat_process_commands(files, tmp, oiiotool)
        timings = H.alternate(cmds, repeat, lambda m: say(f"{flat.name}: {m}"))
        masks = {n: B.read_mask(flat / f) for n, f in (meta.get("masks") or {}).items() if (flat / f).exists()}
        rows += process_rows(B.scene_family(meta), flat.name, cmds, timings, H.IO_FLOOR, tmp,
                             read_layer(str(flat / meta.get("truth", "truth.exr"))), "truth.exr RGBA", masks)
    if deep_dir is not None:
        paths = [str(deep_dir / f) for f in H.DEEP_FILES]
        cmds = H.deep_process_commands(paths, tmp, oiiotool)
        timings = H.alternate(cmds, repeat, lambda m: say(f"deep: {m}"))
        ref = read_layer(str(tmp / "oiio-deep.exr")) if oiiotool and (tmp / "oiio-deep.exr").exists() else None
        rows += process_rows("deep", f"{DEEP_SCENE} (processes)", cmds, timings, H.IO_FLOOR, tmp, ref,
                             "oiiotool --deepmerge --flatten RGBA")
    cmds = H.startup_commands(oiiotool)
    timings = H.alternate(cmds, repeat, lambda m: say(f"start-up: {m}"))
    rows += process_rows("start-up", "start-up", cmds, timings, "start-up: rgbaz --version", tmp, None, "")
    return rows


IO_FLOOR_NOTE = ("I/O floor (python, rgbaz.io): a Python process that reads every input with rgbaz.io and "
                 "writes one image (the first flat input; for deep inputs, the first input's front samples "
                 "as a flat image). I/O floor (oiiotool IN -o OUT): oiiotool reading the first input only and "
                 "writing it, the cheapest oiiotool process that touches the data.")


def extra(deep: bool = True, processes: bool = True):
    """The :func:`rgbaz.apps.bench.run_bench` ``extra`` that adds the deep and whole-process rows."""

    def run(scenes: list[Path], repeat: int, say) -> Extra:
        oiiotool, oiio_desc = H.find_oiiotool()
        more = Extra(settings={"oiiotool": oiio_desc}, baselines=dict(DEEP_BASELINE), sections=process_sections)
        deep_dir = H.find_deep_dir() if deep else None
        with tempfile.TemporaryDirectory(prefix="rgbaz-bench-") as tmpdir:
            tmp = Path(tmpdir)
            if deep_dir is not None:
                more.rows += deep_rows(deep_dir, repeat, oiiotool, tmp, say)
            if processes:
                more.rows += whole_process_rows(scenes, deep_dir, repeat, oiiotool, tmp, say)
                if not oiiotool:
                    more.notes.append("oiiotool is not on PATH: no side-by-side timings")
                more.notes.append(IO_FLOOR_NOTE)
        if deep and deep_dir is None:
            more.notes.append(f"skipped deep: {', '.join(H.DEEP_FILES)} not found in {H.exr_images_dir()}")
        return more

    return run


def process_sections(rows: list[Row], result: dict) -> list[str]:
    """bench.md's "whole processes" section: a table per group, ratios to its named baseline."""
    proc = [r for r in rows if B.is_whole_process(r)]
    if not proc:
        return []
    parts = ["## Whole processes, side by side", "",
             "Each command runs as its own process; rounds alternate the commands (one warm-up round "
             "first).  Ratios are to the baseline named per group.  oiiotool: "
             f"{result['settings'].get('oiiotool')}.", ""]
    for scene in dict.fromkeys(r.scene for r in proc):
        grp = [r for r in proc if r.scene == scene]
        parts += [f"### {scene} (baseline: {grp[0].baseline})", "", B.table(grp), ""]
    return parts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--layers", metavar="DIR",
                    help="scene folders with scene.json, layers and truth.exr, or one such folder "
                         "(default: sample_layers/)")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs of each method after one warm-up (default 5)")
    ap.add_argument("--out", metavar="DIR", help="write bench.json, bench.csv, bench.md and bench.png here")
    ap.add_argument("--baseline", metavar="METHOD", help="take ratios against this method where a scene has it")
    ap.add_argument("--no-deep", action="store_true", help="leave out the deep sample images")
    ap.add_argument("--no-processes", action="store_true",
                    help="leave out the whole-process timings next to oiiotool and the I/O floor")
    ap.add_argument("--threads", type=int, default=0, help="numba and I/O threads (0 = all cores)")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    args = ap.parse_args(argv)
    if args.threads:
        # before numba is imported (the kernels are imported lazily); child processes inherit it
        os.environ["NUMBA_NUM_THREADS"] = str(args.threads)
    from rgbaz.core.errors import RgbazError
    from rgbaz.core.threads import configure_threads

    configure_threads(args.threads or None)

    def progress(msg):
        if not args.quiet:
            print(f"bench: {msg}", file=sys.stderr, flush=True)

    command = "python benchmarks/speed_error.py " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    try:
        result = B.run_bench(args.layers, repeat=args.repeat, baseline=args.baseline, out=args.out,
                             progress=progress, command=command,
                             extra=extra(deep=not args.no_deep, processes=not args.no_processes))
    except RgbazError as e:
        print(f"speed_error.py: error: {e}", file=sys.stderr)
        return e.exit_code
    print(B.summary_table(result))
    for note in result["notes"]:
        print(f"note: {note}")
    for path in result.get("files", []):
        progress(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
