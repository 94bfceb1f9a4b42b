"""Speed against error: what ``rgbaz bench`` measures.

Every method rgbaz offers for a job is run on scenes that have a ground
truth (``sample_layers/<scene>/`` with ``scene.json``, the layers and a
supersampled ``truth.exr``), timed in-process and measured against the truth:

* time: each method runs once to warm up (numba kernels load from the
  on-disk cache or compile), then ``repeat`` times; the **median** wall
  clock time is reported with the min and max.  Compositing methods are
  timed with the layers already in memory; blur methods stream their inputs
  from disk (accumulation reads one sub-frame at a time by design), so
  their times include reading (the ``timing`` field says which);
* error: the result against the truth over R, G, B, A with
  :func:`rgbaz.ops.metrics.diff_layers` (what ``rgbaz diff`` computes):
  ``rmse = sqrt(mean over the four channels of each channel's MSE)`` (every
  channel has the same pixels, so this is the RMSE of all RGBA values),
  the same on the scene's ``mask_confused`` / ``mask_moving`` pixels, and
  ``max_abs`` the largest absolute error of any channel;
* ratios: time and RMSE of each method divided by the scene family's
  named **baseline** method (``zmin`` for intersecting layers, ``over`` in
  input order for depth-disjoint layers, 64-sub-frame accumulation for
  motion, the ``mirror`` thickness model for shadows).

Results go to ``bench.json``, ``bench.csv``, ``bench.md`` and, when
matplotlib is installed (the ``bench`` extra), ``bench.png`` (error against
time, both logarithmic, one panel per scene family, the Pareto front --
methods no other method beats on both time and error -- drawn and labelled).

Whole-process timings next to oiiotool and the deep sample images are not
here: they need programs and files that an installed package does not
have, so they live with the benchmarks of the source tree, which add their
rows through :func:`run_bench`'s ``extra``.

>>> median_min_max([3.0, 1.0, 2.0])
(2.0, 1.0, 3.0)
>>> pareto_front([(1.0, 5.0), (2.0, 1.0), (3.0, 2.0)])
[0, 1]
>>> evenly_chosen(64, 4)
[8, 24, 40, 56]
"""
from __future__ import annotations

import csv
import json
import math
import os
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..core.errors import UsageError
from ..ops.metrics import diff_layers
from ..core.model import COLOUR, Layer

#: the method each family's ratios are taken against
BASELINES = {
    "intersecting": "zmin",
    "disjoint": "over (input order)",
    "motion": "accumulate 64",
    "shadow": "shadow mirror",
    "deep": "deep I/O floor",
}
SUBSAMPLE_KS = (2, 4, 8, 16)
#: the scenes whose first two layers also time the deep operations (deep_rows)
DEEP_SCENES = ("translucent", "crossing_planes")
SUBFRAME_COUNTS = (4, 8, 16, 32, 64)
VECTOR_SAMPLES = (4, 8, 16, 32, 64)
#: RMSE below this is drawn at this value on the log axis (exact results)
PLOT_FLOOR = 1e-7


# --------------------------------------------------------------------------- rows

@dataclass
class Row:
    """One method on one scene: timing, error against the truth, ratios to the baseline.

    ``peak_rss_mb`` and ``vs_oiiotool`` are filled only by whole-process
    rows (the source tree's benchmarks); tables leave out empty columns.
    """

    family: str
    scene: str
    method: str
    timing: str = "in-process, layers in memory"
    seconds: list = field(default_factory=list)
    median_s: float | None = None
    min_s: float | None = None
    max_s: float | None = None
    peak_rss_mb: float | None = None
    rmse: float | None = None
    rmse_confused: float | None = None
    rmse_moving: float | None = None
    max_abs: float | None = None
    error_vs: str = ""
    baseline: str = ""
    time_ratio: float | None = None
    rmse_ratio: float | None = None
    vs_oiiotool: float | None = None
    note: str = ""

    def set_times(self, seconds):
        self.seconds = [float(s) for s in seconds]
        if self.seconds:
            self.median_s, self.min_s, self.max_s = median_min_max(self.seconds)

    def set_errors(self, err: dict):
        for k in ("rmse", "rmse_confused", "rmse_moving", "max_abs"):
            if k in err:
                setattr(self, k, err[k])


def median_min_max(values) -> tuple[float, float, float]:
    """(median, min, max) of a non-empty sequence."""
    v = list(values)
    return float(statistics.median(v)), float(min(v)), float(max(v))


def time_call(fn: Callable, repeat: int, warmup: bool = True):
    """Run ``fn`` once to warm up (unless ``warmup`` is False), then ``repeat`` times.

    Returns (list of wall-clock seconds, the last result).
    """
    out = fn() if warmup else None
    secs = []
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        out = fn()
        secs.append(time.perf_counter() - t0)
    return secs, out


def time_round_robin(jobs, repeat: int, progress=None) -> list:
    """Time several methods in alternation: each runs once to warm up, then ``repeat`` rounds of all.

    ``jobs`` is a list of (label, callable).  Alternating puts machine noise
    (other processes on a shared machine) on every method alike.  Returns
    [(seconds list, last result)] in the order of ``jobs``.
    """
    results = []
    for label, fn in jobs:
        if progress:
            progress(label)
        results.append([[], fn()])
    for _ in range(max(1, repeat)):
        for (_, fn), slot in zip(jobs, results, strict=True):
            t0 = time.perf_counter()
            slot[1] = fn()
            slot[0].append(time.perf_counter() - t0)
    return [tuple(r) for r in results]


# --------------------------------------------------------------------------- errors

def read_mask(path: Path):
    """A mask image's alpha as (array, window), read as ``rgbaz diff --mask`` reads it."""
    from ..io.exr import read_layer

    m = read_layer(str(path), extra=("A",), colour=False)
    return m.extra["A"], m.data_window


def error_stats(result: Layer, truth: Layer, masks: dict | None = None, channels=COLOUR) -> dict:
    """RMSE over ``channels`` together, max abs error, and the RMSE inside each mask.

    ``masks`` maps a name (``confused``, ``moving``) to (array, window);
    the RMSE inside mask NAME is returned as ``rmse_NAME``.  Built on
    :func:`rgbaz.ops.metrics.diff_layers`, so it agrees with ``rgbaz diff``:
    ``rmse = sqrt(sum_c rmse_c^2 / len(channels))``.
    """
    def combined(d):
        ch = d["channels"]
        return math.sqrt(sum(ch[c]["rmse"] ** 2 for c in channels) / len(channels))

    d = diff_layers(result, truth, list(channels))
    out = {"rmse": combined(d), "max_abs": max(d["channels"][c]["max_abs"] for c in channels)}
    for name, (arr, win) in (masks or {}).items():
        if np.any(arr > 0.5):
            out[f"rmse_{name}"] = combined(diff_layers(result, truth, list(channels), mask=arr, mask_window=win))
    return out


def as_float32(layer: Layer) -> Layer:
    """The layer with float32 colour (exact for half)."""
    return replace(layer, rgba=layer.rgba.astype(np.float32),
                   channel_types={**layer.channel_types, **{c: "float" for c in COLOUR}})


def rounded_to_half(layer: Layer) -> Layer:
    """The layer with its colour rounded to half (what writing it with ``--half`` stores)."""
    return replace(layer, rgba=layer.rgba.astype(np.float16),
                   channel_types={**layer.channel_types, **{c: "half" for c in COLOUR}})


# --------------------------------------------------------------------------- scenes

def checkout_root() -> Path | None:
    """The rgbaz source checkout this package runs from (an editable install), or None.

    A checkout is the package's parent folder when it also holds
    ``pyproject.toml`` and ``sample_layers/``; an installed package sits in
    ``site-packages``, which has neither.
    """
    root = Path(__file__).resolve().parents[2]  # rgbaz/apps/bench.py -> the folder holding rgbaz/
    if (root / "pyproject.toml").is_file() and (root / "sample_layers").is_dir():
        return root
    return None


def find_layers_dir(explicit: str | os.PathLike | None = None) -> Path:
    """``explicit``, else ``./sample_layers``, else the ``sample_layers/`` of the checkout rgbaz runs from.

    Without either (an installed rgbaz run outside a checkout) the scenes
    must be named: a :class:`~rgbaz.core.errors.UsageError` says so.
    """
    if explicit is not None:
        p = Path(explicit)
        if not p.is_dir():
            raise UsageError(f"--layers {p}: not a folder")
        return p
    candidates = [Path.cwd() / "sample_layers"]
    root = checkout_root()
    if root is not None:
        candidates.append(root / "sample_layers")
    for p in candidates:
        if p.is_dir():
            return p
    raise UsageError("no sample_layers/ folder in the current folder and rgbaz is not running from its "
                     "source checkout: give --layers DIR (scene folders with scene.json and truth.exr)")


def scene_dirs(root: Path) -> list[Path]:
    """Scene folders (with ``scene.json``) in ``root``, or ``root`` itself when it is one."""
    root = Path(root)
    if (root / "scene.json").exists():
        return [root]
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / "scene.json").exists())


def scene_family(meta: dict) -> str:
    kind = meta.get("kind") or ""
    if kind in BASELINES:
        return kind
    op = meta.get("operator")
    return {"comp": "intersecting", "over": "disjoint", "blur": "motion", "shadow": "shadow"}.get(op, op or "other")


# --------------------------------------------------------------------------- per-family methods

def _median_depth(layer: Layer) -> float:
    z = layer.z
    if z is None:
        return math.inf
    finite = z[np.isfinite(z) & (layer.rgba[..., 3] > 0)]
    return float(np.median(finite)) if finite.size else math.inf


def composite_rows(scene: Path, meta: dict, repeat: int, progress=None) -> list[Row]:
    """over (input order and depth-sorted), zmin, comp analytic / auto / subsample:K, float32 vs half."""
    from ..io.exr import read_layer
    from ..ops.composite import comp, over, zmin

    family = scene_family(meta)
    layers = [read_layer(str(scene / f)) for f in meta["layers"]]
    truth = read_layer(str(scene / meta.get("truth", "truth.exr")))
    masks = {name: read_mask(scene / f) for name, f in (meta.get("masks") or {}).items()
             if (scene / f).exists()}
    has_z = all(layer.z is not None for layer in layers)
    sorted_layers = sorted(layers, key=_median_depth)
    f32_layers = [as_float32(layer) for layer in layers]
    jobs: list[tuple[str, Callable, str]] = [("over (input order)", lambda: over(layers), "")]
    if has_z:
        jobs += [
            ("over (depth-sorted)", lambda: over(sorted_layers),
             "layers ordered by their median Z, then over"),
            ("zmin", lambda: zmin(layers), ""),
            ("comp analytic", lambda: comp(layers, method="analytic"), ""),
            ("comp auto", lambda: comp(layers, method="auto"), ""),
        ]
        for k in SUBSAMPLE_KS:
            jobs.append((f"comp subsample:{k}", lambda k=k: comp(layers, method=f"subsample:{k}"),
                         f"{k}x{k} depth samples per pixel"))
        jobs.append(("comp auto float32", lambda: comp(f32_layers, method="auto"),
                     "inputs converted to float32: float32 arithmetic and output"))
    dtype = "half" if all(layer.rgba.dtype == np.float16 for layer in layers) else "float"
    rows = []
    results = {}
    timed = time_round_robin([(f"{scene.name}: {label}", fn) for label, fn, _ in jobs], repeat, progress)
    for (label, _, note), (secs, res) in zip(jobs, timed, strict=True):
        results[label] = res
        row = Row(family, scene.name, label, error_vs="truth.exr RGBA",
                  note=note or (f"{dtype} colour in and out" if label.startswith("comp auto") else ""))
        row.set_times(secs)
        row.set_errors(error_stats(res, truth, masks))
        rows.append(row)
    if "comp auto float32" in results:
        f32 = results["comp auto float32"]
        secs, half = time_call(lambda: rounded_to_half(f32), repeat)
        base = next(r for r in rows if r.method == "comp auto float32")
        rnd = error_stats(half, f32)
        row = Row(family, scene.name, "comp auto float32->half", error_vs="truth.exr RGBA",
                  note=f"float32 result rounded to half: rounding alone changes it by RMSE {rnd['rmse']:.2e} "
                       f"(max {rnd['max_abs']:.2e})")
        row.set_times([s + t for s, t in zip(base.seconds, secs, strict=True)])
        row.set_errors(error_stats(half, truth, masks))
        rows.append(row)
    return rows


def evenly_chosen(total: int, n: int) -> list[int]:
    """Indices of ``n`` of ``total`` time-ordered sub-frames closest to the centres of ``n`` equal slices."""
    if n >= total:
        return list(range(total))
    return sorted({min(total - 1, int(math.floor((k + 0.5) * total / n))) for k in range(n)})


def motion_rows(scene: Path, meta: dict, repeat: int, progress=None, *, subframe_counts=SUBFRAME_COUNTS,
                sample_counts=VECTOR_SAMPLES) -> list[Row]:
    """Sub-frame accumulation with N of the scene's sub-frames, vector blur with S samples.

    Accumulation uses N of the scene's sub-frames (:func:`evenly_chosen`)
    for each N in ``subframe_counts`` with a box shutter and the static
    layer; vector blur blurs the scene's frame along its vectors with the
    scene's shutter, for each S in ``sample_counts``.  Both are timed as
    medians, reading included, and measured with :func:`error_stats`.
    """
    from ..io.exr import read_layer
    from ..ops.blur import Shutter, blur_subframes, blur_vectors

    subs = meta["subframes"]
    files = [str(scene / s["file"]) for s in subs]
    times = np.array([s["time"] for s in subs], dtype=np.float64)
    sh = meta.get("shutter", {})
    s_open, s_close = float(sh.get("open", 0.0)), float(sh.get("close", 1.0))
    frame_time = float(meta.get("frame_time", 0.5 * (s_open + s_close)))
    static = str(scene / meta["static"]) if meta.get("static") else None
    truth = read_layer(str(scene / meta.get("truth", "truth.exr")))
    masks = {name: read_mask(scene / f) for name, f in (meta.get("masks") or {}).items()
             if (scene / f).exists()}
    shutter = Shutter(s_open, s_close, "box")
    jobs = []  # (label, callable, timing, note)
    for n in subframe_counts:
        if n > len(files):
            continue
        idx = evenly_chosen(len(files), n)
        jobs.append((f"accumulate {len(idx)}",
                     lambda idx=idx: blur_subframes([files[i] for i in idx], shutter=shutter, times=times[idx],
                                                    static=static, analyse=False),
                     "in-process, includes reading the sub-frames",
                     f"{len(idx)} of {len(files)} sub-frames, box shutter, static layer once"))
    mv = meta.get("motion_vectors")
    if mv and meta.get("frame"):
        frame = str(scene / meta["frame"])
        prefix = mv.get("channels", ["motion.u"])[0].rsplit(".", 1)[0]
        vshutter = Shutter(s_open - frame_time, s_close - frame_time, "box")
        for s in sample_counts:
            jobs.append((f"vector {s}",
                         lambda s=s: blur_vectors(frame, prefix, shutter=vshutter, samples=s, static=static),
                         "in-process, includes reading the frame",
                         f"one frame blurred along its vectors, {s} time samples, area footprints "
                         "(opaque edges as edges at steps <= 1 px)"))
    rows = []
    timed = time_round_robin([(f"{scene.name}: {label}", fn) for label, fn, _, _ in jobs], repeat, progress)
    for (label, _, timing, note), (secs, res) in zip(jobs, timed, strict=True):
        row = Row("motion", scene.name, label, timing=timing, error_vs="truth.exr RGBA", note=note)
        row.set_times(secs)
        row.set_errors(error_stats(res.layer, truth, masks))
        rows.append(row)
    return rows


def shadow_rows(scene: Path, meta: dict, repeat: int, progress=None) -> list[Row]:
    """Shadow thickness models (mirror, none) and the light view against ``shadow_truth.exr``.

    The shadow layer is made with opacity 1 and the ground as receiver, so
    its alpha is the shadowed share of the ground-covered pixel, which is
    what ``shadow_truth.exr``'s A holds; the A channels are compared.  The
    composite (casters over shadow at the scene's opacity over the ground)
    against ``truth.exr`` is in the note.
    """
    from ..io.exr import read_layer
    from ..ops.composite import over
    from ..ops.shadow import ShadowOptions, read_light_view, shadow_layer

    caster = read_layer(str(scene / meta["caster"]), require_z=True)
    ground = read_layer(str(scene / meta["receiver"]), require_z=True)
    shadow_truth = read_layer(str(scene / meta["shadow_truth"]))
    truth = read_layer(str(scene / meta.get("truth", "truth.exr")))
    light_view = read_light_view(str(scene / meta["light_view"])) if meta.get("light_view") else None
    opacity = float(meta.get("shadow_opacity", 0.7))
    opts = ShadowOptions(light_dir=tuple(meta["light"]["direction"]), opacity=1.0)
    models = [("shadow mirror", dict(thickness="mirror"), None),
              ("shadow none", dict(thickness="none"), None)]
    if light_view is not None:
        models.append(("shadow light-view", dict(), light_view))

    def model(kw, lv):
        o = replace(opts, **kw)
        return lambda: shadow_layer([caster], o, light_view=lv, receiver=ground)

    rows = []
    timed = time_round_robin([(f"{scene.name}: {label}", model(kw, lv)) for label, kw, lv in models],
                             repeat, progress)
    for (label, _, _), (secs, res) in zip(models, timed, strict=True):
        dark = replace(res, rgba=(res.rgba.astype(np.float32) * opacity).astype(res.rgba.dtype))
        composite = over([caster, dark, ground])
        comp_err = error_stats(composite, truth)
        row = Row("shadow", scene.name, label, error_vs="shadow_truth.exr A",
                  note=f"composite vs truth.exr RGBA: RMSE {comp_err['rmse']:.2e}")
        row.set_times(secs)
        row.set_errors(error_stats(res, shadow_truth, channels=("A",)))
        rows.append(row)
    empty = replace(shadow_truth, rgba=np.zeros_like(shadow_truth.rgba))
    comp_err = error_stats(over([caster, ground]), truth)
    row = Row("shadow", scene.name, "no shadow", timing="-", error_vs="shadow_truth.exr A",
              note=f"reference: alpha 0 everywhere; composite vs truth.exr RGBA: RMSE {comp_err['rmse']:.2e}")
    row.set_errors(error_stats(empty, shadow_truth, channels=("A",)))
    rows.append(row)
    return rows


def deep_rows(scene: Path, meta: dict, repeat: int, progress=None) -> list[Row]:
    """holdout, holdout --frontier, deepen and recolor on the scene's first two layers (with Z), each
    timed as the command runs it (read, compute, write a deep EXR) against the I/O floor (the same reads
    and one write, no compute), and measured against the identities of docs/deep.md:

    * deepen: flatten(deepen(F)) = F;
    * holdout: flatten(holdout(A, B)) + flatten(holdout(B, A)) = flatten(merge(A, B));
    * recolor (--target-alpha): flatten(recolor(D, F)) = F where D has samples (D = merge(A, B), F = truth);
    * frontier: no identity; its difference from the volumetric holdout, flattened.
    """
    import tempfile

    from ..io import read, read_layer, write_deep
    from ..ops.deep import flatten, merge
    from ..ops.deepops import deepen, deepen_file, holdout, holdout_frontier, recolor
    from ..core.model import pad_array

    flats = [read_layer(str(scene / f)) for f in meta["layers"][:2]]
    if len(flats) < 2 or any(f.z is None for f in flats):
        return []
    truth = read_layer(str(scene / meta.get("truth", "truth.exr")))
    rows = []
    with tempfile.TemporaryDirectory(prefix="rgbaz-bench-deep-") as tmp:
        t = Path(tmp)
        fa, fb = (str(scene / f) for f in meta["layers"][:2])
        da, db = str(t / "a.exr"), str(t / "b.exr")
        write_deep(deepen(flats[0]), da)
        write_deep(deepen(flats[1]), db)
        out = str(t / "out.exr")
        tr = str(scene / meta.get("truth", "truth.exr"))

        def floor():
            a, _ = read(da), read(db)
            write_deep(a, out)

        jobs = [
            ("deep I/O floor", floor, "read two deep inputs, write one: no compute"),
            ("deepen", lambda: write_deep(deepen_file(fa), out), "read a flat layer, deepen, write"),
            ("holdout", lambda: write_deep(holdout(read(da), [read(db)]), out), "volumetric (Nuke's DeepHoldout)"),
            ("holdout --frontier", lambda: write_deep(holdout_frontier(read(da), [read(db)]), out),
             "oiiotool's --deepholdout rule"),
            ("recolor --target-alpha", lambda: write_deep(recolor(merge([read(da), read(db)]), read_layer(tr),
                                                                  target_alpha=True), out),
             "merge the two, recolor with the truth"),
        ]
        timed = time_round_robin([(f"{scene.name}: {label}", fn) for label, fn, _ in jobs], repeat, progress)
        A, B = read(da), read(db)
        merged = merge([A, B])
        m = flatten(merged)

        def padded(x):
            return pad_array(np.asarray(x.rgba, np.float32), x.data_window, m.data_window, 0.0)

        held = replace(m, rgba=padded(holdout(A, [B], flat=True)) + padded(holdout(B, [A], flat=True)))
        covered = (np.diff(merged.offsets) > 0).reshape(merged.shape)
        want = replace(truth, rgba=(np.asarray(truth.rgba, np.float32)
                                    * pad_array(covered, merged.data_window, truth.data_window, False)[..., None]))
        errors = {
            "deep I/O floor": (None, ""),
            "deepen": (error_stats(flatten(deepen(flats[0])), flats[0]), "flatten(deepen(F)) vs F"),
            "holdout": (error_stats(held, m), "holdout(A,B) + holdout(B,A) vs merge(A,B), flattened"),
            "holdout --frontier": (error_stats(holdout_frontier(A, [B], flat=True), holdout(A, [B], flat=True)),
                                   "vs the volumetric holdout, flattened (a different rule)"),
            "recolor --target-alpha": (error_stats(flatten(recolor(merged, truth, target_alpha=True)), want),
                                       "flatten(recolor(D, F)) vs F where D has samples"),
        }
    for (label, _, note), (secs, _) in zip(jobs, timed, strict=True):
        err, vs = errors[label]
        row = Row("deep", scene.name, label, timing="in-process, read + compute + write", error_vs=vs, note=note)
        row.set_times(secs)
        if err is not None:
            row.set_errors(err)
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- ratios, machine

#: how a row's ``timing`` starts when it times a whole process (a group of its own, with its own baseline)
WHOLE_PROCESS = "whole process"


def is_whole_process(row: Row) -> bool:
    return row.timing.startswith(WHOLE_PROCESS)


def add_ratios(rows: list[Row], baseline: str | None = None, baselines: dict | None = None) -> None:
    """Fill ``time_ratio`` and ``rmse_ratio`` against the baseline of each (family, scene, timing kind).

    In-process groups take ``baseline`` where the group has it, else their
    family's entry in ``baselines`` (default :data:`BASELINES`), else their
    first method; whole-process groups keep the baseline their rows name.
    """
    baselines = BASELINES if baselines is None else baselines
    groups: dict = {}
    for r in rows:
        groups.setdefault((r.family, r.scene, is_whole_process(r)), []).append(r)
    for (family, _, proc), group in groups.items():
        labels = [r.method for r in group]
        if proc:
            name = group[0].baseline
        else:
            name = baseline if baseline in labels else baselines.get(family, labels[0])
        base = next((r for r in group if r.method == name), None)
        for r in group:
            r.baseline = name if base is not None else ""
            if base is None:
                continue
            if r.median_s is not None and base.median_s:
                r.time_ratio = r.median_s / base.median_s
            if r.rmse is not None and base.rmse:
                r.rmse_ratio = r.rmse / base.rmse


def machine() -> dict:
    """nproc, CPU model, Python, numba threads, library versions."""
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        cpu = platform.processor()
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    info = {"nproc": os.cpu_count(), "cpus_available": affinity,
            "cpu": cpu, "python": platform.python_version(), "platform": platform.platform()}
    try:
        import numba

        info["numba"] = numba.__version__
        info["numba_threads"] = numba.get_num_threads()
        info["numba_threading_layer"] = _threading_layer()
    except ImportError:
        pass
    try:
        import OpenImageIO
        info["openimageio"] = OpenImageIO.__version__
    except (ImportError, AttributeError):
        pass
    info["numpy"] = np.__version__
    return info


def _threading_layer() -> str:
    import numba
    try:
        return numba.threading_layer()
    except ValueError:  # no parallel kernel has run yet
        return "not initialised"


# --------------------------------------------------------------------------- output

COLUMNS = [("family", "family"), ("scene", "scene"), ("method", "method"), ("median_s", "median s"),
           ("range", "min-max s"), ("rmse", "RMSE"), ("rmse_confused", "RMSE confused"),
           ("rmse_moving", "RMSE moving"), ("max_abs", "max err"), ("time_ratio", "time/base"),
           ("rmse_ratio", "RMSE/base"), ("vs_oiiotool", "time/oiiotool"), ("peak_rss_mb", "peak MB")]


def _fmt(v, key: str) -> str:
    if v is None:
        return "-"
    if key in ("time_ratio", "rmse_ratio", "vs_oiiotool"):
        return f"{v:.3g}x"
    if key == "peak_rss_mb":
        return f"{v:.0f}"
    if isinstance(v, float):
        return f"{v:.3g}" if key.endswith("_s") else f"{v:.2e}"
    return str(v)


def _cells(r: Row, keys) -> list[str]:
    out = []
    for k in keys:
        if k == "range":
            out.append("-" if r.min_s is None else f"{r.min_s:.3g}-{r.max_s:.3g}")
        else:
            out.append(_fmt(getattr(r, k), k))
    return out


def table(rows: list[Row], columns=None) -> str:
    """A markdown table (padded, so it reads in a terminal too); empty columns are left out."""
    columns = columns or COLUMNS
    columns = [(k, h) for k, h in columns
               if k in ("family", "scene", "method", "median_s") or any(_cells(r, [k])[0] != "-" for r in rows)]
    keys = [k for k, _ in columns]
    body = [_cells(r, keys) for r in rows]
    heads = [h for _, h in columns]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(heads)]
    def line(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    out = [line(heads), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(b) for b in body]
    return "\n".join(out)


def markdown_report(result: dict, sections: Callable[[list[Row], dict], list[str]] | None = None) -> str:
    """bench.md: a section per in-process family, then ``sections(rows, result)`` (markdown lines), the notes."""
    rows = [Row(**r) for r in result["rows"]]
    m = result["machine"]
    parts = ["# rgbaz bench", "",
             f"Machine: {m.get('nproc')} CPUs ({m.get('cpu')}), Python {m.get('python')}, numba "
             f"{m.get('numba')} with {m.get('numba_threads')} threads ({m.get('numba_threading_layer')}), "
             f"OpenImageIO {m.get('openimageio')}.  Repeats: {result['settings']['repeat']} "
             f"(median, after one warm-up run).  Command: `{result['settings']['command']}`", ""]
    in_process = [r for r in rows if not is_whole_process(r)]
    for family in dict.fromkeys(r.family for r in in_process):
        fam = [r for r in in_process if r.family == family]
        base = next((r.baseline for r in fam if r.baseline), "")
        vs = "; ".join(dict.fromkeys(r.error_vs for r in fam if r.error_vs))
        timing = "; ".join(dict.fromkeys(r.timing for r in fam if r.timing != "-"))
        parts += [f"## {family}", "", f"Baseline: **{base}**.  Error against: {vs}.  Timing: {timing}.", "",
                  table(fam), ""]
        notes = [f"- {r.scene} / {r.method}: {r.note}" for r in fam if r.note]
        if notes:
            parts += ["Notes:", ""] + list(dict.fromkeys(notes)) + [""]
    if sections is not None:
        parts += sections(rows, result)
    for n in result.get("notes", []):
        parts.append(f"- {n}")
    return "\n".join(parts) + "\n"


def write_csv(rows: list[Row], path: Path) -> None:
    keys = [f for f in Row.__dataclass_fields__ if f != "seconds"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys + ["seconds"])
        for r in rows:
            d = asdict(r)
            w.writerow([("" if d[k] is None else d[k]) for k in keys] + [" ".join(f"{s:.6g}" for s in r.seconds)])


def pareto_front(points, rel_tol: float = 0.01) -> list[int]:
    """Indices of the (time, error) points no other point beats on both, sorted by time.

    Errors within ``rel_tol`` (1%) of a faster point's count as equal (not
    an improvement worth the time): timings and errors carry noise.
    """
    idx = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in idx:
        if points[i][1] < best * (1.0 - rel_tol):
            front.append(i)
            best = points[i][1]
    return front


def family_points(rows: list[Row], family: str) -> list[tuple[str, float, float]]:
    """(method, time, error) per method of a family: geometric means over the family's scenes.

    Only methods with a time and an RMSE on every scene of the family count.
    """
    fam = [r for r in rows if r.family == family and not is_whole_process(r)]
    scenes = list(dict.fromkeys(r.scene for r in fam))
    out = []
    for method in dict.fromkeys(r.method for r in fam):
        rs = [r for r in fam if r.method == method and r.median_s and r.rmse is not None]
        if len(rs) != len(scenes):
            continue
        t = math.exp(sum(math.log(r.median_s) for r in rs) / len(rs))
        e = math.exp(sum(math.log(max(r.rmse, PLOT_FLOOR)) for r in rs) / len(rs))
        out.append((method, t, e))
    return out


#: the note when bench.png cannot be drawn
NO_MATPLOTLIB = "bench.png not written: matplotlib is not installed (pip install 'rgbaz[bench]')"


def pyplot():
    """matplotlib.pyplot drawing to files only, or None when matplotlib is not installed.

    Imported here, not at the top: the bench's tables need no plotting
    library, and matplotlib is an optional extra.
    """
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot(rows: list[Row], path: Path, caption: str = "") -> bool:
    """bench.png: error (log) against time (log), a panel per family, Pareto front drawn and labelled.

    One marker per method (legend); the methods on the Pareto front are
    ringed, joined by the red step line and named next to their marker.
    Families with fewer than two methods that have both a time and an error
    get no panel.  Returns whether a file was written (no panel, no file;
    no matplotlib, no file).
    """
    plt = pyplot()
    if plt is None:
        return False
    fig = figure(plt, rows, caption)
    if fig is None:
        return False
    # "tight": the saved canvas holds every label and the legends outside the panels, never clips them
    fig.savefig(path, dpi=100, bbox_inches="tight", pad_inches=0.15)
    plt.close(fig)
    return True


def figure(plt, rows: list[Row], caption: str = ""):
    """The figure of :func:`plot` (None without a panel to draw): its title and caption are wrapped to
    the figure's width, so that a one-panel figure shows them whole."""
    import textwrap

    families = [f for f in dict.fromkeys(r.family for r in rows) if len(family_points(rows, f)) >= 2]
    if not families:
        return None
    ncol = 2 if len(families) in (2, 4) else min(3, len(families))
    nrow = math.ceil(len(families) / ncol)
    width = max(7.4 * ncol, 9.0)
    fig, axes = plt.subplots(nrow, ncol, figsize=(width, 5.0 * nrow), squeeze=False)
    for ax in axes.flat[len(families):]:
        ax.axis("off")
    markers = "os^vDP*Xh<>p"
    colours = plt.get_cmap("tab20").colors
    for ax, family in zip(axes.flat, families, strict=False):  # axes may have a spare panel
        pts = family_points(rows, family)
        front = pareto_front([(t, e) for _, t, e in pts])
        fam = [r for r in rows if r.family == family and not is_whole_process(r)]
        nscenes = len(dict.fromkeys(r.scene for r in fam))
        vs = next((r.error_vs for r in fam if r.error_vs), "truth")
        for i, (name, t, e) in enumerate(pts):
            on = i in front
            ax.scatter([t], [e], s=70 if on else 40, marker=markers[i % len(markers)],
                       color=colours[(2 * i) % 20 if i < 10 else (2 * i + 1) % 20], zorder=4,
                       edgecolors="red" if on else "none", linewidths=1.8 if on else 0,
                       label=name + (" *" if on else ""))
            if on:
                ax.annotate(name, (t, e), textcoords="offset points", xytext=(7, 5), fontsize=9,
                            fontweight="bold", zorder=5)
        ax.step([pts[i][1] for i in front], [pts[i][2] for i in front], where="post", color="red",
                lw=1.2, alpha=0.6, zorder=3)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.25)
        ts = [p[1] for p in pts]
        es = [p[2] for p in pts]
        ax.set_xlim(min(ts) / 2.0, max(ts) * 3.0)
        ax.set_ylim(min(es) / 2.0, max(es) * 2.0)
        mean = "geometric mean over scenes, " if nscenes > 1 else ""
        ax.set_title(f"{family} ({nscenes} scene{'s' if nscenes > 1 else ''})", fontsize=12)
        ax.set_xlabel(f"median time per run, s ({mean}in-process)", fontsize=10)
        ax.set_ylabel(f"RMSE vs {vs}" + (" (geometric mean)" if nscenes > 1 else ""), fontsize=10)
        ax.tick_params(labelsize=9)
        ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False,
                  title="* = Pareto front", title_fontsize=8)
    # about 11 characters of 12-point text per inch: wrap to the figure, the title never runs off it
    chars = int(width * 11)
    head = "rgbaz bench: error against time, both logarithmic"
    legend = "(lower left is better; red ring and line = Pareto front)"
    title = [f"{head} {legend}" if len(head) + len(legend) < chars else f"{head}\n{legend}"]
    if caption:
        title.append(textwrap.fill(caption, chars))
    fig.suptitle("\n".join(title), fontsize=12)
    fig.tight_layout()
    return fig


def write_outputs(result: dict, out: Path, sections: Callable[[list[Row], dict], list[str]] | None = None
                  ) -> list[Path]:
    """bench.json, bench.csv, bench.md and bench.png in ``out``; returns the paths written.

    Without matplotlib there is no bench.png, and :data:`NO_MATPLOTLIB` is
    added to ``result["notes"]`` first (so the JSON and markdown say so too).
    ``sections`` adds markdown to bench.md (:func:`markdown_report`).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    can_plot = pyplot() is not None
    if not can_plot and NO_MATPLOTLIB not in result.setdefault("notes", []):
        result["notes"].append(NO_MATPLOTLIB)
    rows = [Row(**r) for r in result["rows"]]
    paths = [out / "bench.json", out / "bench.csv", out / "bench.md"]
    paths[0].write_text(json.dumps(result, indent=1, allow_nan=False, default=json_default) + "\n")
    write_csv(rows, paths[1])
    paths[2].write_text(markdown_report(result, sections))
    m = result.get("machine", {})
    png = out / "bench.png"
    if can_plot and plot(rows, png, f"{m.get('nproc')} CPUs ({m.get('cpu')}), numba threads "
                                    f"{m.get('numba_threads')}, median of {result['settings']['repeat']} runs"):
        paths.append(png)
    return paths


def json_default(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    raise TypeError(type(v).__name__)


def _clean(v):
    """Non-finite floats -> None (strict JSON)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


# --------------------------------------------------------------------------- the whole bench

@dataclass
class Extra:
    """What a caller of :func:`run_bench` adds: rows, notes, settings, family baselines, markdown.

    The source tree's benchmarks use it for the whole-process timings next
    to oiiotool and the deep sample images.  ``sections(rows, result)``
    returns markdown lines for bench.md, after the in-process families.
    """

    rows: list[Row] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    settings: dict = field(default_factory=dict)
    baselines: dict = field(default_factory=dict)
    sections: Callable[[list[Row], dict], list[str]] | None = None


def run_bench(layers: str | os.PathLike | None = None, *, repeat: int = 5, baseline: str | None = None,
              out: str | os.PathLike | None = None, progress: Callable[[str], None] | None = None,
              command: str = "rgbaz bench",
              extra: Callable[[list[Path], int, Callable[[str], None]], Extra] | None = None) -> dict:
    """Run every method on every scene with ground truth; return a JSON-ready dict.

    With ``out`` the folder is made before any work (so a bad path fails
    at once) and :func:`write_outputs` writes the files into it; their
    paths are in the result's ``"files"``.

    ``layers``: a folder of scene folders or one scene folder (default
    :func:`find_layers_dir`).  ``baseline``: a method label to take ratios
    against where a scene has it (default per family, :data:`BASELINES`).
    ``progress(msg)`` is called as work proceeds.  ``extra(scenes, repeat,
    progress)``, when given, runs after the scenes and returns an
    :class:`Extra` whose rows join the result (ratios included).
    """
    if repeat < 1:
        raise UsageError(f"--repeat must be >= 1, got {repeat}")
    root = find_layers_dir(layers)
    if out is not None:
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise UsageError(f"--out {out}: exists and is not a folder")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UsageError(f"--out {out}: cannot make the folder ({e.strerror})") from None
    scenes = scene_dirs(root)
    if not scenes:
        raise UsageError(f"no scene folders (with scene.json) in {root}")
    say = progress or (lambda m: None)
    rows: list[Row] = []
    skipped = []
    for scene in scenes:
        meta = json.loads((scene / "scene.json").read_text())
        op = meta.get("operator")
        truth_name = meta.get("truth", "truth.exr")
        if not (scene / truth_name).exists():
            skipped.append(f"{scene.name}: no {truth_name}")
            continue
        if op in ("comp", "over", "zmin") and meta.get("layers"):
            rows += composite_rows(scene, meta, repeat, say)
            if scene.name in DEEP_SCENES:
                rows += deep_rows(scene, meta, repeat, say)
        elif op == "blur" and meta.get("subframes"):
            rows += motion_rows(scene, meta, repeat, say)
        elif op == "shadow" and meta.get("shadow_truth"):
            rows += shadow_rows(scene, meta, repeat, say)
        else:
            skipped.append(f"{scene.name}: operator {op!r} has no bench")
    more = extra(scenes, repeat, say) if extra is not None else Extra()
    rows += more.rows
    baselines = {**BASELINES, **more.baselines}
    add_ratios(rows, baseline, baselines)
    notes = list(more.notes)
    threads = machine().get("numba_threads")
    if threads and threads > 1:
        notes.append(f"numba ran with {threads} threads: on a busy machine a parallel kernel call can wait a "
                     "scheduler slice (several ms) for a worker thread, which dominates the sub-millisecond "
                     "kernels of the small scenes; rerun with --threads 1 to time the compute alone")
    notes += [f"skipped {s}" for s in skipped]
    result = {
        "machine": machine(),
        "settings": {"layers": str(root), "repeat": repeat, **more.settings, "command": command,
                     "baselines": baselines if baseline is None else {**baselines, "override": baseline}},
        "rows": [{k: _clean(v) for k, v in asdict(r).items()} for r in rows],
        "notes": notes,
    }
    if out is not None:
        result["files"] = [str(p) for p in write_outputs(result, out, more.sections)]
    return result


def summary_table(result: dict) -> str:
    """What ``rgbaz bench`` prints: one table of every row."""
    return table([Row(**r) for r in result["rows"]])
