"""Shared test fixtures and the one tolerance constant."""
from __future__ import annotations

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


def exr_images(*parts) -> Path:
    """Path inside ../shared/exr-images; skips the test when the folder is absent."""
    p = EXR_IMAGES.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"{p} not present")
    return p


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


@pytest.fixture
def rgbaz():
    return run_rgbaz
