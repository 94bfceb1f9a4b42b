#!/usr/bin/env python3
"""Speed of billboard cards (issue 15): many cards of 256 x 256 textures on a 2K frame.

    python benchmarks/cards.py --out DIR [--repeat 3] [--quick]

Generated on the fly (fixed formulas, a fixed seed): eight 256 x 256 tree
sprites (8-bit PNG, soft alpha edges, leafy detail), a 2048 x 1080 reference
layer with a perspective camera, and forests of N cylindrical cards standing
on their bases at depths 10..60, each sized to be about S pixels tall on
screen.  Timed:

* ``render``: the library call (``rgbaz.ops.cards.render_cards``, textures
  already read), flat and deep, median of the repeats after a warm-up;
* ``command``: the whole ``rgbaz cards LIST --like REF -o OUT`` process
  (start-up, reading the PNGs, rendering, writing a half ZIP EXR), median.

Growth is reported with the number of cards (at S = 64) and with their
screen size (at N = 1000); ``fragments`` is the number of (card, pixel)
pairs the cards cover, the work the kernel does.  The target: 1000 cards
in at most 2 s.  Prints a markdown table and writes ``DIR/cards.md`` and
``DIR/cards.json``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run from a checkout without installing

W, H = 2048, 1080
FOV = 50.0
TEXTURES = 8
TEX = 256
COUNTS = (100, 300, 1000, 3000)
SIZES = (16, 32, 64, 128)
TARGET_CARDS, TARGET_SIZE, TARGET_SECONDS = 1000, 64, 2.0


def say(msg: str) -> None:
    print(f"bench: {msg}", file=sys.stderr, flush=True)


def tree_sprite(k: int) -> np.ndarray:
    """8-bit straight RGBA: a trunk and a crown of discs, leafy noise inside, soft edges."""
    rng = np.random.default_rng(100 + k)
    y, x = np.mgrid[0:TEX, 0:TEX] + 0.5
    s, t = x / TEX, y / TEX
    trunk = np.clip((0.05 + 0.03 * t - np.abs(s - 0.5)) * TEX / 1.5, 0, 1) * (t > 0.5)
    crown = np.zeros((TEX, TEX))
    for _ in range(7):
        cx, cy, r = rng.uniform(0.3, 0.7), rng.uniform(0.15, 0.55), rng.uniform(0.12, 0.22)
        crown = np.maximum(crown, np.clip((r - np.hypot(s - cx, t - cy)) * TEX / 2.0, 0, 1))
    leaves = rng.random((TEX // 4, TEX // 4)).repeat(4, 0).repeat(4, 1)
    crown *= 0.75 + 0.25 * leaves
    a = np.maximum(crown, trunk)
    g = 0.35 + 0.35 * leaves
    rgb = np.where((crown >= trunk)[..., None], np.stack([0.2 * g, g, 0.15 * g], -1),
                   np.stack([0.45 + 0 * s, 0.3 + 0 * s, 0.15 + 0 * s], -1))
    return np.clip(np.round(np.concatenate([rgb, a[..., None]], -1) * 255), 0, 255).astype(np.uint8)


def write_png(path: Path, rgba8: np.ndarray) -> None:
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(rgba8.shape[1], rgba8.shape[0], 4, "uint8")
    spec.attribute("oiio:UnassociatedAlpha", 1)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    out.write_image(rgba8)
    out.close()


def setup(out: Path):
    from rgbaz.core.camera import Camera
    from rgbaz.io.exr import write_layer
    from rgbaz.core.model import Layer, Window

    (out / "textures").mkdir(parents=True, exist_ok=True)
    for k in range(TEXTURES):
        p = out / "textures" / f"tree{k}.png"
        if not p.exists():
            write_png(p, tree_sprite(k))
    pos, target = np.array([0.0, 3.0, -2.0]), np.array([0.0, 1.5, 30.0])
    f = (target - pos) / np.linalg.norm(target - pos)
    r = np.cross([0.0, 1.0, 0.0], f)
    r /= np.linalg.norm(r)
    u = np.cross(f, r)
    w2c = np.eye(4)
    w2c[:3, :3] = np.stack([r, u, f], axis=1)
    w2c[3, :3] = -pos @ w2c[:3, :3]
    display = Window(0, 0, W - 1, H - 1)
    cam = Camera.from_fov(FOV, w2c, display)
    one = Window(0, 0, 0, 0)
    ref = out / "reference.exr"
    write_layer(Layer(np.zeros((1, 1, 4), np.float16), np.full((1, 1), np.inf, np.float32), one, display,
                      attributes={"worldToCamera": cam.world_to_camera, "worldToNDC": cam.world_to_ndc}),
                str(ref))
    return cam, ref


def forest(cam, n: int, size_px: float, seed: int = 7) -> list:
    """n cards whose height is about size_px pixels, spread over the frame at depths 10..60."""
    rng = np.random.default_rng(seed)
    tx = math.tan(math.radians(FOV) / 2)
    cards = []
    c2w = cam.camera_to_world
    for i in range(n):
        z = rng.uniform(10.0, 60.0)
        sx, sy = rng.uniform(-1, 1), rng.uniform(-1, 0.9)
        p_cam = np.array([sx * tx * z, sy * tx * z * H / W, z])
        height = size_px * 2 * tx * z / W
        base = p_cam @ c2w[:3, :3] + c2w[3, :3] - np.array([0.0, height / 2, 0.0])
        cards.append({"image": f"textures/tree{i % TEXTURES}.png", "at": [round(float(v), 6) for v in base],
                      "size": round(float(height), 6), "anchor": "bottom", "facing": "cylindrical"})
    return cards


def median_time(fn, repeat: int) -> tuple[float, float]:
    """Median wall and CPU seconds of ``fn`` (CPU: this process's threads and its children), after a
    warm-up.  On a shared machine the CPU time is the steadier measure of the work."""
    import resource

    def cpu():
        me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime

    fn()
    walls, cpus = [], []
    for _ in range(repeat):
        c0, t0 = cpu(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(cpu() - c0)
    return float(np.median(walls)), float(np.median(cpus))


def rgbaz_cmd() -> list:
    exe = Path(sys.executable).with_name("rgbaz")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "rgbaz.cli.main"]


def run(out: Path, repeat: int, quick: bool) -> list:
    from rgbaz.ops import cards as C

    cam, ref_path = setup(out)
    ref = C.read_reference(str(ref_path))
    textures = C.TextureCache()
    cases = [(n, 64) for n in COUNTS] + [(TARGET_CARDS, s) for s in SIZES if s != 64] + [(100, 256)]
    if quick:
        cases = [(100, 64), (TARGET_CARDS, TARGET_SIZE)]
    rows = []
    for n, size in cases:
        lst = out / f"forest_{n}_{size}.json"
        lst.write_text(json.dumps({"cards": forest(cam, n, size)}))
        specs = C.read_card_list(str(lst))
        say(f"{n} cards of ~{size} px")
        t_flat, c_flat = median_time(lambda s=specs: C.render_cards(s, ref, textures=textures), repeat)
        deep = C.render_cards(specs, ref, textures=textures, deep=True)
        t_deep, c_deep = median_time(lambda s=specs: C.render_cards(s, ref, textures=textures, deep=True),
                                     repeat)
        frags = int(deep.total_samples)
        row = {"cards": n, "size_px": size, "fragments": frags, "render_flat_s": t_flat,
               "render_flat_cpu_s": c_flat, "render_deep_s": t_deep, "render_deep_cpu_s": c_deep,
               "cpu_ns_per_fragment": 1e9 * c_flat / max(frags, 1)}
        if (n, size) == (TARGET_CARDS, TARGET_SIZE) or (quick and n == TARGET_CARDS):
            cmd = rgbaz_cmd() + ["cards", str(lst), "--like", str(ref_path), "-o", str(out / "forest.exr")]
            row["command_s"], row["command_cpu_s"] = median_time(lambda c=cmd: subprocess.run(c, check=True),
                                                                 repeat)
            cmdd = cmd[:-1] + [str(out / "forest_deep.exr"), "--deep"]
            row["command_deep_s"], row["command_deep_cpu_s"] = median_time(
                lambda c=cmdd: subprocess.run(c, check=True), repeat)
        rows.append(row)
    return rows


def table(rows: list) -> str:
    lines = ["| cards | size (px) | fragments | render flat: wall / CPU (s) | render deep: wall / CPU (s) | "
             "CPU ns / fragment | command flat, deep: wall / CPU (s) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        cmd = (f"{r['command_s']:.2f} / {r['command_cpu_s']:.2f}, {r['command_deep_s']:.2f} / "
               f"{r['command_deep_cpu_s']:.2f}" if "command_s" in r else "")
        lines.append(f"| {r['cards']} | {r['size_px']} | {r['fragments']:,} | {r['render_flat_s']:.3f} / "
                     f"{r['render_flat_cpu_s']:.3f} | {r['render_deep_s']:.3f} / {r['render_deep_cpu_s']:.3f} | "
                     f"{r['cpu_ns_per_fragment']:.0f} | {cmd} |")
    target = [r for r in rows if "command_s" in r]
    if target:
        t = target[0]
        ok = "met" if t["command_s"] <= TARGET_SECONDS else "missed"
        lines.append("")
        lines.append(f"Target ({TARGET_CARDS} cards of {TEX}x{TEX} textures on a {W}x{H} frame in "
                     f"{TARGET_SECONDS:g} s): whole command {t['command_s']:.2f} s wall "
                     f"({t['command_cpu_s']:.2f} s CPU), render {t['render_flat_s']:.2f} s wall "
                     f"({t['render_flat_cpu_s']:.2f} s CPU): {ok}.")
    try:
        load = os.getloadavg()
        lines.append(f"Load average during the run: {load[0]:.1f} ({os.cpu_count()} cores).")
    except OSError:
        pass
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="bench-out", help="output folder (default: bench-out)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per case (median)")
    ap.add_argument("--quick", action="store_true", help="only 100 cards and the target case")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = run(out, max(1, args.repeat), args.quick)
    md = table(rows)
    (out / "cards.md").write_text(md + "\n")
    (out / "cards.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
