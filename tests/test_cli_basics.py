"""The command-line contract every command shares: --help, start-up without numba, error lines.

Start-up speed is checked by what is imported (numba must not be), not by
timing: timed assertions are flaky on a shared machine.  The time is
measured in ``test_startup_imports`` and printed with ``-s``.
"""
from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import run_rgbaz

OpenEXR = pytest.importorskip("OpenEXR")

from rgbaz.cli.main import COMMANDS  # noqa: E402


@pytest.fixture(scope="module")
def small_exr(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "small.exr"
    h, w = 4, 5
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"R": np.ones((h, w), np.float16), "A": np.ones((h, w), np.float16),
                  "Z": np.full((h, w), 2.0, np.float32)}).write(str(path))
    return path


def test_top_level_help_lists_every_command():
    proc = run_rgbaz("--help")
    assert proc.returncode == 0, proc.stderr
    for name in COMMANDS:
        assert name in proc.stdout
    assert "Example" in proc.stdout


@pytest.mark.parametrize("name", list(COMMANDS))
def test_command_help(name):
    proc = run_rgbaz(name, "--help")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"Usage: rgbaz {name}")
    assert "Example" in proc.stdout, f"rgbaz {name} --help has no example"
    assert "Traceback" not in proc.stderr


STARTUP = r'''
import sys, time
t0 = time.perf_counter()
from rgbaz.cli.main import main
try:
    main(sys.argv[1:])
except SystemExit as e:
    code = e.code
print("numba" in sys.modules, code, round(time.perf_counter() - t0, 3), file=sys.stderr)
'''


@pytest.mark.parametrize("args", [["--help"], ["info", "{exr}"], ["info", "--json", "{exr}"],
                                  ["diff", "{exr}", "{exr}"]])
def test_startup_imports(args, small_exr, capsys):
    argv = [a.format(exr=small_exr) for a in args]
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", STARTUP, *argv], capture_output=True, text=True, timeout=60)
    wall = time.perf_counter() - t0
    numba_loaded, code, inside = proc.stderr.strip().splitlines()[-1].split()
    assert code in ("0", "None"), proc.stderr
    assert numba_loaded == "False", f"rgbaz {' '.join(args)} imported numba"
    with capsys.disabled():
        print(f"\nrgbaz {' '.join(args)}: {float(inside) * 1000:.0f} ms in process, {wall * 1000:.0f} ms wall")


def test_errors_are_one_line_with_exit_codes(small_exr, tmp_path):
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"v/1\x01" + b"\x02\x00\x00\x00" + b"garbage")
    text = tmp_path / "notes.exr"
    text.write_text("not an image")
    cases = [
        (["nosuchcommand"], 2, "No such command"),
        (["info"], 2, "Missing argument"),
        (["info", "--nosuchoption", small_exr], 2, "No such option"),
        (["info", tmp_path / "missing.exr"], 2, "missing.exr: no such file"),
        (["info", tmp_path], 2, "is a folder"),
        (["info", text], 2, "not an OpenEXR file"),
        (["info", bad], 2, "damaged EXR file"),
        (["diff", small_exr, bad], 2, "damaged EXR file"),
    ]
    for args, rc, text_ in cases:
        proc = run_rgbaz(*args)
        assert proc.returncode == rc, (args, proc.returncode, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1, (args, proc.stderr)
        assert lines[0].startswith("rgbaz: error: ") and text_ in lines[0], (args, lines)
        assert "Traceback" not in proc.stderr


def test_debug_shows_the_traceback(tmp_path):
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"v/1\x01\x02\x00\x00\x00")
    proc = run_rgbaz("--debug", "info", bad)
    assert proc.returncode == 2
    assert "Traceback" in proc.stderr and proc.stderr.strip().splitlines()[-1].startswith("rgbaz: error: ")


def test_version():
    proc = run_rgbaz("--version")
    assert proc.returncode == 0 and "rgbaz" in proc.stdout
    assert "kernels: " in proc.stdout  # ahead-of-time or numba, and why
    jit = run_rgbaz("--version", env={"RGBAZ_KERNELS": "jit"})
    assert "kernels: numba (RGBAZ_KERNELS=jit)" in jit.stdout
