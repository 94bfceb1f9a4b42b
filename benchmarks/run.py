#!/usr/bin/env python3
"""``make bench``: rgbaz's kernels and commands against the memory floor, the I/O floor and oiiotool.

    python benchmarks/run.py --out bench-out [--repeat 5] [--quick] [--sections deep_files,...]

Everything it times is generated on the fly (deterministic: fixed formulas,
a fixed seed) or read from ``../shared/exr-images`` when that is present:

* test layers: two full-frame layers that cross along many lines, ~1% of
  the pixels confused (the depth order changes inside the pixel); layer 0
  is a tilted plane at alpha 0.75, layer 1 a gently rippled surface just
  behind/in front of it (alpha 1).  Written as half RGBA + float Z, ZIP;
* kernels (in-process, layers in memory, median of the repeats after one
  warm-up run) against the **memory floor**: ``numpy.copyto`` of the same
  input bytes into preallocated arrays, at 512x512, 1920x1080 and
  3840x2160;
* whole processes on the 2K ZIP files, alternating round by round (median
  of >= 5): ``rgbaz over/zmin/comp`` vs ``oiiotool --over/--zover`` vs the
  I/O floor (a Python process reading with rgbaz.io and writing one image;
  ``oiiotool IN -o OUT``), with peak memory per command (GNU time %M);
* ``comp --method auto`` against ``zmin`` on the 1%-confused scene (target: within 2x);
* growth with the number of layers (2..63 at 512x512; 63 is rgbaz's limit)
  and with deep samples per pixel (merge+flatten at 512x512);
* batch: 100 ``over`` commands through one ``rgbaz batch`` (and ``-j 2``) against 100
  ``oiiotool --over`` processes, at 8x8 and 512x512 (benchmarks/batch.py);
* deep: ``rgbaz comp Leaves.exr Balls.exr Trunks.exr`` against ``oiiotool
  ... --deepmerge ... --flatten``; the deep writer: ``rgbaz merge`` of the three to a deep file
  against ``oiiotool ... --deepmerge ... -o`` (deep output); and reading ``LeftView/Trunks.exr`` with
  ``rgbaz.io.deep.read_deep`` against ``OpenEXR.File``.

``--sections`` runs some of the sections (kernels, processes, sizes, layer_counts, deep_spp,
deep_files; default all), e.g. ``--sections deep_files --repeat 9`` for the deep comp alone.

Writes ``OUT/benchmarks.md`` (markdown tables) and ``OUT/benchmarks.json``.
Progress goes to stderr.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run from a checkout without installing

import batch as BATCH  # noqa: E402
import harness as H  # noqa: E402
from rgbaz.apps import bench as B  # noqa: E402
from rgbaz.core.model import DeepLayer, Layer, Window  # noqa: E402

SIZES = {"512x512": (512, 512), "2K 1920x1080": (1920, 1080), "4K 3840x2160": (3840, 2160)}
#: up to rgbaz's limit of 63 layers (every N > 2 shares one compiled signature: layers are stacked)
LAYER_COUNTS = (2, 4, 8, 16, 32, 63)
SAMPLES_PER_PIXEL = (1, 2, 4, 8, 16, 32)
#: ripple period of layer 1 (pixels); ~3 / period of the pixels are confused
RIPPLE_PERIOD = 260.0


def say(msg: str) -> None:
    print(f"bench: {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- test data

def crossing_layers(width: int, height: int) -> list[Layer]:
    """Two full-frame layers crossing along lines ~RIPPLE_PERIOD/2 apart (deterministic).

    Layer 0: a plane tilted in depth (1/z affine in screen space), alpha
    0.75, colour gradients.  Layer 1: the same plane with a ripple of
    +-2% in depth along a slanted direction, alpha 1, so the two cross
    wherever the ripple passes zero.  Colours are premultiplied; half.
    """
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    u, v = (x + 0.5) / width, (y + 0.5) / height
    w0 = 1.0 / 6.0 + 0.05 * (u - 0.5) + 0.03 * (v - 0.5)   # 1/z of a plane
    z0 = 1.0 / w0
    phase = 2.0 * np.pi * ((x + 0.5) * math.cos(0.35) + (y + 0.5) * math.sin(0.35)) / RIPPLE_PERIOD
    z1 = z0 * (1.0 + 0.02 * np.sin(phase))
    win = Window(0, 0, width - 1, height - 1)
    layers = []
    for k, (z, alpha) in enumerate(((z0, 0.75), (z1, 1.0))):
        rgba = np.empty((height, width, 4), np.float64)
        rgba[..., 0] = 0.5 + 0.4 * np.sin(7.0 * u + 3.0 * k)
        rgba[..., 1] = 0.5 + 0.4 * np.cos(5.0 * v + 2.0 * k)
        rgba[..., 2] = 0.5 + 0.4 * np.sin(11.0 * (u + v) + k)
        rgba[..., :3] *= alpha
        rgba[..., 3] = alpha
        layers.append(Layer(rgba=rgba.astype(np.float16), z=z.astype(np.float32), data_window=win,
                            display_window=win, channel_types={**{c: "half" for c in "RGBA"}, "Z": "float"},
                            name=f"layer{k}"))
    return layers


def many_layers(n: int, width: int, height: int, seed: int = 7) -> list[Layer]:
    """``n`` tilted translucent (alpha 0.5) planes 1 apart in depth, each tilted by up to +-0.75
    across the frame, so each crosses its neighbours along lines (a few layers overlap in any pixel)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    u, v = (x + 0.5) / width - 0.5, (y + 0.5) / height - 0.5
    win = Window(0, 0, width - 1, height - 1)
    out = []
    for k in range(n):
        gx, gy = rng.uniform(-1.0, 1.0, 2) * 1.5  # +-0.75 in depth across the frame: neighbours cross
        z = 10.0 + k + gx * u + gy * v
        z = np.maximum(z, 0.5)
        col = rng.uniform(0.1, 0.9, 3)
        rgba = np.empty((height, width, 4), np.float32)
        rgba[..., :3] = col * 0.5
        rgba[..., 3] = 0.5
        out.append(Layer(rgba=rgba.astype(np.float16), z=z.astype(np.float32), data_window=win,
                         display_window=win, name=f"plane{k}"))
    return out


def deep_layer(width: int, height: int, spp: int, seed: int) -> DeepLayer:
    """A deep layer with ``spp`` unsorted point samples per pixel, alpha 0.2 each."""
    rng = np.random.default_rng(seed)
    n = width * height * spp
    offsets = np.arange(0, n + 1, spp, dtype=np.int64)
    z = rng.uniform(1.0, 100.0, n).astype(np.float32)
    rgba = np.empty((n, 4), np.float32)
    rgba[:, :3] = rng.uniform(0.0, 0.2, (n, 3))
    rgba[:, 3] = 0.2
    win = Window(0, 0, width - 1, height - 1)
    return DeepLayer(offsets=offsets, rgba=rgba, z=z, zback=z.copy(), data_window=win, display_window=win,
                     has_zback=False, name=f"deep{seed}")


# --------------------------------------------------------------------------- measuring

def timed(fn, repeat: int) -> dict:
    secs, _ = B.time_call(fn, repeat)
    med, lo, hi = B.median_min_max(secs)
    return dict(median_s=med, min_s=lo, max_s=hi, seconds=secs)


def memory_floor(arrays, repeat: int) -> dict:
    """``numpy.copyto`` of every array into a preallocated twin: the cost of touching the bytes once."""
    dsts = [np.empty_like(a) for a in arrays]

    def copy():
        for d, a in zip(dsts, arrays, strict=True):
            np.copyto(d, a)
    r = timed(copy, repeat)
    r["bytes"] = int(sum(a.nbytes for a in arrays))
    return r


def kernel_jobs(layers: list[Layer]):
    """(name, callable, input arrays) for each kernel on these two layers."""
    from rgbaz.kernels.blur import accumulate_half
    from rgbaz.kernels.half import HALF_TO_FLOAT
    from rgbaz.ops.composite import comp, over, zmin
    from rgbaz.ops.deep import from_flat, merge_flatten

    arrays = [a for layer in layers for a in (layer.rgba, layer.z)]
    h, w = layers[0].shape
    acc = np.zeros((h, w, 4), np.float64)
    zacc = np.full((h, w), np.inf, np.float32)
    missing = np.zeros((h, w), np.float64)
    bits = np.ascontiguousarray(layers[0].rgba).view(np.uint16)
    z0 = layers[0].z
    nan_rows = np.zeros(h, np.int64)
    s_rgba, s_z = np.zeros((1, 1, 4), np.float32), np.full((1, 1), np.inf, np.float32)
    deeps = [from_flat(layer) for layer in layers]
    deep_arrays = [a for d in deeps for a in (d.offsets, d.rgba, d.z, d.zback)]

    def accumulate():
        accumulate_half(acc, zacc, missing, bits, HALF_TO_FLOAT, z0, True, 0.25, 0, 0, False, s_rgba, s_z,
                        nan_rows)

    return [
        ("over", lambda: over(layers), arrays),
        ("zmin", lambda: zmin(layers), arrays),
        ("comp auto", lambda: comp(layers, method="auto"), arrays),
        ("comp analytic", lambda: comp(layers, method="analytic"), arrays),
        ("blur accumulate step (1 half sub-frame into float64)", accumulate, [layers[0].rgba, z0]),
        ("deep merge+flatten (2 x 1 sample/pixel)", lambda: merge_flatten(deeps), deep_arrays),
    ] + [(f"{name} [{AOT_LABEL}]", aot(fn), arr) for name, fn, arr in (
        ("over", lambda: over(layers), arrays),
        ("zmin", lambda: zmin(layers), arrays),
        ("comp auto", lambda: comp(layers, method="auto"), arrays),
        ("deep merge+flatten (2 x 1 sample/pixel)", lambda: merge_flatten(deeps), deep_arrays),
    ) if aot_built()]


#: how the kernel table names the ahead-of-time copies that commands use (rgbaz.kernels.aot)
AOT_LABEL = "ahead-of-time copy, as commands run it"


def aot_built() -> bool:
    from rgbaz.kernels import aot as A
    return bool(A._load())


def aot(fn):
    """``fn`` run with the ahead-of-time kernels (RGBAZ_KERNELS=aot) although numba is loaded here."""
    def run():
        old = os.environ.get("RGBAZ_KERNELS")
        os.environ["RGBAZ_KERNELS"] = "aot"
        try:
            return fn()
        finally:
            if old is None:
                del os.environ["RGBAZ_KERNELS"]
            else:
                os.environ["RGBAZ_KERNELS"] = old
    return run


def confused_fraction(layers: list[Layer]) -> float:
    from rgbaz.ops.composite import comp

    _, cov = comp(layers, method="auto", with_coverage=True)
    return float(cov.confused.mean())


# --------------------------------------------------------------------------- sections

def section_kernels(repeat: int, quick: bool) -> list[dict]:
    rows = []
    for label, (w, h) in SIZES.items():
        if quick and w > 2000:
            continue
        reps = max(3, repeat - 2) if w > 2000 else repeat
        say(f"kernels at {label}: generating layers")
        layers = crossing_layers(w, h)
        for name, fn, arrays in kernel_jobs(layers):
            say(f"kernels at {label}: {name}")
            k = timed(fn, reps)
            f = memory_floor(arrays, reps)
            rows.append(dict(size=label, kernel=name, **{f"kernel_{a}": b for a, b in k.items()},
                             floor_median_s=f["median_s"], floor_bytes=f["bytes"],
                             ratio=k["median_s"] / f["median_s"],
                             mpix_per_s=w * h / k["median_s"] / 1e6, repeats=reps))
        del layers
    return rows


def section_processes(tmp: Path, repeat: int, oiiotool) -> tuple[list[dict], dict]:
    from rgbaz.io.exr import write_layer

    say("processes: writing 2K half RGBA + float Z ZIP layers")
    layers = crossing_layers(1920, 1080)
    files = []
    for k, layer in enumerate(layers):
        p = tmp / f"layer{k}.exr"
        write_layer(layer, str(p), compression="zip")
        files.append(str(p))
    facts = dict(confused_fraction=confused_fraction(layers), files=[os.path.getsize(f) for f in files])
    cmds = H.flat_process_commands(files, tmp, oiiotool)
    cmds["rgbaz comp --method analytic"] = H.rgbaz_command() + ["comp", *files, "--method", "analytic",
                                                                "-o", str(tmp / "rgbaz-comp-analytic.exr")]
    timings = H.alternate(cmds, repeat, lambda m: say(f"processes 2K: {m}"))
    return _process_table(cmds, timings), facts


#: image sizes of the start-up section (the 2K case is the processes section)
SMALL_SIZES = {"8x8": (8, 8), "512x512": (512, 512), "1024x1024": (1024, 1024)}


def section_sizes(tmp: Path, repeat: int, oiiotool) -> list[dict]:
    """rgbaz over vs oiiotool --over as whole processes on small frames, where start-up decides;
    plus the start-up commands alone (``rgbaz --version``, the kernel imports, ``oiiotool --version``)."""
    from rgbaz.io.exr import write_layer

    rows = []
    for label, (w, h) in SMALL_SIZES.items():
        files = []
        for k, layer in enumerate(crossing_layers(w, h)):
            files.append(str(tmp / f"small{label}_{k}.exr"))
            write_layer(layer, files[-1], compression="zip")
        cmds = {"rgbaz over": H.rgbaz_command() + ["over", *files, "-o", str(tmp / "small-rgbaz.exr")]}
        if oiiotool:
            cmds["oiiotool --over"] = [oiiotool, *files, "--over", "-o", str(tmp / "small-oiio.exr")]
        timings = H.alternate(cmds, repeat, lambda m, label=label: say(f"sizes {label}: {m}"))
        base = B.median_min_max(timings["oiiotool --over"]["seconds"])[0] if oiiotool else None
        for name in cmds:
            med, lo, hi = B.median_min_max(timings[name]["seconds"])
            rows.append(dict(size=label, command=name, median_s=med, min_s=lo, max_s=hi,
                             vs_oiiotool=med / base if base else None))
    start = H.startup_commands(oiiotool)
    timings = H.alternate(start, repeat, lambda m: say(f"start-up: {m}"))
    for name in start:
        med, lo, hi = B.median_min_max(timings[name]["seconds"])
        rows.append(dict(size="-", command=name, median_s=med, min_s=lo, max_s=hi, vs_oiiotool=None))
    return rows


def _process_table(cmds: dict, timings: dict) -> list[dict]:
    floor = B.median_min_max(timings[H.IO_FLOOR]["seconds"])[0]
    out = []
    for label in cmds:
        med, lo, hi = B.median_min_max(timings[label]["seconds"])
        eq = H.OIIOTOOL_EQUIVALENT.get(label)
        if label == "rgbaz comp --method analytic":
            eq = "oiiotool --zover"
        eq_med = B.median_min_max(timings[eq]["seconds"])[0] if eq in timings else None
        out.append(dict(command=label, median_s=med, min_s=lo, max_s=hi, runs=len(timings[label]["seconds"]),
                        vs_io_floor=med / floor, vs_oiiotool=(med / eq_med) if eq_med else None,
                        oiiotool_equivalent=eq if eq_med else None, peak_rss_mb=timings[label]["peak_rss_mb"]))
    return out


def section_layer_counts(repeat: int, quick: bool) -> list[dict]:
    """over / zmin / comp auto with 2..63 layers at 512x512 (numba's kernels and the ahead-of-time
    copies that commands run); the first call's time is kept apart.

    numba compiles the flat kernels once per number of layers (the layers
    are a tuple of arrays, typed by its length) and caches the result on
    disk, so the first call at a new count is compile time (or a cache load).
    """
    from rgbaz.ops.composite import comp, over, zmin

    rows = []
    counts = LAYER_COUNTS if not quick else LAYER_COUNTS[:3]
    for n in counts:
        layers = many_layers(n, 512, 512)
        jobs = [("over", lambda layers=layers: over(layers)), ("zmin", lambda layers=layers: zmin(layers)),
                ("comp auto", lambda layers=layers: comp(layers, method="auto"))]
        if aot_built():
            jobs += [(f"{name} [ahead of time]", aot(fn)) for name, fn in jobs]
        for name, fn in jobs:
            say(f"layers: {n} layers, {name}")
            t0 = time.perf_counter()
            fn()
            first = time.perf_counter() - t0
            secs, _ = B.time_call(fn, max(3, repeat - 2), warmup=False)
            med, lo, hi = B.median_min_max(secs)
            rows.append(dict(layers=n, op=name, first_call_s=first, median_s=med, min_s=lo, max_s=hi,
                             per_layer_ms=1e3 * med / n))
    return rows


def section_deep_spp(repeat: int, quick: bool) -> list[dict]:
    from rgbaz.ops.deep import merge_flatten

    rows = []
    for spp in (SAMPLES_PER_PIXEL if not quick else SAMPLES_PER_PIXEL[:4]):
        say(f"deep samples: {spp} per pixel per input")
        inputs = [deep_layer(512, 512, spp, seed) for seed in (1, 2)]
        total = sum(d.total_samples for d in inputs)
        r = timed(lambda inputs=inputs: merge_flatten(inputs), max(3, repeat - 2))
        rows.append(dict(samples_per_pixel=2 * spp, total_samples=total, median_s=r["median_s"], min_s=r["min_s"],
                         max_s=r["max_s"], ns_per_sample=1e9 * r["median_s"] / total))
    return rows


def section_deep_files(tmp: Path, repeat: int, oiiotool) -> dict:
    out = {}
    deep_dir = H.find_deep_dir()
    if deep_dir is not None:
        paths = [str(deep_dir / f) for f in H.DEEP_FILES]
        cmds = H.deep_process_commands(paths, tmp, oiiotool) | H.deep_writer_commands(paths, tmp, oiiotool)
        timings = H.alternate(cmds, repeat, lambda m: say(f"deep processes: {m}"))
        out["processes"] = _process_table(cmds, timings)
        if oiiotool and (tmp / "oiio-deep.exr").exists():
            from rgbaz.io.exr import read_layer
            e = B.error_stats(read_layer(str(tmp / "rgbaz-deep.exr")), read_layer(str(tmp / "oiio-deep.exr")))
            out["rgbaz_vs_oiiotool_rmse"] = e["rmse"]
            out["rgbaz_vs_oiiotool_max"] = e["max_abs"]
    trunks = H.exr_images_dir() / "v2" / "LeftView" / "Trunks.exr"
    if trunks.is_file() and trunks.stat().st_size:
        import OpenEXR

        from rgbaz.io.deep import read_deep
        from rgbaz.core.threads import configure_threads

        threads = configure_threads()
        say("deep read: rgbaz.io.deep.read_deep vs OpenEXR.File")
        reads = {}
        for _ in range(max(5, repeat)):  # alternate the two readers
            for name, fn in (("rgbaz.io.deep.read_deep", lambda: read_deep(str(trunks))),
                             ("OpenEXR.File", lambda: OpenEXR.File(str(trunks)))):
                if name not in reads:
                    fn()  # warm-up (JIT cache, file cache)
                    reads[name] = []
                t0 = time.perf_counter()
                fn()
                reads[name].append(time.perf_counter() - t0)
        d = read_deep(str(trunks))
        base = B.median_min_max(reads["OpenEXR.File"])[0]
        out["read"] = [dict(reader=k, median_s=B.median_min_max(v)[0], min_s=min(v), max_s=max(v),
                            vs_openexr=B.median_min_max(v)[0] / base) for k, v in reads.items()]
        out["read_file"] = dict(path=str(trunks), samples=d.total_samples, size=list(reversed(d.shape)),
                                io_threads=threads)
    return out


# --------------------------------------------------------------------------- report

def md_table(rows: list[dict], cols: list[tuple[str, str, str]]) -> str:
    """Markdown table; cols are (key, heading, format)."""
    def cell(v, fmt):
        if v is None:
            return "-"
        return format(v, fmt) if fmt else str(v)
    head = [h for _, h, _ in cols]
    body = [[cell(r.get(k), f) for k, _, f in cols] for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]

    def line(cs):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cs, widths, strict=True)) + " |"

    return "\n".join([line(head), "|" + "|".join("-" * (w + 2) for w in widths) + "|"] + [line(b) for b in body])


def report(res: dict) -> str:
    m = res["machine"]
    out = ["# rgbaz benchmarks", "",
           f"Machine: {m['nproc']} CPUs ({m['cpu']}); numba {m.get('numba')} with {m.get('numba_threads')} threads "
           f"({m.get('numba_threading_layer')}); OpenImageIO {m.get('openimageio')}; numpy {m['numpy']}; "
           f"Python {m['python']}.  oiiotool: {res['oiiotool']}.  Command: `{res['command']}`; "
           f"total {res['elapsed_s']:.0f} s.  Times are medians (min-max) after one warm-up run; "
           "the machine may be shared, so read the ratios.", ""]
    if res["kernels"] and res["processes"]:
        out += ["## Kernels against the memory floor", "",
                "In-process, inputs in memory. Floor: `numpy.copyto` of the same input bytes. "
                "Layers: two full-frame layers crossing along many lines (half RGBA + float32 Z), "
                f"{100 * res['facts']['confused_fraction']:.2f}% confused pixels.", "",
                md_table(res["kernels"], [("size", "size", ""), ("kernel", "kernel", ""),
                                          ("kernel_median_s", "median s", ".4f"), ("kernel_min_s", "min s", ".4f"),
                                          ("kernel_max_s", "max s", ".4f"), ("floor_median_s", "floor s", ".5f"),
                                          ("ratio", "kernel/floor", ".1f"), ("mpix_per_s", "Mpixel/s", ".0f")]), ""]
        auto = {r["size"]: r for r in res["kernels"] if r["kernel"] == "comp auto"}
        zm = {r["size"]: r for r in res["kernels"] if r["kernel"] == "zmin"}
        lines = [f"- {s}: comp auto / zmin = {auto[s]['kernel_median_s'] / zm[s]['kernel_median_s']:.2f}x"
                 for s in auto if s in zm]
        proc = {r["command"]: r for r in res["processes"]}
        if "rgbaz comp" in proc and "rgbaz zmin" in proc:
            lines.append(f"- whole process on the 2K ZIP files: rgbaz comp / rgbaz zmin = "
                         f"{proc['rgbaz comp']['median_s'] / proc['rgbaz zmin']['median_s']:.2f}x")
        out += ["## comp --method auto against zmin (target: within 2x)", "",
                f"{100 * res['facts']['confused_fraction']:.2f}% of the pixels are confused.", ""] + lines + [""]
        out += ["## Whole processes on 2K (1920x1080) half RGBA + float Z ZIP layers", "",
                "Each command is its own process; the commands alternate round by round (one warm-up round). "
                "I/O floor (python, rgbaz.io): a Python process reading both inputs with rgbaz.io and writing the "
                "first; I/O floor (oiiotool IN -o OUT): oiiotool reading one input and writing it. "
                "rgbaz comp's oiiotool equivalent is --zover (oiiotool has no coverage composite). "
                "Peak memory: GNU time %M of each process.", "",
                md_table(res["processes"], [("command", "command", ""), ("median_s", "median s", ".3f"),
                                            ("min_s", "min s", ".3f"), ("max_s", "max s", ".3f"),
                                            ("vs_io_floor", "vs I/O floor", ".2f"),
                                            ("vs_oiiotool", "vs oiiotool", ".2f"),
                                            ("peak_rss_mb", "peak MB", ".0f")]), ""]
    if res.get("sizes"):
        out += ["## Whole processes on small frames, and start-up alone", "",
                "rgbaz over and oiiotool --over on two half RGBA + float Z ZIP layers of each size, alternating "
                "(one warm-up round); then the start-up commands alone: `rgbaz --version` (Python, click, "
                "the kernel check), importing numba's kernels, importing the ahead-of-time kernels, "
                "`oiiotool --version`.", "",
                md_table(res["sizes"], [("size", "size", ""), ("command", "command", ""),
                                        ("median_s", "median s", ".3f"), ("min_s", "min s", ".3f"),
                                        ("max_s", "max s", ".3f"), ("vs_oiiotool", "vs oiiotool", ".2f")]), ""]
    if res["layer_counts"]:
        out += ["## Growth with the number of layers (512x512, translucent crossing planes)", "",
                "First call: the first call at that layer count (the kernels for N > 2 layers share one "
                "compiled signature, loaded from numba's on-disk cache); the median is of the calls after it.",
                "",
                md_table(res["layer_counts"], [("layers", "layers", ""), ("op", "op", ""),
                                               ("first_call_s", "first call s", ".3f"),
                                               ("median_s", "median s", ".4f"), ("min_s", "min s", ".4f"),
                                               ("max_s", "max s", ".4f"), ("per_layer_ms", "ms per layer", ".2f")]), ""]
    if res["deep_spp"]:
        out += ["## Growth with deep samples per pixel (merge+flatten of two 512x512 deep inputs)", "",
                "Unsorted point samples, alpha 0.2 each; samples per pixel counts both inputs.", "",
                md_table(res["deep_spp"], [("samples_per_pixel", "samples/pixel", ""),
                                           ("total_samples", "samples", ""), ("median_s", "median s", ".4f"),
                                           ("min_s", "min s", ".4f"), ("max_s", "max s", ".4f"),
                                           ("ns_per_sample", "ns/sample", ".1f")]), ""]
    deep = res.get("deep_files", {})
    if deep.get("processes"):
        out += ["## Deep: rgbaz comp Leaves Balls Trunks vs oiiotool --deepmerge --flatten (1024x576); "
                "rgbaz merge (deep output) vs oiiotool --deepmerge", "",
                md_table(deep["processes"], [("command", "command", ""), ("median_s", "median s", ".3f"),
                                             ("min_s", "min s", ".3f"), ("max_s", "max s", ".3f"),
                                             ("vs_io_floor", "vs I/O floor", ".2f"),
                                             ("vs_oiiotool", "vs oiiotool", ".2f"),
                                             ("peak_rss_mb", "peak MB", ".0f")]), ""]
        if "rgbaz_vs_oiiotool_rmse" in deep:
            out += [f"rgbaz's flattened result against oiiotool's: RGBA RMSE "
                    f"{deep['rgbaz_vs_oiiotool_rmse']:.2e}, max {deep['rgbaz_vs_oiiotool_max']:.2e} "
                    "(half output).  The deep I/O floor reads the three deep files and writes the first "
                    "one's front samples as a flat image; oiiotool's floor reads and writes one deep file.", ""]
    if deep.get("read"):
        f = deep["read_file"]
        out += [f"## Deep read: {f['path']} ({f['size'][0]}x{f['size'][1]}, {f['samples']} samples, "
                f"{f['io_threads']} I/O threads)", "",
                "In-process, the two readers alternate. OpenEXR.File gives per-pixel numpy arrays (object "
                "arrays); read_deep gives rgbaz's flat sample layout.", "",
                md_table(deep["read"], [("reader", "reader", ""), ("median_s", "median s", ".4f"),
                                        ("min_s", "min s", ".4f"), ("max_s", "max s", ".4f"),
                                        ("vs_openexr", "vs OpenEXR.File", ".2f")]), ""]
    return "\n".join(out) + "\n"


#: the sections of the run, in order (``--sections`` picks some), and what a skipped one leaves
SECTIONS = ("kernels", "processes", "sizes", "layer_counts", "deep_spp", "deep_files")
SKIPPED = dict(kernels=[], processes=([], {}), sizes=[], layer_counts=[], deep_spp=[], deep_files={})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="bench-out", help="output folder (default bench-out)")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per measurement (>= 5 for processes)")
    ap.add_argument("--quick", action="store_true", help="no 4K, fewer layer counts (a smoke run)")
    ap.add_argument("--threads", type=int, default=0,
                    help="numba threads (the timed rgbaz processes inherit it) and in-process I/O threads "
                         "(0 = all cores)")
    ap.add_argument("--sections", default=",".join(SECTIONS),
                    help=f"the sections to run (default all: {','.join(SECTIONS)})")
    args = ap.parse_args(argv)
    wanted = set(args.sections.split(","))
    if wanted - set(SECTIONS):
        ap.error(f"unknown sections: {', '.join(sorted(wanted - set(SECTIONS)))}")
    if args.threads:
        # before numba is imported (the kernels are imported lazily); child processes inherit it
        os.environ["NUMBA_NUM_THREADS"] = str(args.threads)
        from rgbaz.core.threads import configure_threads
        configure_threads(args.threads)
    repeat = max(1, args.repeat)
    t_start = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    oiiotool, oiio_desc = H.find_oiiotool()
    res = dict(command="python benchmarks/run.py " + " ".join(argv if argv is not None else sys.argv[1:]),
               oiiotool=oiio_desc, repeat=repeat)
    with tempfile.TemporaryDirectory(prefix="rgbaz-benchmarks-") as tmpdir:
        tmp = Path(tmpdir)
        proc_repeat = max(5, repeat) if not args.quick else repeat
        sections = res["section_seconds"] = {}

        def run_section(name, fn, *a):
            if name not in wanted:
                return SKIPPED[name]
            t0 = time.perf_counter()
            value = fn(*a)
            sections[name] = round(time.perf_counter() - t0, 1)
            return value

        res["kernels"] = run_section("kernels", section_kernels, repeat, args.quick)
        res["processes"], res["facts"] = run_section("processes", section_processes, tmp, proc_repeat, oiiotool)
        res["sizes"] = run_section("sizes", section_sizes, tmp, proc_repeat, oiiotool)
        res["layer_counts"] = run_section("layer_counts", section_layer_counts, repeat, args.quick)
        res["deep_spp"] = run_section("deep_spp", section_deep_spp, repeat, args.quick)
        res["deep_files"] = run_section("deep_files", section_deep_files, tmp, proc_repeat, oiiotool)
        # 100 small commands through one `rgbaz batch` against 100 oiiotool processes (benchmarks/batch.py)
        res["batch"] = run_section("batch", BATCH.section_batch, tmp, proc_repeat, oiiotool, 100, say)
    res["machine"] = B.machine()
    res["elapsed_s"] = time.perf_counter() - t_start
    (out / "benchmarks.json").write_text(json.dumps(res, indent=1, default=B.json_default) + "\n")
    text = report(res) + BATCH.report(res["batch"])
    (out / "benchmarks.md").write_text(text)
    print(text)
    say(f"wrote {out / 'benchmarks.md'} and {out / 'benchmarks.json'} in {res['elapsed_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
