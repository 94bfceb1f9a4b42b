"""Issue 12, item 8: signals and leftovers.

Real signals go to a real ``rgbaz`` process in the middle of a write:
``RGBAZ_TEST_COMMIT_DELAY`` (rgbaz/io/atomic.py) makes it wait after the
temporary file is complete and checked, before the rename, so the signal
always lands while a temporary file exists.  One test signals a large write
with no hook at all.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest

from conftest import SAMPLES, rgbaz_cmd, run_rgbaz
from rgbaz.io.tempfiles import STALE_SECONDS, temp_prefix

SUB1 = SAMPLES / "moving_disc" / "sub.0001.exr"
SUB2 = SAMPLES / "moving_disc" / "sub.0002.exr"


def _temps(folder) -> list[str]:
    return sorted(n for n in os.listdir(folder) if "rgbaz-" in n)


def _start(args, env=None, **kw):
    e = dict(os.environ)
    e.pop("RGBAZ_DEBUG", None)
    e.update(env or {})
    return subprocess.Popen(rgbaz_cmd() + [str(a) for a in args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=e, **kw)


def _wait_for_temp(folder, proc, timeout=120.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if _temps(folder):
            return
        if proc.poll() is not None:
            raise AssertionError(f"rgbaz ended before writing: {proc.stderr.read().decode()}")
        time.sleep(0.02)
    raise AssertionError("no temporary file appeared")


@pytest.mark.parametrize("sig, code, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted"),
                                             (signal.SIGHUP, 129, "terminated")])
def test_signal_during_a_write_cleans_up(tmp_path, sig, code, word):
    out = tmp_path / "out.exr"
    assert run_rgbaz("over", SUB2, "-o", out).returncode == 0
    old = out.read_bytes()
    proc = _start(["over", SUB1, "-o", out], env={"RGBAZ_TEST_COMMIT_DELAY": "60"})
    _wait_for_temp(tmp_path, proc)
    time.sleep(0.2)
    proc.send_signal(sig)
    rc = proc.wait(timeout=60)
    err = proc.stderr.read().decode()
    assert rc == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"rgbaz: error: {word}"), err
    assert out.read_bytes() == old
    assert _temps(tmp_path) == []


@pytest.mark.slow
def test_sigterm_during_a_large_write_leaves_old_or_new(tmp_path):
    """No hook: a 12-megapixel float write, terminated as soon as its temporary file appears."""
    import numpy as np

    from rgbaz.io import write_layer
    from rgbaz.core.model import Layer, Window

    w = Window(0, 0, 3999, 2999)
    rng = np.random.default_rng(3)
    big = Layer(rng.random((3000, 4000, 4), dtype=np.float32), rng.random((3000, 4000), dtype=np.float32), w, w)
    src = tmp_path / "src.exr"
    write_layer(big, str(src), compression="none")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "out.exr"
    out.write_bytes(b"old frame")
    proc = _start(["over", src, "-o", out, "--compression", "zip"])
    _wait_for_temp(out_dir, proc)
    proc.send_signal(signal.SIGTERM)
    rc = proc.wait(timeout=120)
    err = proc.stderr.read().decode()
    assert rc in (0, 143), err
    assert _temps(out_dir) == []
    if rc == 143:
        assert out.read_bytes() == b"old frame"
        assert len(err.strip().splitlines()) == 1
    else:
        assert out.read_bytes()[:4] == b"\x76\x2f\x31\x01"


def test_stdin_input_leaves_no_copy(tmp_path):
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    env = {"TMPDIR": str(tmpdir)}
    proc = run_rgbaz("info", "-", input=SUB1.read_bytes(), env=env)
    assert proc.returncode == 0, proc.stderr
    proc = run_rgbaz("over", "-", SUB2, "-o", tmp_path / "out.exr", input=SUB1.read_bytes(), env=env)
    assert proc.returncode == 0, proc.stderr
    assert os.listdir(tmpdir) == []


def test_stdin_killed_mid_read_leaves_no_copy(tmp_path):
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    proc = _start(["info", "-"], env={"TMPDIR": str(tmpdir)}, stdin=subprocess.PIPE)
    data = SUB1.read_bytes()
    proc.stdin.write(data[: len(data) // 2])
    proc.stdin.flush()
    time.sleep(1.0)  # rgbaz is spooling, waiting for the rest
    proc.kill()
    proc.wait(timeout=60)
    assert os.listdir(tmpdir) == []


def test_stdout_output_leaves_no_copy(tmp_path):
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    proc = run_rgbaz("over", SUB1, "-o", "-", env={"TMPDIR": str(tmpdir)}, input=b"")
    assert proc.returncode == 0 and proc.stdout[:4] == b"\x76\x2f\x31\x01"
    assert os.listdir(tmpdir) == []


def test_the_next_run_removes_stale_temporaries(tmp_path):
    out = tmp_path / "out.exr"
    proc = _start(["over", SUB1, "-o", out], env={"RGBAZ_TEST_COMMIT_DELAY": "60"})
    _wait_for_temp(tmp_path, proc)
    proc.kill()  # SIGKILL: nothing can clean up
    proc.wait(timeout=60)
    (killed,) = _temps(tmp_path)
    assert f"-{proc.pid}-" in killed
    # a young temporary of a dead process, and an old one of a live process (this one), stay
    young = tmp_path / f".rgbaz-{temp_prefix().split('-')[1]}-{proc.pid}-young.tmp.exr"
    young.write_bytes(b"young")
    live = tmp_path / f"{temp_prefix()}alive.tmp.exr"
    live.write_bytes(b"live")
    old = time.time() - STALE_SECONDS - 60
    for p in (tmp_path / killed, live):
        os.utime(p, (old, old))
    assert run_rgbaz("over", SUB2, "-o", tmp_path / "other.exr").returncode == 0
    assert _temps(tmp_path) == sorted([young.name, live.name])
