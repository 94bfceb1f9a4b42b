"""Issue 14 part 4 (and the notices of part 3): the conventions of a command-line tool.

``python -m rgbaz``, ``--version`` (library versions and kernel mode, without
importing numba), shell completion, ``RGBAZ_*`` defaults, the licence and the
version in one place, progress of long shadow and blur runs, and the one-line
notice when numba has to compile.
"""
from __future__ import annotations

import os
import pty
import subprocess
import sys
import tomllib
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import run_rgbaz
from rgbaz.io.exr import read_layer, write_layer
from rgbaz.core.model import Layer, Window

ROOT = Path(__file__).resolve().parents[1]


def _layers(tmp_path, n=2, size=8, seed=0):
    rng = np.random.default_rng(seed)
    files = []
    for k in range(n):
        rgba = rng.random((size, size, 4)).astype(np.float32)
        rgba[..., :3] *= rgba[..., 3:]
        z = (rng.random((size, size)) + 1).astype(np.float32)
        f = tmp_path / f"l{k}.exr"
        write_layer(Layer(rgba=rgba, z=z, data_window=Window(0, 0, size - 1, size - 1),
                          display_window=Window(0, 0, size - 1, size - 1)), str(f))
        files.append(f)
    return files


def _one_error(proc) -> str:
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("rgbaz: error:"), lines[0]
    return lines[0]


# --------------------------------------------------------------------------- python -m rgbaz, --version

def test_python_m_rgbaz(tmp_path):
    a, b = _layers(tmp_path)
    p = subprocess.run([sys.executable, "-m", "rgbaz", "--help"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "over" in p.stdout and "Usage: rgbaz " in p.stdout
    out = tmp_path / "o.exr"
    p = subprocess.run([sys.executable, "-m", "rgbaz", "over", a, b, "-o", out], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert read_layer(str(out)).rgba.shape == (8, 8, 4)
    p = subprocess.run([sys.executable, "-m", "rgbaz", "over"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2


_VERSION_PROBE = """
import sys
from rgbaz.cli.main import cli
try:
    cli.main(["--version"], prog_name="rgbaz")
except SystemExit as e:
    code = e.code
print("NUMBA-LOADED" if "numba" in sys.modules else "NUMBA-NOT-LOADED")
print("OIIO-LOADED" if "OpenImageIO" in sys.modules else "OIIO-NOT-LOADED")
sys.exit(code)
"""


def test_version_lists_libraries_and_kernels_without_numba():
    p = subprocess.run([sys.executable, "-c", _VERSION_PROBE], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    import rgbaz

    out = p.stdout
    assert out.startswith(f"rgbaz, version {rgbaz.__version__} ")
    for name in ("numpy", "numba", "OpenEXR", "OpenImageIO"):
        assert f"{name} {version(name)}" in out, (name, out)
    assert "\nkernels: " in out
    assert "NUMBA-NOT-LOADED" in out and "OIIO-NOT-LOADED" in out
    jit = run_rgbaz("--version", env={"RGBAZ_KERNELS": "jit"})
    assert jit.returncode == 0 and "kernels: numba (RGBAZ_KERNELS=jit)" in jit.stdout


def test_version_defined_once():
    import rgbaz

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in project and "version" in project["dynamic"]
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["dynamic"]
    assert tool["version"] == {"attr": "rgbaz.__version__"}
    assert version("rgbaz") == rgbaz.__version__  # the installed metadata reads it from the one place


def test_license_is_spdx_and_file_exists():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "BSD-3-Clause"  # an SPDX expression, not a {text = ...} table
    assert project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert "Redistribution and use in source and binary forms" in text
    assert "3. Neither the name of the copyright holder" in text  # the third clause: BSD-3, not 2
    from importlib.metadata import metadata

    installed = metadata("rgbaz")  # what pip wrote from pyproject (core metadata 2.4)
    assert installed["License-Expression"] == "BSD-3-Clause" and "LICENSE" in installed.get_all("License-File")


# --------------------------------------------------------------------------- shell completion

def test_completion_script_and_completions():
    for shell, marker in (("bash", "complete -o nosort -F _rgbaz_completion rgbaz"), ("zsh", "#compdef rgbaz"),
                          ("fish", "complete --no-files --command rgbaz")):
        p = run_rgbaz(env={"_RGBAZ_COMPLETE": f"{shell}_source"})
        assert p.returncode == 0 and marker in p.stdout, (shell, p.stdout[:300])
    # what the script asks for when the user presses tab after "rgbaz ov" / "rgbaz over --comp"
    p = run_rgbaz(env={"_RGBAZ_COMPLETE": "bash_complete", "COMP_WORDS": "rgbaz ov", "COMP_CWORD": "1"})
    assert p.returncode == 0 and "plain,over" in p.stdout.split()
    p = run_rgbaz(env={"_RGBAZ_COMPLETE": "bash_complete", "COMP_WORDS": "rgbaz over --comp", "COMP_CWORD": "2"})
    assert "plain,--compression" in p.stdout.split()


# --------------------------------------------------------------------------- RGBAZ_* defaults

def _compression(path) -> str:
    import OpenEXR

    with OpenEXR.File(str(path), header_only=True) as f:
        return str(f.header()["compression"]).split(".")[-1].replace("_COMPRESSION", "").lower()


def test_env_compression_takes_effect_and_option_wins(tmp_path):
    a, b = _layers(tmp_path)
    out = tmp_path / "o.exr"
    assert run_rgbaz("over", a, b, "-o", out).returncode == 0
    assert _compression(out) == "zip"
    p = run_rgbaz("over", a, b, "-o", out, env={"RGBAZ_COMPRESSION": "piz"})
    assert p.returncode == 0, p.stderr
    assert _compression(out) == "piz"
    p = run_rgbaz("over", a, b, "-o", out, "--compression", "rle", env={"RGBAZ_COMPRESSION": "piz"})
    assert p.returncode == 0 and _compression(out) == "rle"


@pytest.mark.parametrize("var, value", [("RGBAZ_COMPRESSION", "bogus"), ("RGBAZ_THREADS", "many"),
                                        ("RGBAZ_THREADS", "-1"), ("RGBAZ_Z_FILTER", "nearest"),
                                        ("RGBAZ_ZERO_IS_INF", "perhaps")])
def test_env_bad_value_is_one_line_usage_error(tmp_path, var, value):
    a, b = _layers(tmp_path)
    out = tmp_path / "o.exr"
    # --z-filter is comp's and shadow's (the commands that reconstruct depth inside a pixel)
    p = run_rgbaz("comp" if var == "RGBAZ_Z_FILTER" else "over", a, b, "-o", out, env={var: value})
    assert p.returncode == 2
    assert var in _one_error(p)
    assert not out.exists()


def test_env_threads_takes_effect(tmp_path, monkeypatch):
    """RGBAZ_THREADS reaches the thread configuration (and --threads beats it)."""
    import rgbaz.core.threads
    from rgbaz.cli.main import cli

    seen = []

    class Stop(Exception):
        pass

    def configure(n=None):
        seen.append(n)
        raise Stop

    monkeypatch.setattr(rgbaz.core.threads, "configure_threads", configure)
    a, b = _layers(tmp_path)
    runner = CliRunner()
    for env, extra, want in (({"RGBAZ_THREADS": "3"}, [], 3), ({"RGBAZ_THREADS": "3"}, ["--threads", "2"], 2),
                             ({}, [], None)):
        monkeypatch.delenv("RGBAZ_THREADS", raising=False)
        result = runner.invoke(cli, ["over", str(a), str(b), "-o", str(tmp_path / "o.exr"), *extra], env=env)
        assert isinstance(result.exception, Stop), result.output
        assert seen[-1] == want


def test_env_variables_shown_in_help():
    from rgbaz.cli.options import ENV

    p = run_rgbaz("over", "--help-all")  # the shared options in full
    assert p.returncode == 0
    for opt, var in ENV.items():
        if opt not in ("max_pixels", "z_filter"):  # documented in --max-pixels' own help (rgbaz.core.limits reads it)
            assert var in p.stdout, var
    assert "RGBAZ_MAX_PIXELS" in p.stdout
    assert "RGBAZ_Z_FILTER" in run_rgbaz("comp", "--help-all").stdout  # comp's and shadow's option


# --------------------------------------------------------------------------- progress

def _shadow_files(tmp_path):
    from naive_shadow import sphere_scene

    scene = sphere_scene(size=48)
    caster = tmp_path / "caster.exr"
    write_layer(scene.caster, str(caster))
    return caster


def _run_on_pty(args, env=None):
    """Run rgbaz with stderr on a terminal; returns (exit status, what the terminal showed)."""
    from conftest import rgbaz_cmd

    master, slave = pty.openpty()
    e = dict(os.environ, COLUMNS="100", **(env or {}))
    proc = subprocess.Popen(rgbaz_cmd() + [str(a) for a in args], stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=slave, env=e)
    os.close(slave)
    shown = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not chunk:
            break
        shown += chunk
    proc.wait(timeout=600)
    os.close(master)
    return proc.returncode, shown.decode(errors="replace")


def test_shadow_progress_lines_with_verbose(tmp_path):
    caster = _shadow_files(tmp_path)
    args = ["shadow", caster, "--light-dir", "-0.35,-1,-0.8", "--softness", "0.3", "-o", tmp_path / "s.exr"]
    p = run_rgbaz(*args, "-v", timeout=600)  # numba may compile the shadow kernels
    assert p.returncode == 0, p.stderr
    steps = [line for line in p.stderr.splitlines() if line.startswith("rgbaz: shadow: ") and "rows" in line]
    assert len(steps) >= 10, p.stderr
    assert steps[-1] == "rgbaz: shadow: 48/48 rows"
    done = [int(s.split()[2].split("/")[0]) for s in steps]
    assert done == sorted(done) and len(set(done)) == len(done)
    quiet = run_rgbaz(*args, timeout=600)  # not a terminal, no -v: nothing
    assert quiet.returncode == 0 and "rows" not in quiet.stderr


def test_shadow_progress_bar_on_terminal(tmp_path):
    caster = _shadow_files(tmp_path)
    args = ["shadow", caster, "--light-dir", "-0.35,-1,-0.8", "--softness", "0.3", "-o", tmp_path / "s.exr"]
    code, shown = _run_on_pty(args)
    assert code == 0, shown
    assert "rgbaz shadow" in shown and "100%" in shown, shown
    code, shown = _run_on_pty([*args, "-q"])
    assert code == 0 and "rgbaz shadow" not in shown


def test_blur_progress(tmp_path):
    rng = np.random.default_rng(3)
    w = Window(0, 0, 7, 7)
    for k in range(4):
        rgba = rng.random((8, 8, 4)).astype(np.float32)
        write_layer(Layer(rgba=rgba, z=None, data_window=w, display_window=w), str(tmp_path / f"sub.{k + 1:04d}.exr"))
    out = tmp_path / "b.exr"
    p = run_rgbaz("blur", tmp_path / "sub.####.exr", "-o", out, "-v", timeout=600)
    assert p.returncode == 0, p.stderr
    steps = [line for line in p.stderr.splitlines() if "sub-frames" in line and line.startswith("rgbaz: blur: ")]
    assert steps == [f"rgbaz: blur: {k}/4 sub-frames" for k in range(1, 5)], p.stderr
    code, shown = _run_on_pty(["blur", tmp_path / "sub.####.exr", "-o", out])
    assert code == 0 and "rgbaz blur" in shown, shown


def test_vector_blur_progress(tmp_path):
    import OpenEXR

    h = w = 8
    rng = np.random.default_rng(4)
    channels = {c: rng.random((h, w)).astype(np.float32) for c in "RGBA"}
    channels["motion.u"] = np.full((h, w), 2.0, np.float32)
    channels["motion.v"] = np.zeros((h, w), np.float32)
    src = tmp_path / "v.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, channels).write(str(src))
    p = run_rgbaz("blur", "--vectors", "motion", src, "--samples", "6", "-o", tmp_path / "vb.exr", "-v", timeout=600)
    assert p.returncode == 0, p.stderr
    steps = [line for line in p.stderr.splitlines() if "time samples" in line]
    assert steps[-1] == "rgbaz: blur: 6/6 time samples" and len(steps) == 6, p.stderr


def test_shadow_bands_report_every_row_once():
    from rgbaz.ops.shadow import PROGRESS_STEPS, split_rows

    for h in (1, 7, 19, 20, 21, 48, 1000):
        bands = split_rows(h, PROGRESS_STEPS)
        assert bands[0][0] == 0 and bands[-1][1] == h and len(bands) <= PROGRESS_STEPS
        assert all(a < b for a, b in bands)
        assert all(b0 == a1 for (_, b0), (a1, _) in zip(bands[:-1], bands[1:], strict=True))


# --------------------------------------------------------------------------- numba compiling: say so, once

@pytest.mark.slow
def test_notice_when_numba_compiles(tmp_path):
    """With no usable compiled copy and an empty numba cache: one line saying numba compiles and where its cache
    is; -vv does not claim the kernels were compiled ahead of time; the next run loads the cache silently."""
    a, b = _layers(tmp_path)
    cache = tmp_path / "numba-cache"
    env = {"RGBAZ_AOT_TARGET": "x86-64", "NUMBA_CACHE_DIR": str(cache)}  # a copy no build makes
    p = run_rgbaz("over", a, b, "-o", tmp_path / "o.exr", "-vv", env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    notices = [line for line in p.stderr.splitlines() if "numba is compiling" in line]
    assert len(notices) == 1, p.stderr
    assert "the flat kernels" in notices[0] and "x86-64: not built" in notices[0] and str(cache) in notices[0]
    kernels = [line for line in p.stderr.splitlines() if line.startswith("rgbaz: kernels: ")]
    assert kernels and kernels[0].startswith("rgbaz: kernels: numba (no compiled kernels"), p.stderr
    assert "compiled ahead of time" not in p.stderr
    again = run_rgbaz("over", a, b, "-o", tmp_path / "o.exr", env=env, timeout=300)
    assert again.returncode == 0 and "numba is compiling" not in again.stderr, again.stderr


def test_quiet_silences_the_notice(monkeypatch):
    from rgbaz.cli.options import Run
    from rgbaz.kernels import aot

    monkeypatch.setattr(aot, "notify", aot.notify)
    Run(quiet=True).start()
    assert aot.notify is None


# --------------------------------------------------------------------------- which compiled copy serves

def test_default_build_is_host_and_one_portable_copy():
    from rgbaz.kernels import aot

    assert aot.DEFAULT_TARGETS[0] == "host" and len(aot.DEFAULT_TARGETS) <= 2
    if "x86-64-v3" in aot.TARGETS:
        assert aot.DEFAULT_TARGETS == ("host", "x86-64-v3") and aot.TARGETS["x86-64-v3"].portable
        assert list(aot.TARGETS).index("host") < list(aot.TARGETS).index("x86-64-v3")  # host preferred


def test_portable_copy_serves_commands(tmp_path):
    """The x86-64-v3 copy (the portable one make setup builds) runs on this CPU and serves a command without numba."""
    from rgbaz.kernels import aot

    v3 = aot.TARGETS.get("x86-64-v3")
    if v3 is None or aot.unusable(v3, aot.read_stamp(v3), v3.library_file()):
        pytest.skip("no usable x86-64-v3 copy (make aot)")
    p = run_rgbaz("--version", env={aot.TARGET_ENV: "x86-64-v3"})
    assert "kernels: compiled ahead of time (x86-64-v3 copy" in p.stdout, p.stdout
    a, b = _layers(tmp_path)
    p = run_rgbaz("over", a, b, "-o", tmp_path / "o.exr", "-vv", env={aot.TARGET_ENV: "x86-64-v3"})
    assert p.returncode == 0 and "x86-64-v3 copy" in p.stderr and "numba is compiling" not in p.stderr
