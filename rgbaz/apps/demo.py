"""``make demo``: run rgbaz on every scene in ``sample_layers/`` as a user would.

For each scene folder with a ``scene.json`` it prints the rgbaz command it
runs, runs it (the installed ``rgbaz`` command, in a subprocess), writes the
composite and a PNG preview of it and of the ground truth into the output
folder, and measures the composite against ``truth.exr`` with ``rgbaz diff``.

    python -m rgbaz.apps.demo sample_layers demo
"""
from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path


def _rgbaz() -> list[str]:
    exe = Path(sys.executable).with_name("rgbaz")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "rgbaz.cli.main"]


def rgba_rmse(diff_json: dict) -> float | None:
    """RMSE over the R, G, B, A channels together, from ``rgbaz diff --json``."""
    ch = diff_json.get("channels", {})
    vals = [ch[c]["rmse"] for c in "RGBA" if c in ch and ch[c].get("rmse") is not None]
    return (sum(v * v for v in vals) / len(vals)) ** 0.5 if vals else None


def scene_commands(scene: Path, scene_json: dict, out: Path) -> list[tuple[str, list[str], Path]]:
    """(label, rgbaz arguments, output file) for the jobs that make sense for one scene."""
    name = scene.name
    op = scene_json.get("operator")
    layers = [str(scene / f) for f in scene_json.get("layers", [])]
    jobs = []
    if op == "comp":
        jobs.append(("comp", ["comp", *layers], out / f"{name}.comp.exr"))
        jobs.append(("zmin", ["zmin", *layers], out / f"{name}.zmin.exr"))
    elif op == "over":
        jobs.append(("over", ["over", *layers], out / f"{name}.over.exr"))
        jobs.append(("comp", ["comp", *layers], out / f"{name}.comp.exr"))
    elif op == "blur":
        subs = [str(scene / s["file"]) for s in scene_json.get("subframes", [])]
        static = scene_json.get("static")
        args = ["blur", *subs]
        if static:
            args += ["--static", str(scene / static)]
        jobs.append((f"blur {len(subs)} sub-frames", args, out / f"{name}.blur.exr"))
    elif op == "shadow":
        light = scene_json["light"]
        args = ["shadow", str(scene / scene_json["caster"]),
                "--light-dir", ",".join(f"{v:.9g}" for v in light["direction"]),
                "--opacity", str(scene_json.get("shadow_opacity", 0.7)),
                "--onto", str(scene / scene_json["receiver"])]
        jobs.append(("shadow (mirror thickness)", args, out / f"{name}.shadow.exr"))
        if scene_json.get("light_view"):
            jobs.append(("shadow (light view)", args + ["--light-view", str(scene / scene_json["light_view"])],
                         out / f"{name}.shadow-lightview.exr"))
    elif op == "card" and (scene / "cards.json").exists():
        # the camera comes from the truth's header, as it would from a rendered layer's
        cards = out / f"{name}.cards.exr"
        like = str(scene / scene_json.get("truth", "truth.exr"))
        jobs.append(("cards" if not layers else "cards (alone)", ["cards", str(scene / "cards.json"),
                                                                    "--like", like], cards))
        if layers:
            jobs.append(("comp cards + rendered layers", ["comp", str(cards), *layers], out / f"{name}.comp.exr"))
    return jobs


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    samples = Path(argv[0] if argv else "sample_layers")
    out = Path(argv[1] if len(argv) > 1 else "demo")
    out.mkdir(parents=True, exist_ok=True)
    from ..io.exr import read_layer, write_preview

    rows = []
    failures = 0
    for scene in sorted(p for p in samples.iterdir() if (p / "scene.json").exists()):
        meta = json.loads((scene / "scene.json").read_text())
        truth = scene / meta.get("truth", "truth.exr")
        if truth.exists():
            write_preview(read_layer(str(truth)), str(out / f"{scene.name}.truth.png"))
        for label, args, target in scene_commands(scene, meta, out):
            cmd = _rgbaz() + args + ["-o", str(target)]
            print("$ rgbaz " + " ".join(shlex.quote(a) for a in args + ["-o", str(target)]), flush=True)
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True)
            seconds = time.perf_counter() - t0
            if proc.stderr.strip():
                print(proc.stderr.strip(), file=sys.stderr)
            if proc.returncode != 0:
                failures += 1
                rows.append((scene.name, label, seconds, "failed"))
                continue
            write_preview(read_layer(str(target)), str(target.with_suffix(".png")))
            rmse = None
            if truth.exists():
                d = subprocess.run(_rgbaz() + ["diff", str(target), str(truth), "--json"],
                                   capture_output=True, text=True)
                if d.returncode in (0, 1) and d.stdout.strip():
                    rmse = rgba_rmse(json.loads(d.stdout))
            rows.append((scene.name, label, seconds, f"{rmse:.5f}" if rmse is not None else
                         "-" if not truth.exists() else "no diff"))
    print()
    print(f"{'scene':26s} {'job':28s} {'seconds':>8s} {'RMSE vs truth':>14s}")
    for scene, label, seconds, rmse in rows:  # "-": the scene has no truth image (the strobing scenes)
        print(f"{scene:26s} {label:28s} {seconds:8.2f} {rmse:>14s}")
    print(f"\noutputs and PNG previews in {out}{os.sep}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
