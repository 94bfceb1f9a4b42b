"""Shared test fixtures, the one tolerance constant, and the real-files marker.

Tests that read OpenEXR's sample images (``../shared/exr-images``, or
``$RGBAZ_EXR_IMAGES``) get the ``realfiles`` marker automatically (their
source calls :func:`exr_images` or uses :data:`EXR_IMAGES`), so
``-m "not realfiles"`` leaves them out; when the folder is absent they
skip, and the summary says how many did.
"""
from __future__ import annotations

import inspect
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# numba compiles a kernel inside the first example that reaches it: no per-example deadline.
# On CI the examples are derandomised, so a run is reproducible; locally they vary.
settings.register_profile("rgbaz", deadline=None, suppress_health_check=[HealthCheck.too_slow],
                          derandomize=bool(os.environ.get("CI")))
settings.load_profile("rgbaz")

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "sample_layers"
#: the real OpenEXR sample images; never copied into the repo
EXR_IMAGES = Path(os.environ.get("RGBAZ_EXR_IMAGES", ROOT.parent / "shared" / "exr-images")).resolve()

#: one tolerance for comparing kernels with their slow references (float32 arithmetic)
TOL = 1e-5


_REAL_SKIPS: list[str] = []


def exr_images(*parts) -> Path:
    """Path inside ../shared/exr-images; skips the test when the folder (or the file) is absent."""
    p = EXR_IMAGES.joinpath(*parts)
    if not p.exists():
        _REAL_SKIPS.append(os.environ.get("PYTEST_CURRENT_TEST", "?").split(" ")[0])
        pytest.skip(f"real files: {p} not present")
    return p


def _uses_real_files(item) -> bool:
    fn = getattr(item, "function", None)
    if fn is None:
        return False
    try:
        src = inspect.getsource(fn)
    except (OSError, TypeError):
        return False
    params = getattr(item, "callspec", None)
    in_params = params is not None and any(str(EXR_IMAGES) in str(v) for v in params.params.values())
    return in_params or "exr_images(" in src or "EXR_IMAGES" in src


#: the tests measured slow (tests/slow_tests.txt, written by `make slow-list`): marked slow here, so that
#: `make test-fast` (-m "not slow") stays under two minutes without a decorator on each
SLOW_TESTS = frozenset(
    line.strip() for line in (Path(__file__).with_name("slow_tests.txt")).read_text(encoding="utf-8").splitlines()
    if line.strip() and not line.startswith("#"))


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("realfiles") is None and _uses_real_files(item):
            item.add_marker(pytest.mark.realfiles)
        if item.nodeid in SLOW_TESTS and item.get_closest_marker("slow") is None:
            item.add_marker(pytest.mark.slow)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    marked = sum(1 for i in terminalreporter.stats.get("passed", []) + terminalreporter.stats.get("failed", [])
                 if "realfiles" in getattr(i, "keywords", {}))
    skipped = [r for r in terminalreporter.stats.get("skipped", [])
               if "realfiles" in getattr(r, "keywords", {}) or "real files:" in str(r.longrepr)]
    if skipped:
        terminalreporter.write_line(
            f"real files: {len(skipped)} tests skipped because {EXR_IMAGES} is absent or incomplete "
            "(set RGBAZ_EXR_IMAGES to OpenEXR's sample images)", yellow=True)
    elif marked:
        terminalreporter.write_line(f"real files: {marked} tests ran on {EXR_IMAGES}")


def oiiotool_path() -> str | None:
    exe = Path(sys.executable).with_name("oiiotool")
    if exe.exists():
        return str(exe)
    return shutil.which("oiiotool")


@pytest.fixture
def oiiotool():
    exe = oiiotool_path()
    if not exe:
        pytest.skip("oiiotool not available")
    return exe


def rgbaz_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("rgbaz")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "rgbaz.cli.main"]


def run_rgbaz(*args, input=None, cwd=None, timeout=120, env=None) -> subprocess.CompletedProcess:
    """Run the installed ``rgbaz`` as a user would; returns the completed process (text mode)."""
    e = dict(os.environ)
    e.pop("RGBAZ_DEBUG", None)
    if env:
        e.update(env)
    return subprocess.run(rgbaz_cmd() + [str(a) for a in args], input=input, cwd=cwd,
                          capture_output=True, timeout=timeout, env=e,
                          text=input is None or isinstance(input, str))


def mutated_copies(data: bytes, rnd, count: int):
    """``count`` damaged copies of ``data`` (``rnd`` a ``random.Random``): every fourth truncated,
    the others with 1-4 bytes set at random."""
    for k in range(count):
        buf = bytearray(data)
        if k % 4 == 0:
            buf = buf[:rnd.randrange(8, len(buf))]
        else:
            for _ in range(rnd.randint(1, 4)):
                i = rnd.randrange(len(buf))
                buf[i] = rnd.randrange(256)
        yield k, bytes(buf)


def exr_content(path) -> bytes:
    """An output's bytes less its ``rgbaz:commandLine`` attribute (which records the run's arguments):
    what two runs that must write the same file are compared by."""
    from rgbaz.io.metadata import content_without_command_line

    return content_without_command_line(Path(path).read_bytes(), str(path))


@pytest.fixture
def rgbaz():
    return run_rgbaz


def cli(capsys, *args):
    """Run rgbaz in this process: (exit status, stdout, stderr).  --threads changes the process's thread
    settings for good: those runs go through a subprocess instead."""
    from rgbaz.cli.main import main

    assert "--threads" not in args
    capsys.readouterr()
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as e:
        code = e.code or 0
    out, err = capsys.readouterr()
    return code, out, err


def small_layer(seed: int, window=None):
    """A random premultiplied half RGBA + float Z layer (11x7 unless ``window`` is given): the
    inputs of the shot tests that need only some valid frames."""
    import numpy as np

    from rgbaz.core.model import Layer, Window

    window = window or Window(0, 0, 11, 7)
    rng = np.random.default_rng(seed)
    h, w = window.shape
    a = rng.uniform(0, 1, (h, w, 1))
    rgba = np.concatenate([rng.uniform(0, 1, (h, w, 3)) * a, a], axis=2).astype(np.float16)
    return Layer(rgba=rgba, z=rng.uniform(1, 10, (h, w)).astype(np.float32), data_window=window,
                 display_window=window, channel_types={**{c: "half" for c in "RGBA"}, "Z": "float"})


@pytest.fixture
def tiny_fs(tmp_path):
    """A 1 MiB tmpfs (root only), unmounted afterwards."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    d = tmp_path / "tiny"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(d)], capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


def fill_disk(folder) -> None:
    """Fill the file system of ``folder`` to the last byte."""
    with open(os.path.join(folder, "filler"), "wb", buffering=0) as fh:
        for size in (1 << 16, 4096, 512, 1):
            try:
                while True:
                    fh.write(b"\0" * size)
            except OSError:
                pass
