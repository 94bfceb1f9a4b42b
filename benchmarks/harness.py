"""What the benchmarks of the source tree share: oiiotool, whole processes, the sample images.

Not part of the ``rgbaz`` package: it runs programs (``oiiotool``, GNU
``time``, ``rgbaz`` itself) and reads the OpenEXR sample images next to the
checkout, none of which an installed rgbaz has.  ``benchmarks/run.py``
(``make bench``) and ``benchmarks/speed_error.py`` import it; the in-process
timing and error measures are :mod:`rgbaz.apps.bench`'s.

* :func:`find_oiiotool`: the oiiotool to time (the native binary of the
  OpenImageIO wheel rather than its Python launcher);
* :func:`alternate`: whole processes in alternation, round by round, so
  that machine noise hits every command alike, with the per-process peak
  memory (GNU time's ``%M``);
* the command sets: rgbaz's flat and deep commands, their oiiotool
  equivalents (:data:`OIIOTOOL_EQUIVALENT`), the I/O floors and start-up;
* :func:`exr_images_dir`: ``$RGBAZ_EXR_IMAGES``, else the ``exr-images``
  folder that the tests use, beside the checkout.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: the checkout this file belongs to
REPO = Path(__file__).resolve().parent.parent
#: the deep sample images (in exr-images/v2/LowResLeftView)
DEEP_FILES = ("Leaves.exr", "Balls.exr", "Trunks.exr")


# --------------------------------------------------------------------------- sample images

def exr_images_dir() -> Path:
    """``$RGBAZ_EXR_IMAGES``, else ``shared/exr-images`` beside the checkout (as the tests find it)."""
    env = os.environ.get("RGBAZ_EXR_IMAGES")
    return Path(env) if env else REPO.parent / "shared" / "exr-images"


def find_deep_dir() -> Path | None:
    """The folder with Leaves/Balls/Trunks.exr (``exr-images/v2/LowResLeftView``), or None."""
    d = exr_images_dir() / "v2" / "LowResLeftView"
    if all((d / f).is_file() and (d / f).stat().st_size > 0 for f in DEEP_FILES):
        return d
    return None


# --------------------------------------------------------------------------- processes

def rgbaz_command() -> list[str]:
    """argv prefix that runs the installed ``rgbaz`` (or ``python -m rgbaz.cli.main``)."""
    exe = Path(sys.executable).with_name("rgbaz")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "rgbaz.cli.main"]


def find_oiiotool() -> tuple[str | None, str]:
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


def run_process(argv: list[str]) -> tuple[float, float | None, int, str]:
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
                 "from rgbaz.core.model import Layer\n"
                 "ds = [read(p) for p in sys.argv[1:-1]]\nd = ds[0]\nh, w = d.shape\n"
                 "first = d.offsets[:-1]\nhas = np.diff(d.offsets) > 0\n"
                 "rgba = np.zeros((h * w, 4), np.float32)\nz = np.full(h * w, np.inf, np.float32)\n"
                 "rgba[has] = d.rgba[first[has]]\nz[has] = d.z[first[has]]\n"
                 "write_layer(Layer(rgba.reshape(h, w, 4).astype(np.float16), z.reshape(h, w), d.data_window,"
                 " d.display_window), sys.argv[-1])\n")


#: the same command with numba's JIT kernels instead of the ahead-of-time copies (rgbaz.kernels.aot)
JIT_LABEL = "%s, numba JIT kernels"
JIT_ENV = ["env", "RGBAZ_KERNELS=jit"]


def flat_process_commands(layers: list[str], tmp: Path, oiiotool: str | None) -> dict:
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
        for path in layers[1:]:
            ov += [path, "--over"]
            zo += [path, "--zover"]
        cmds["oiiotool --over"] = [oiiotool, *ov, "-o", str(tmp / "oiio-over.exr")]
        cmds["oiiotool --zover"] = [oiiotool, *zo, "-o", str(tmp / "oiio-zover.exr")]
        cmds["I/O floor (oiiotool IN -o OUT)"] = [oiiotool, layers[0], "-o", str(tmp / "oiio-floor.exr")]
    return cmds


def deep_process_commands(paths: list[str], tmp: Path, oiiotool: str | None) -> dict:
    """rgbaz comp of deep inputs vs oiiotool --deepmerge ... --flatten, the I/O floors, and the deep
    statistics of the first (largest) input: rgbaz info vs oiiotool --stats."""
    cmds = {
        "rgbaz comp (deep)": rgbaz_command() + ["comp", *paths, "-o", str(tmp / "rgbaz-deep.exr")],
        "rgbaz info (deep)": rgbaz_command() + ["info", paths[0]],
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
        cmds["oiiotool --stats"] = [oiiotool, "--stats", paths[0]]
    return cmds


def deep_writer_commands(paths: list[str], tmp: Path, oiiotool: str | None) -> dict:
    """The deep writer (rgbaz's encoder, ZIPS, on its pool) as a whole process: ``rgbaz merge`` of the
    deep inputs written as one deep file, against ``oiiotool ... --deepmerge ... -o`` (deep output)."""
    cmds = {"rgbaz merge (deep output)": rgbaz_command() + ["merge", *paths, "-o", str(tmp / "rgbaz-merge.exr")]}
    if oiiotool:
        argv = [oiiotool, paths[0]]
        for p in paths[1:]:
            argv += [p, "--deepmerge"]
        cmds["oiiotool --deepmerge (deep output)"] = argv + ["-o", str(tmp / "oiio-merge.exr")]
    return cmds


#: which process output is compared with what, per label
PROCESS_OUTPUTS = {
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
    "rgbaz info (deep)": "oiiotool --stats",
    "rgbaz merge (deep output)": "oiiotool --deepmerge (deep output)",
    "rgbaz over, numba JIT kernels": "oiiotool --over",
    "rgbaz comp (deep), numba JIT kernels": "oiiotool --deepmerge --flatten",
    "I/O floor (python, rgbaz.io)": "I/O floor (oiiotool IN -o OUT)",
    "start-up: rgbaz --version": "start-up: oiiotool --version",
    "start-up: python import rgbaz kernels": "start-up: oiiotool --version",
    "start-up: python import rgbaz ahead-of-time kernels": "start-up: oiiotool --version",
}


def startup_commands(oiiotool: str | None) -> dict:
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
