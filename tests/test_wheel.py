"""A built wheel carries the ahead-of-time kernels, is tagged for its platform, and installed into a fresh
venv runs commands with the compiled copies (issue 14: one install that starts fast on every node).

The wheel is built from a copy of the source tree (the repository stays clean) without build isolation, so
``aot_build --out`` reuses the tree's current build (``make aot``) in seconds; docs/install.md says what a
build with isolation and no prior build costs.  The fresh venv gets the wheel only (``--no-deps``) and
sees this environment's dependencies through a path entry, which adds their folder to ``sys.path`` without
running the editable install's hook: the ``rgbaz`` it imports is the wheel's.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT, SAMPLES, exr_content
from test_aot import require_compiled

pytestmark = pytest.mark.slow

#: what the wheel build needs from the tree (what an sdist holds, plus the kernels `make aot` built)
TREE = ("pyproject.toml", "setup.py", "README.md", "LICENSE", "rgbaz")


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RGBAZ_", "PYTHON"))}
    return env | extra


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory):
    """(the wheel, the fresh venv's folder) built once for the module."""
    require_compiled()
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in TREE:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(p, src / name)
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(tmp / "dist"), str(src)], capture_output=True, text=True, env=_env(),
                           timeout=900)
    assert built.returncode == 0, built.stdout + built.stderr
    (whl,) = (tmp / "dist").glob("rgbaz-*.whl")
    fresh = tmp / "venv"
    venv.EnvBuilder(with_pip=False).create(fresh)
    purelib = Path(sysconfig.get_paths(vars={"base": str(fresh), "platbase": str(fresh)})["purelib"])
    # this environment's dependencies, without its editable rgbaz (a plain path line runs no hook)
    (purelib / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    installed = subprocess.run([sys.executable, "-m", "pip", "--python", str(fresh / "bin" / "python"),
                                "install", "-q", "--no-deps", str(whl)], capture_output=True, text=True,
                               env=_env(), timeout=300)
    assert installed.returncode == 0, installed.stdout + installed.stderr
    return whl, fresh


def test_wheel_holds_every_compiled_copy_and_a_platform_tag(wheel_venv):
    whl, _ = wheel_venv
    tag = whl.name.removesuffix(".whl").split("-")[-3:]
    assert tag[0] == f"cp{sys.version_info.major}{sys.version_info.minor}" and tag[2] != "any", whl.name
    names = set(zipfile.ZipFile(whl).namelist())
    from rgbaz.kernels import aot, aot_build

    for target in aot_build.default_targets():
        module = aot.TARGETS[target].module
        assert any(n.startswith(f"rgbaz/kernels/{module}.") and n.endswith(".so") for n in names), (target, names)
        assert f"rgbaz/kernels/{module}.json" in names
    assert not any("__pycache__" in n or n.startswith(("tests/", "sample_layers/")) for n in names)


def _fresh(fresh: Path, *args, **env) -> subprocess.CompletedProcess:
    return subprocess.run([str(fresh / "bin" / "rgbaz"), *map(str, args)], capture_output=True, text=True,
                          env=_env(**env), timeout=300, cwd=fresh)


def test_installed_wheel_runs_its_own_compiled_kernels(wheel_venv, tmp_path):
    _, fresh = wheel_venv
    where = subprocess.run([str(fresh / "bin" / "python"), "-c", "import rgbaz; print(rgbaz.__file__)"],
                           capture_output=True, text=True, env=_env(), cwd=fresh)
    assert Path(where.stdout.strip()).is_relative_to(fresh), where.stdout + where.stderr
    version = _fresh(fresh, "--version")
    assert version.returncode == 0 and "kernels: compiled ahead of time" in version.stdout, version.stdout
    portable = _fresh(fresh, "--version", RGBAZ_AOT_TARGET="x86-64-v3")
    assert "compiled ahead of time (x86-64-v3 copy" in portable.stdout, portable.stdout
    # the same bytes as this environment's run, both on compiled copies (RGBAZ_KERNELS=aot fails loudly
    # where a kernel has no usable compiled copy)
    layers = [SAMPLES / "sphere_plane" / f"layer{k}.exr" for k in (0, 1)]
    out = tmp_path / "wheel.exr"
    run = _fresh(fresh, "comp", *layers, "-o", out, RGBAZ_KERNELS="aot")
    assert run.returncode == 0, run.stderr
    ref = tmp_path / "here.exr"
    here = subprocess.run([sys.executable, "-m", "rgbaz", "comp", *layers, "-o", ref], capture_output=True,
                          text=True, env=_env(RGBAZ_KERNELS="aot"))
    assert here.returncode == 0, here.stderr
    assert exr_content(out) == exr_content(ref)


def test_installed_wheel_serves_the_python_api(wheel_venv, tmp_path):
    """Issue 24: the public API from the installed wheel (py.typed with it) writes the command line's bytes."""
    whl, fresh = wheel_venv
    assert "rgbaz/py.typed" in zipfile.ZipFile(whl).namelist()
    layers = [SAMPLES / "sphere_plane" / f"layer{k}.exr" for k in (0, 1)]
    out, ref = tmp_path / "api.exr", tmp_path / "cli.exr"
    script = f"import rgbaz; rgbaz.write(rgbaz.comp({[str(p) for p in layers]!r}), {str(out)!r})"
    run = subprocess.run([str(fresh / "bin" / "python"), "-c", script], capture_output=True, text=True,
                         env=_env(RGBAZ_KERNELS="aot"), cwd=fresh, timeout=300)
    assert run.returncode == 0, run.stderr
    cli = _fresh(fresh, "comp", *layers, "-o", ref, RGBAZ_KERNELS="aot")
    assert cli.returncode == 0, cli.stderr
    assert exr_content(out) == exr_content(ref)
