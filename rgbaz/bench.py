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
  :func:`rgbaz.metrics.diff_layers` (what ``rgbaz diff`` computes):
  ``rmse = sqrt(mean over the four channels of each channel's MSE)`` (every
  channel has the same pixels, so this is the RMSE of all RGBA values),
  the same on the scene's ``mask_confused`` / ``mask_moving`` pixels, and
  ``max_abs`` the largest absolute error of any channel;
* ratios: time and RMSE of each method divided by the scene family's
  named **baseline** method (``zmin`` for intersecting layers, ``over`` in
  input order for depth-disjoint layers, 64-sub-frame accumulation for
  motion, the ``mirror`` thickness model for shadows, merge+flatten for
  deep images).

Side by side with ``oiiotool`` (when it is installed), the same work is
run as whole processes, alternating the commands round by round so that
machine noise hits all of them alike, with the I/O floor (a Python process
that only reads the inputs and writes one image with :mod:`rgbaz.io`, and
``oiiotool IN -o OUT``) and the per-process peak memory (GNU time's ``%M``).
Each rgbaz command's time is divided by the I/O floor's and by its
oiiotool equivalent's (:data:`OIIOTOOL_EQUIVALENT`).

Results go to ``bench.json``, ``bench.csv``, ``bench.md`` and ``bench.png``
(error against time, both logarithmic, one panel per scene family, the
Pareto front -- methods no other method beats on both time and error --
drawn and labelled).

>>> median_min_max([3.0, 1.0, 2.0])
(2.0, 1.0, 3.0)
>>> pareto_front([(1.0, 5.0), (2.0, 1.0), (3.0, 2.0)])
[0, 1]
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from .errors import UsageError
from .metrics import COLOUR, diff_layers
from .model import Layer, Window

#: the method each family's ratios are taken against
BASELINES = {
    "intersecting": "zmin",
    "disjoint": "over (input order)",
    "motion": "accumulate 64",
    "shadow": "shadow mirror",
    "deep": "merge+flatten",
}
SUBSAMPLE_KS = (2, 4, 8, 16)
SUBFRAME_COUNTS = (4, 8, 16, 32, 64)
VECTOR_SAMPLES = (4, 8, 16, 32, 64)
#: the deep sample images (in exr-images/v2/LowResLeftView)
DEEP_FILES = ("Leaves.exr", "Balls.exr", "Trunks.exr")
#: RMSE below this is drawn at this value on the log axis (exact results)
PLOT_FLOOR = 1e-7


# --------------------------------------------------------------------------- rows

@dataclass
class Row:
    """One method on one scene: timing, error against the truth, ratios to the baseline."""

    family: str
    scene: str
    method: str
    timing: str = "in-process, layers in memory"
    seconds: list = field(default_factory=list)
    median_s: Optional[float] = None
    min_s: Optional[float] = None
    max_s: Optional[float] = None
    peak_rss_mb: Optional[float] = None
    rmse: Optional[float] = None
    rmse_confused: Optional[float] = None
    rmse_moving: Optional[float] = None
    max_abs: Optional[float] = None
    error_vs: str = ""
    baseline: str = ""
    time_ratio: Optional[float] = None
    rmse_ratio: Optional[float] = None
    vs_oiiotool: Optional[float] = None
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
    (other processes on a shared machine) on every method alike, as
    :func:`alternate` does for processes.  Returns [(seconds list, last
    result)] in the order of ``jobs``.
    """
    results = []
    for label, fn in jobs:
        if progress:
            progress(label)
        results.append([[], fn()])
    for _ in range(max(1, repeat)):
        for (label, fn), slot in zip(jobs, results):
            t0 = time.perf_counter()
            slot[1] = fn()
            slot[0].append(time.perf_counter() - t0)
    return [tuple(r) for r in results]


# --------------------------------------------------------------------------- errors

def read_mask(path: Path):
    """A mask image's alpha as (array, window), read as ``rgbaz diff --mask`` reads it."""
    from .io.exr import read_layer

    m = read_layer(str(path), extra=("A",), colour=False)
    return m.extra["A"], m.data_window


def error_stats(result: Layer, truth: Layer, masks: dict | None = None, channels=COLOUR) -> dict:
    """RMSE over ``channels`` together, max abs error, and the RMSE inside each mask.

    ``masks`` maps a name (``confused``, ``moving``) to (array, window);
    the RMSE inside mask NAME is returned as ``rmse_NAME``.  Built on
    :func:`rgbaz.metrics.diff_layers`, so it agrees with ``rgbaz diff``:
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
    from dataclasses import replace

    return replace(layer, rgba=layer.rgba.astype(np.float32),
                   channel_types={**layer.channel_types, **{c: "float" for c in COLOUR}})


def rounded_to_half(layer: Layer) -> Layer:
    """The layer with its colour rounded to half (what writing it with ``--half`` stores)."""
    from dataclasses import replace

    return replace(layer, rgba=layer.rgba.astype(np.float16),
                   channel_types={**layer.channel_types, **{c: "half" for c in COLOUR}})


# --------------------------------------------------------------------------- scenes

def repo_root() -> Path:
    """The folder holding this package's source tree (where ``sample_layers/`` lives in a checkout)."""
    return Path(__file__).resolve().parent.parent


def find_layers_dir(explicit: str | os.PathLike | None = None) -> Path:
    """``explicit``, else ``./sample_layers``, else ``sample_layers/`` next to the package's source."""
    if explicit is not None:
        p = Path(explicit)
        if not p.is_dir():
            raise UsageError(f"--layers {p}: not a folder")
        return p
    for p in (Path.cwd() / "sample_layers", repo_root() / "sample_layers"):
        if p.is_dir():
            return p
    raise UsageError("no sample_layers/ folder here or next to the rgbaz package; give --layers DIR")


def scene_dirs(root: Path) -> list[Path]:
    """Scene folders (with ``scene.json``) in ``root``, or ``root`` itself when it is one."""
    root = Path(root)
    if (root / "scene.json").exists():
        return [root]
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / "scene.json").exists())


def exr_images_dir() -> Path:
    """``$RGBAZ_EXR_IMAGES``, else ``../shared/exr-images`` next to the checkout (as the tests find it)."""
    env = os.environ.get("RGBAZ_EXR_IMAGES")
    return Path(env) if env else repo_root().parent / "shared" / "exr-images"


def find_deep_dir() -> Optional[Path]:
    """The folder with Leaves/Balls/Trunks.exr (``exr-images/v2/LowResLeftView``), or None."""
    d = exr_images_dir() / "v2" / "LowResLeftView"
    if all((d / f).is_file() and (d / f).stat().st_size > 0 for f in DEEP_FILES):
        return d
    return None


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
    from .io.exr import read_layer
    from .ops.composite import comp, over, zmin

    family = scene_family(meta)
    layers = [read_layer(str(scene / f)) for f in meta["layers"]]
    truth = read_layer(str(scene / meta.get("truth", "truth.exr")))
    masks = {name: read_mask(scene / f) for name, f in (meta.get("masks") or {}).items()
             if (scene / f).exists()}
    has_z = all(l.z is not None for l in layers)
    sorted_layers = sorted(layers, key=_median_depth)
    f32_layers = [as_float32(l) for l in layers]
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
    dtype = "half" if all(l.rgba.dtype == np.float16 for l in layers) else "float"
    rows = []
    results = {}
    timed = time_round_robin([(f"{scene.name}: {label}", fn) for label, fn, _ in jobs], repeat, progress)
    for (label, fn, note), (secs, res) in zip(jobs, timed):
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
        row.set_times([s + t for s, t in zip(base.seconds, secs)])
        row.set_errors(error_stats(half, truth, masks))
        rows.append(row)
    return rows


def motion_rows(scene: Path, meta: dict, repeat: int, progress=None) -> list[Row]:
    """Sub-frame accumulation with N of the scene's sub-frames, vector blur with S samples.

    The same settings as :func:`rgbaz.ops.blur.speed_error_rows` (N evenly
    chosen sub-frames, box shutter, the static layer; the frame's vectors with
    the scene's shutter), timed as medians and measured with :func:`error_stats`.
    """
    from .io.exr import read_layer
    from .ops.blur import Shutter, blur_subframes, blur_vectors, evenly_chosen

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
    for n in SUBFRAME_COUNTS:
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
        for s in VECTOR_SAMPLES:
            jobs.append((f"vector {s}",
                         lambda s=s: blur_vectors(frame, prefix, shutter=vshutter, samples=s, static=static),
                         "in-process, includes reading the frame",
                         f"one frame blurred along its vectors, {s} time samples"))
    rows = []
    timed = time_round_robin([(f"{scene.name}: {label}", fn) for label, fn, _, _ in jobs], repeat, progress)
    for (label, _, timing, note), (secs, res) in zip(jobs, timed):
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
    from dataclasses import replace

    from .io.exr import read_layer
    from .ops.composite import over
    from .ops.shadow import ShadowOptions, read_light_view, shadow_layer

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
    rows = []
    timed = time_round_robin([(f"{scene.name}: {label}",
                               lambda o=replace(opts, **kw), lv=lv: shadow_layer([caster], o, light_view=lv,
                                                                                 receiver=ground))
                              for label, kw, lv in models], repeat, progress)
    for (label, _, _), (secs, res) in zip(models, timed):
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


def deep_rows(deep_dir: Path, repeat: int, oiiotool: Optional[str], tmp: Path, progress=None) -> list[Row]:
    """Deep merge, flatten and merge+flatten of Leaves/Balls/Trunks (in memory).

    Error: against oiiotool's ``--deepmerge --flatten`` of the same files
    (RGBA; oiiotool's flattened Z follows another rule, so Z is not
    compared) when oiiotool is there, and against ``composited.exr`` on
    the pixels the three layers cover opaquely (the folder's Ground.exr,
    which composited.exr also holds, is missing, so elsewhere it is not a
    meaningful truth).
    """
    from dataclasses import replace

    from .io.deep import read_deep
    from .io.exr import read_layer
    from .ops.deep import flatten, merge, merge_flatten

    paths = [str(deep_dir / f) for f in DEEP_FILES]
    if progress:
        progress("deep: reading " + ", ".join(DEEP_FILES))
    read_secs, layers = time_call(lambda: [read_deep(p) for p in paths], repeat)
    total = sum(l.total_samples for l in layers)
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
    timed = time_round_robin([(f"deep: {label}", fn) for label, fn, _ in jobs], repeat, progress)
    for (label, fn, note), (secs, res) in zip(jobs, timed):
        row = Row("deep", "LowResLeftView", label,
                  note=f"{note}; {len(layers)} inputs, {total} samples, {w}x{h}")
        row.set_times(secs)
        if label == "merge+flatten":
            if ref is not None:
                row.error_vs = "oiiotool --deepmerge --flatten RGBA"
                row.set_errors(error_stats(res, ref))
            if comp_path.exists():
                c = read_layer(str(comp_path))
                from .ops.align import pad_layer
                opaque = pad_layer(res, c.display_window).rgba[..., 3].astype(np.float32) >= 1.0
                e = error_stats(res, c, {"opaque": (opaque.astype(np.float32), c.display_window)})
                if "rmse_opaque" in e:
                    row.note += (f"; vs composited.exr on the {int(opaque.sum())} opaque pixels: "
                                 f"RMSE {e['rmse_opaque']:.2e}")
        rows.append(row)
    row = Row("deep", "LowResLeftView", "read_deep x3", timing="in-process, reading",
              note=f"rgbaz.io.deep.read_deep of the three inputs ({total} samples)")
    row.set_times(read_secs)
    rows.append(row)
    return rows


# --------------------------------------------------------------------------- processes

def rgbaz_command() -> list[str]:
    """argv prefix that runs the installed ``rgbaz`` (or ``python -m rgbaz.cli.main``)."""
    exe = Path(sys.executable).with_name("rgbaz")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "rgbaz.cli.main"]


def find_oiiotool() -> tuple[Optional[str], str]:
    """(path of the oiiotool to time, what it is).

    The OpenImageIO wheel installs ``oiiotool`` as a small Python launcher
    that starts the native binary shipped inside the package; the native
    binary is timed (the launcher only adds Python start-up), and the
    description says so.
    """
    launcher = Path(sys.executable).with_name("oiiotool")
    path = str(launcher) if launcher.exists() else shutil.which("oiiotool")
    if not path:
        return None, "oiiotool not found"
    try:
        head = Path(path).read_bytes()[:200]
    except OSError:
        head = b""
    if head.startswith(b"#!") and b"python" in head:
        try:
            import OpenImageIO

            native = Path(OpenImageIO.__file__).parent / "bin" / "oiiotool"
            if native.exists():
                return str(native), f"{native} (native binary of the OpenImageIO wheel; {path} is its Python launcher)"
        except ImportError:
            pass
    return path, path


def run_process(argv: list[str]) -> tuple[float, Optional[float], int, str]:
    """Run ``argv``; (wall seconds, peak resident memory in MB or None, exit status, stderr).

    Peak memory is GNU time's ``%M`` (``/usr/bin/time``), whose own small
    process is the one that forks the command: ``ru_maxrss`` of a child
    forked straight from this (large) Python process would start at this
    process's size, because Linux carries the high-water mark across exec.
    """
    gnu_time = shutil.which("time", path="/usr/bin:/bin")
    fd, rss_file = tempfile.mkstemp(prefix="rgbaz-bench-rss-")
    os.close(fd)
    try:
        full = [gnu_time, "-f", "%M", "-o", rss_file, *argv] if gnu_time else argv
        t0 = time.perf_counter()
        proc = subprocess.run(full, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        seconds = time.perf_counter() - t0
        rss = None
        if gnu_time:
            lines = Path(rss_file).read_text().split()
            rss = int(lines[-1]) / 1024.0 if lines and lines[-1].isdigit() else None  # KiB -> MiB
    finally:
        os.unlink(rss_file)
    return seconds, rss, proc.returncode, proc.stderr.decode(errors="replace")


def alternate(commands: dict, repeat: int, progress=None) -> dict:
    """Time whole processes in alternation: one warm-up round, then ``repeat`` rounds of every command.

    ``commands`` maps a label to an argv.  Returns label -> dict(seconds
    (list), peak_rss_mb (max over the runs)).  A command that fails raises
    RuntimeError with its stderr.
    """
    out = {k: dict(seconds=[], peak_rss_mb=None) for k in commands}
    for rnd in range(max(1, repeat) + 1):
        if progress:
            progress(f"processes: round {rnd}/{repeat}" + (" (warm-up)" if rnd == 0 else ""))
        for label, argv in commands.items():
            sec, rss, rc, err = run_process(argv)
            if rc != 0:
                raise RuntimeError(f"{label}: exit {rc}: {err.strip()}")
            if rnd:
                out[label]["seconds"].append(sec)
                if rss is not None:
                    out[label]["peak_rss_mb"] = max(out[label]["peak_rss_mb"] or 0.0, rss)
    return out


IO_FLOOR = "I/O floor (python, rgbaz.io)"
#: a Python process that reads inputs with rgbaz.io and writes the first one: the I/O floor
IO_FLOOR_FLAT = ("import sys\nfrom rgbaz.io.exr import read_layer, write_layer\n"
                 "layers = [read_layer(p) for p in sys.argv[1:-1]]\nwrite_layer(layers[0], sys.argv[-1])\n")
#: the deep I/O floor: read the deep inputs, write the first input's front samples as a flat image
IO_FLOOR_DEEP = ("import sys\nimport numpy as np\nfrom rgbaz.io.exr import read, write_layer\n"
                 "from rgbaz.model import Layer\n"
                 "ds = [read(p) for p in sys.argv[1:-1]]\nd = ds[0]\nh, w = d.shape\n"
                 "first = d.offsets[:-1]\nhas = np.diff(d.offsets) > 0\n"
                 "rgba = np.zeros((h * w, 4), np.float32)\nz = np.full(h * w, np.inf, np.float32)\n"
                 "rgba[has] = d.rgba[first[has]]\nz[has] = d.z[first[has]]\n"
                 "write_layer(Layer(rgba.reshape(h, w, 4).astype(np.float16), z.reshape(h, w), d.data_window,"
                 " d.display_window), sys.argv[-1])\n")


#: the same command with numba's JIT kernels instead of the ahead-of-time copies (rgbaz.kernels.aot)
JIT_LABEL = "%s, numba JIT kernels"
JIT_ENV = ["env", "RGBAZ_KERNELS=jit"]


def flat_process_commands(layers: list[str], tmp: Path, oiiotool: Optional[str]) -> dict:
    """rgbaz over/zmin/comp, oiiotool --over/--zover and the two I/O floors on flat ``layers``."""
    rz = rgbaz_command()
    cmds = {
        "rgbaz over": rz + ["over", *layers, "-o", str(tmp / "rgbaz-over.exr")],
        "rgbaz zmin": rz + ["zmin", *layers, "-o", str(tmp / "rgbaz-zmin.exr")],
        "rgbaz comp": rz + ["comp", *layers, "-o", str(tmp / "rgbaz-comp.exr")],
        IO_FLOOR: [sys.executable, "-c", IO_FLOOR_FLAT, *layers, str(tmp / "floor.exr")],
        JIT_LABEL % "rgbaz over": [*JIT_ENV, *rz, "over", *layers, "-o", str(tmp / "rgbaz-over-jit.exr")],
    }
    if oiiotool:
        ov, zo = [layers[0]], [layers[0]]
        for l in layers[1:]:
            ov += [l, "--over"]
            zo += [l, "--zover"]
        cmds["oiiotool --over"] = [oiiotool, *ov, "-o", str(tmp / "oiio-over.exr")]
        cmds["oiiotool --zover"] = [oiiotool, *zo, "-o", str(tmp / "oiio-zover.exr")]
        cmds["I/O floor (oiiotool IN -o OUT)"] = [oiiotool, layers[0], "-o", str(tmp / "oiio-floor.exr")]
    return cmds


def deep_process_commands(paths: list[str], tmp: Path, oiiotool: Optional[str]) -> dict:
    """rgbaz comp of deep inputs vs oiiotool --deepmerge ... --flatten, and the I/O floors."""
    cmds = {
        "rgbaz comp (deep)": rgbaz_command() + ["comp", *paths, "-o", str(tmp / "rgbaz-deep.exr")],
        IO_FLOOR: [sys.executable, "-c", IO_FLOOR_DEEP, *paths, str(tmp / "floor-deep.exr")],
        JIT_LABEL % "rgbaz comp (deep)": [*JIT_ENV, *rgbaz_command(), "comp", *paths, "-o",
                                          str(tmp / "rgbaz-deep-jit.exr")],
    }
    if oiiotool:
        argv = [oiiotool, paths[0]]
        for p in paths[1:]:
            argv += [p, "--deepmerge"]
        cmds["oiiotool --deepmerge --flatten"] = argv + ["--flatten", "-o", str(tmp / "oiio-deep.exr")]
        cmds["I/O floor (oiiotool IN -o OUT)"] = [oiiotool, paths[0], "-o", str(tmp / "oiio-deep-floor.exr")]
    return cmds


#: which process output is compared with what, per label
_PROCESS_OUTPUTS = {
    "rgbaz over": "rgbaz-over.exr", "rgbaz zmin": "rgbaz-zmin.exr", "rgbaz comp": "rgbaz-comp.exr",
    "oiiotool --over": "oiio-over.exr", "oiiotool --zover": "oiio-zover.exr",
    "rgbaz comp (deep)": "rgbaz-deep.exr", "oiiotool --deepmerge --flatten": "oiio-deep.exr",
}


#: the oiiotool command doing the same work as an rgbaz one (comp: zover is the nearest oiiotool has)
OIIOTOOL_EQUIVALENT = {
    "rgbaz over": "oiiotool --over",
    "rgbaz zmin": "oiiotool --zover",
    "rgbaz comp": "oiiotool --zover",
    "rgbaz comp (deep)": "oiiotool --deepmerge --flatten",
    "rgbaz over, numba JIT kernels": "oiiotool --over",
    "rgbaz comp (deep), numba JIT kernels": "oiiotool --deepmerge --flatten",
    "I/O floor (python, rgbaz.io)": "I/O floor (oiiotool IN -o OUT)",
    "start-up: rgbaz --version": "start-up: oiiotool --version",
    "start-up: python import rgbaz kernels": "start-up: oiiotool --version",
    "start-up: python import rgbaz ahead-of-time kernels": "start-up: oiiotool --version",
}


def process_rows(family: str, scene: str, commands: dict, timings: dict, baseline: str, tmp: Path,
                 truth: Optional[Layer], error_vs: str, masks=None) -> list[Row]:
    from .io.exr import read_layer

    rows = []
    for label in commands:
        t = timings[label]
        row = Row(family, scene, label, timing="whole process (alternating runs)",
                  peak_rss_mb=None if t["peak_rss_mb"] is None else round(t["peak_rss_mb"], 1),
                  baseline=baseline)
        row.set_times(t["seconds"])
        out = _PROCESS_OUTPUTS.get(label)
        if truth is not None and out and (tmp / out).exists():
            row.error_vs = error_vs
            row.set_errors(error_stats(read_layer(str(tmp / out)), truth, masks))
        rows.append(row)
    by_label = {r.method: r for r in rows}
    for r in rows:
        other = by_label.get(OIIOTOOL_EQUIVALENT.get(r.method, ""))
        if other is not None and other.median_s and r.median_s:
            r.vs_oiiotool = r.median_s / other.median_s
    return rows


def startup_commands(oiiotool: Optional[str]) -> dict:
    """Start-up costs alone: Python + rgbaz's CLI, the numba kernels loaded from cache, oiiotool."""
    cmds = {
        "start-up: rgbaz --version": rgbaz_command() + ["--version"],
        "start-up: python import rgbaz kernels": [sys.executable, "-c",
                                                  "import rgbaz.kernels.flat, rgbaz.kernels.coverage"],
        "start-up: python import rgbaz ahead-of-time kernels": [
            sys.executable, "-c", "import rgbaz.kernels.aot as a; a._load()"],
    }
    if oiiotool:
        cmds["start-up: oiiotool --version"] = [oiiotool, "--version"]
        launcher = Path(sys.executable).with_name("oiiotool")
        if launcher.exists() and str(launcher) != oiiotool:
            cmds["start-up: .venv/bin/oiiotool launcher --version"] = [str(launcher), "--version"]
    return cmds


# --------------------------------------------------------------------------- ratios, machine

def add_ratios(rows: list[Row], baseline: Optional[str] = None) -> None:
    """Fill ``time_ratio`` and ``rmse_ratio`` against the baseline of each (family, scene, timing kind)."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r.family, r.scene, r.timing.startswith("whole process")), []).append(r)
    for (family, _, proc), group in groups.items():
        labels = [r.method for r in group]
        if proc:
            name = group[0].baseline
        else:
            name = baseline if baseline in labels else BASELINES.get(family, labels[0])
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
    info = {"nproc": os.cpu_count(), "cpus_available": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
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
    line = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"
    out = [line(heads), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(b) for b in body]
    return "\n".join(out)


def markdown_report(result: dict) -> str:
    rows = [Row(**r) for r in result["rows"]]
    m = result["machine"]
    parts = ["# rgbaz bench", "",
             f"Machine: {m.get('nproc')} CPUs ({m.get('cpu')}), Python {m.get('python')}, numba "
             f"{m.get('numba')} with {m.get('numba_threads')} threads ({m.get('numba_threading_layer')}), "
             f"OpenImageIO {m.get('openimageio')}.  Repeats: {result['settings']['repeat']} "
             f"(median, after one warm-up run).  Command: `{result['settings']['command']}`", ""]
    for family in dict.fromkeys(r.family for r in rows if not r.timing.startswith("whole process")):
        fam = [r for r in rows if r.family == family and not r.timing.startswith("whole process")]
        base = next((r.baseline for r in fam if r.baseline), "")
        vs = "; ".join(dict.fromkeys(r.error_vs for r in fam if r.error_vs))
        timing = "; ".join(dict.fromkeys(r.timing for r in fam if r.timing != "-"))
        parts += [f"## {family}", "", f"Baseline: **{base}**.  Error against: {vs}.  Timing: {timing}.", "",
                  table(fam), ""]
        notes = [f"- {r.scene} / {r.method}: {r.note}" for r in fam if r.note]
        if notes:
            parts += ["Notes:", ""] + list(dict.fromkeys(notes)) + [""]
    proc = [r for r in rows if r.timing.startswith("whole process")]
    if proc:
        parts += ["## Whole processes, side by side", "",
                  "Each command runs as its own process; rounds alternate the commands (one warm-up round "
                  "first).  Ratios are to the baseline named per group.  oiiotool: "
                  f"{result['settings'].get('oiiotool')}.", ""]
        for scene in dict.fromkeys(r.scene for r in proc):
            grp = [r for r in proc if r.scene == scene]
            parts += [f"### {scene} (baseline: {grp[0].baseline})", "", table(grp), ""]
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
    fam = [r for r in rows if r.family == family and not r.timing.startswith("whole process")]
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


def plot(rows: list[Row], path: Path, caption: str = "") -> None:
    """bench.png: error (log) against time (log), a panel per family, Pareto front drawn and labelled.

    One marker per method (legend); the methods on the Pareto front are
    ringed, joined by the red step line and named next to their marker.
    Families with fewer than two methods that have both a time and an error
    get no panel.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    families = [f for f in dict.fromkeys(r.family for r in rows) if len(family_points(rows, f)) >= 2]
    if not families:
        return
    ncol = 2 if len(families) in (2, 4) else min(3, len(families))
    nrow = math.ceil(len(families) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(7.4 * ncol, 5.0 * nrow), squeeze=False)
    for ax in axes.flat[len(families):]:
        ax.axis("off")
    markers = "os^vDP*Xh<>p"
    colours = plt.get_cmap("tab20").colors
    for ax, family in zip(axes.flat, families):
        pts = family_points(rows, family)
        front = pareto_front([(t, e) for _, t, e in pts])
        fam = [r for r in rows if r.family == family and not r.timing.startswith("whole process")]
        nscenes = len(dict.fromkeys(r.scene for r in fam))
        vs = next((r.error_vs for r in fam if r.error_vs), "truth")
        for i, (name, t, e) in enumerate(pts):
            on = i in front
            ax.scatter([t], [e], s=70 if on else 40, marker=markers[i % len(markers)],
                       color=colours[(2 * i) % 20 if i < 10 else (2 * i + 1) % 20], zorder=4,
                       edgecolors="red" if on else "none", linewidths=1.8 if on else 0,
                       label=name + (" *" if on else ""))
            if on:
                ax.annotate(name, (t, e), textcoords="offset points", xytext=(7, 5), fontsize=8,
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
        ax.set_title(f"{family} ({nscenes} scene{'s' if nscenes > 1 else ''})", fontsize=11)
        ax.set_xlabel(f"median time per run, s ({mean}in-process)", fontsize=9)
        ax.set_ylabel(f"RMSE vs {vs}" + (" (geometric mean)" if nscenes > 1 else ""), fontsize=9)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False,
                  title="* = Pareto front", title_fontsize=7)
    fig.suptitle("rgbaz bench: error against time, both logarithmic (lower left is better; "
                 "red ring and line = Pareto front)" + (f"\n{caption}" if caption else ""), fontsize=12)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_outputs(result: dict, out: Path) -> list[Path]:
    """bench.json, bench.csv, bench.md and bench.png in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [Row(**r) for r in result["rows"]]
    paths = [out / "bench.json", out / "bench.csv", out / "bench.md", out / "bench.png"]
    paths[0].write_text(json.dumps(result, indent=1, allow_nan=False, default=_json_default) + "\n")
    write_csv(rows, paths[1])
    paths[2].write_text(markdown_report(result))
    m = result.get("machine", {})
    plot(rows, paths[3], f"{m.get('nproc')} CPUs ({m.get('cpu')}), numba threads {m.get('numba_threads')}, "
                         f"median of {result['settings']['repeat']} runs")
    return paths


def _json_default(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    raise TypeError(type(v).__name__)


def _clean(v):
    """Non-finite floats -> None (strict JSON)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


# --------------------------------------------------------------------------- the whole bench

def run_bench(layers: str | os.PathLike | None = None, *, repeat: int = 5, deep: bool = True,
              processes: bool = True, baseline: Optional[str] = None, out: str | os.PathLike | None = None,
              progress: Optional[Callable[[str], None]] = None, command: str = "rgbaz bench") -> dict:
    """Run every method on every scene with ground truth; return a JSON-ready dict.

    With ``out`` the folder is made before any work (so a bad path fails
    at once) and :func:`write_outputs` writes the four files into it; their
    paths are in the result's ``"files"``.

    ``layers``: a folder of scene folders or one scene folder (default
    :func:`find_layers_dir`).  ``deep``: also bench the deep images when
    they are present (:func:`find_deep_dir`).  ``processes``: also time the
    commands as whole processes next to oiiotool.  ``baseline``: a method
    label to take ratios against where a scene has it (default per family,
    :data:`BASELINES`).  ``progress(msg)`` is called as work proceeds.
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
    oiiotool, oiio_desc = find_oiiotool()
    rows: list[Row] = []
    notes = []
    skipped = []
    with tempfile.TemporaryDirectory(prefix="rgbaz-bench-") as tmpdir:
        tmp = Path(tmpdir)
        for scene in scenes:
            meta = json.loads((scene / "scene.json").read_text())
            op = meta.get("operator")
            truth_name = meta.get("truth", "truth.exr")
            if not (scene / truth_name).exists():
                skipped.append(f"{scene.name}: no {truth_name}")
                continue
            if op in ("comp", "over", "zmin") and meta.get("layers"):
                rows += composite_rows(scene, meta, repeat, say)
            elif op == "blur" and meta.get("subframes"):
                rows += motion_rows(scene, meta, repeat, say)
            elif op == "shadow" and meta.get("shadow_truth"):
                rows += shadow_rows(scene, meta, repeat, say)
            else:
                skipped.append(f"{scene.name}: operator {op!r} has no bench")
        deep_dir = find_deep_dir() if deep else None
        if deep_dir is not None:
            rows += deep_rows(deep_dir, repeat, oiiotool, tmp, say)
        elif deep:
            skipped.append("deep: Leaves/Balls/Trunks.exr not found (../shared/exr-images)")
        add_ratios(rows, baseline)

        if processes:
            from .io.exr import read_layer

            flat = next((s for s in scenes if _is_flat_pair(s)), None)
            proc_rows = []
            if flat is not None:
                meta = json.loads((flat / "scene.json").read_text())
                files = [str(flat / f) for f in meta["layers"]]
                cmds = flat_process_commands(files, tmp, oiiotool)
                timings = alternate(cmds, repeat, lambda m: say(f"{flat.name}: {m}"))
                masks = {n: read_mask(flat / f) for n, f in (meta.get("masks") or {}).items() if (flat / f).exists()}
                proc_rows += process_rows(_family_of(flat), flat.name, cmds, timings, IO_FLOOR, tmp,
                                          read_layer(str(flat / meta.get("truth", "truth.exr"))),
                                          "truth.exr RGBA", masks)
            if deep_dir is not None:
                paths = [str(deep_dir / f) for f in DEEP_FILES]
                cmds = deep_process_commands(paths, tmp, oiiotool)
                timings = alternate(cmds, repeat, lambda m: say(f"deep: {m}"))
                ref = None
                if oiiotool and (tmp / "oiio-deep.exr").exists():
                    ref = read_layer(str(tmp / "oiio-deep.exr"))
                proc_rows += process_rows("deep", "LowResLeftView (processes)", cmds, timings, IO_FLOOR, tmp, ref,
                                          "oiiotool --deepmerge --flatten RGBA")
            cmds = startup_commands(oiiotool)
            timings = alternate(cmds, repeat, lambda m: say(f"start-up: {m}"))
            proc_rows += process_rows("start-up", "start-up", cmds, timings, "start-up: rgbaz --version",
                                      tmp, None, "")
            add_ratios(proc_rows)
            rows += proc_rows
            if not oiiotool:
                notes.append("oiiotool is not on PATH: no side-by-side timings")
            notes.append("I/O floor (python, rgbaz.io): a Python process that reads every input with rgbaz.io and "
                         "writes one image (the first flat input; for deep inputs, the first input's front samples "
                         "as a flat image). I/O floor (oiiotool IN -o OUT): oiiotool reading the first input only and "
                         "writing it, the cheapest oiiotool process that touches the data.")
    threads = machine().get("numba_threads")
    if threads and threads > 1:
        notes.append(f"numba ran with {threads} threads: on a busy machine a parallel kernel call can wait a "
                     "scheduler slice (several ms) for a worker thread, which dominates the sub-millisecond "
                     "kernels of the small scenes; rerun with --threads 1 to time the compute alone")
    notes += [f"skipped {s}" for s in skipped]
    result = {
        "machine": machine(),
        "settings": {"layers": str(root), "repeat": repeat, "oiiotool": oiio_desc, "command": command,
                     "baselines": BASELINES if baseline is None else {**BASELINES, "override": baseline}},
        "rows": [{k: _clean(v) for k, v in asdict(r).items()} for r in rows],
        "notes": notes,
    }
    if out is not None:
        result["files"] = [str(p) for p in write_outputs(result, out)]
    return result


def _is_flat_pair(scene: Path) -> bool:
    try:
        meta = json.loads((scene / "scene.json").read_text())
    except (OSError, ValueError):
        return False
    return meta.get("operator") == "comp" and len(meta.get("layers", [])) >= 2 and \
        (scene / meta.get("truth", "truth.exr")).exists()


def _family_of(scene: Path) -> str:
    return scene_family(json.loads((scene / "scene.json").read_text()))


def summary_table(result: dict) -> str:
    """What ``rgbaz bench`` prints: one table of every row."""
    return table([Row(**r) for r in result["rows"]])
