"""Issue 12: nothing lost, nothing hung, nothing silent.

Full file systems, odd output paths, --no-clobber races, inputs that explode
in memory, FIFOs, --threads, the silent wrong answers and one-line errors.
Each test runs the installed ``rgbaz`` as a user would.  Tests that need
root (a tmpfs, device nodes) skip with the reason elsewhere.
"""
from __future__ import annotations

import os
import resource
import stat
import subprocess
import threading
import time

import numpy as np
import OpenEXR
import pytest

from conftest import SAMPLES, exr_content, fill_disk, rgbaz_cmd, run_rgbaz
from exr_craft import declared_file, zeros_file
from rgbaz.io import read_layer, write_deep
from rgbaz.core.model import DeepLayer, Window

SUB1 = SAMPLES / "moving_disc" / "sub.0001.exr"
SUB2 = SAMPLES / "moving_disc" / "sub.0002.exr"
STATIC = SAMPLES / "moving_disc" / "static.exr"
EXR_MAGIC = b"\x76\x2f\x31\x01"


def _one_error(proc, path=None) -> str:
    """The one stderr line of a failed run (asserting that there is exactly one, and no traceback)."""
    err = proc.stderr if isinstance(proc.stderr, str) else proc.stderr.decode()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"rgbaz: error: {path}: " if path else "rgbaz: error: "), lines[0]
    return lines[0]


def _leftovers(folder) -> list[str]:
    return sorted(n for n in os.listdir(folder) if "rgbaz-" in n)


def _write_flat(path, channels: dict, x0=0, y0=0, display=None):
    h, w = next(iter(channels.values())).shape
    box = (np.array([x0, y0], np.int32), np.array([x0 + w - 1, y0 + h - 1], np.int32))
    disp = box if display is None else (np.array(display[:2], np.int32), np.array(display[2:], np.int32))
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
           "dataWindow": box, "displayWindow": disp}
    OpenEXR.File(hdr, channels).write(str(path))
    return path


def _rgbaz_layer(path, r=0.5, a=1.0, z=1.0, shape=(4, 4), dtype=np.float16, x0=0, y0=0, display=None, **extra):
    ch = {"R": np.full(shape, r, dtype), "G": np.full(shape, 0.25, dtype), "B": np.full(shape, 0.125, dtype),
          "A": np.full(shape, a, dtype)}
    if z is not None:
        ch["Z"] = np.full(shape, z, np.float32)
    ch.update(extra)
    return _write_flat(path, ch, x0, y0, display)


def _children_peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024


# --------------------------------------------------------------------------- 1: a full file system



@pytest.mark.parametrize("src", [SUB1, STATIC], ids=["small", "large"])
@pytest.mark.parametrize("ext", [".exr", ".png"])
def test_full_disk_keeps_the_old_output(tiny_fs, src, ext):
    out = tiny_fs / f"out{ext}"
    assert run_rgbaz("over", SUB2, "-o", out).returncode == 0
    old = out.read_bytes()
    fill_disk(tiny_fs)
    proc = run_rgbaz("over", src, "-o", out)
    assert proc.returncode == 1, proc.stderr
    line = _one_error(proc, out)
    assert ".tmp" not in line and "rgbaz-" not in line, line  # names the output, not the temporary file
    assert out.read_bytes() == old
    assert _leftovers(tiny_fs) == []


# --------------------------------------------------------------------------- 2: what is at the output path

def test_symlink_output_writes_through_to_its_target(tmp_path):
    (tmp_path / "real").mkdir()
    target = tmp_path / "real" / "target.exr"
    target.write_bytes(b"old")
    link = tmp_path / "link.exr"
    link.symlink_to(target)
    proc = run_rgbaz("over", SUB1, "-o", link)
    assert proc.returncode == 0, proc.stderr
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_bytes()[:4] == EXR_MAGIC
    assert _leftovers(tmp_path) == [] and _leftovers(tmp_path / "real") == []


def _device(tmp_path, name, major, minor):
    if os.geteuid() != 0:
        pytest.skip("creating a device node needs root")
    p = tmp_path / name
    try:
        os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(major, minor))
    except OSError as e:
        pytest.skip(f"cannot create a device node here: {e}")
    return p


def test_full_device_is_a_write_error_and_stays_a_device(tmp_path):
    full = _device(tmp_path, "full", 1, 7)  # what /dev/full is
    proc = run_rgbaz("over", SUB1, "-o", full)
    assert proc.returncode == 1
    assert "No space left" in _one_error(proc, full)
    assert stat.S_ISCHR(os.lstat(full).st_mode)


def test_null_device_is_streamed_to(tmp_path):
    null = _device(tmp_path, "null", 1, 3)
    proc = run_rgbaz("over", SUB1, "-o", null)
    assert proc.returncode == 0, proc.stderr
    assert stat.S_ISCHR(os.lstat(null).st_mode) and _leftovers(tmp_path) == []


def test_fifo_output_is_streamed_to(tmp_path):
    fifo = tmp_path / "out.exr"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    proc = run_rgbaz("over", SUB1, "-o", fifo, timeout=60)
    reader.join(30)
    assert proc.returncode == 0, proc.stderr
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert got and got[0][:4] == EXR_MAGIC
    ref = tmp_path / "ref.exr"
    assert run_rgbaz("over", SUB1, "-o", ref).returncode == 0
    sent = tmp_path / "sent.exr"
    sent.write_bytes(got[0])
    assert exr_content(sent) == exr_content(ref)  # less rgbaz:commandLine (another -o)


def test_stdout_terminal_is_refused(tmp_path):
    master, slave = os.openpty()
    try:
        proc = subprocess.run(rgbaz_cmd() + ["over", str(SUB1), "-o", "-"], stdout=slave,
                              stderr=subprocess.PIPE, timeout=120, text=True)
    finally:
        os.close(slave)
        os.close(master)
    assert proc.returncode == 2
    assert "terminal" in _one_error(proc)


def test_empty_output_path_and_folder_output(tmp_path):
    proc = run_rgbaz("over", SUB1, "-o", "")
    assert proc.returncode == 2 and "output path is empty" in _one_error(proc)
    proc = run_rgbaz("over", SUB1, "-o", tmp_path)
    assert proc.returncode == 2 and "folder" in _one_error(proc, tmp_path)


def _closed_stdout(*args):
    return subprocess.run(["sh", "-c", 'exec "$@" >&-', "sh"] + rgbaz_cmd() + [str(a) for a in args],
                          capture_output=False, stderr=subprocess.PIPE, timeout=120, text=True)


def test_closed_stdout_is_one_clean_error(tmp_path):
    proc = _closed_stdout("info", SUB1)
    assert proc.returncode == 1 and "standard output is closed" in _one_error(proc)
    proc = _closed_stdout("over", SUB1, "-o", "-")
    assert proc.returncode == 1 and "standard output is closed" in _one_error(proc)
    # nothing to print: a closed stdout does not matter
    proc = _closed_stdout("over", SUB1, "-o", tmp_path / "out.exr")
    assert proc.returncode == 0, proc.stderr
    assert read_layer(str(tmp_path / "out.exr")).data_window == read_layer(str(SUB1)).data_window


# --------------------------------------------------------------------------- 3: --no-clobber races

def test_no_clobber_race_has_exactly_one_winner(tmp_path):
    env = {"RGBAZ_TEST_COMMIT_DELAY": "0.5"}  # both runs are past their early check before either renames
    for k in range(3):
        out = tmp_path / f"race{k}.exr"
        procs = [subprocess.Popen(rgbaz_cmd() + ["over", str(src), "-o", str(out), "--no-clobber"],
                                  stderr=subprocess.PIPE, text=True, env={**os.environ, **env})
                 for src in (SUB1, SUB2)]
        results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
        codes = sorted(rc for rc, _ in results)
        assert codes == [0, 2], results
        loser = next(err for rc, err in results if rc == 2)
        assert "no-clobber" in loser and len(loser.strip().splitlines()) == 1
        winner = [SUB1, SUB2][[rc for rc, _ in results].index(0)]
        ref = tmp_path / f"ref{k}.exr"
        assert run_rgbaz("over", winner, "-o", ref).returncode == 0
        assert exr_content(out) == exr_content(ref)
    assert _leftovers(tmp_path) == []


# --------------------------------------------------------------------------- 4: inputs that explode

def test_far_apart_windows_are_refused_quickly(tmp_path):
    far = _rgbaz_layer(tmp_path / "far.exr", shape=(1, 1), x0=20000, y0=20000, display=(0, 0, 63, 63))
    near = _rgbaz_layer(tmp_path / "near.exr", shape=(64, 64), display=(0, 0, 63, 63))
    t0 = time.time()
    proc = run_rgbaz("over", far, near, "-o", tmp_path / "out.exr")
    took = time.time() - t0
    assert proc.returncode == 2
    line = _one_error(proc)
    assert "far.exr" in line and "(20000,20000)" in line and "--max-pixels" in line
    assert took < 60 and _children_peak_rss_mb() < 2000
    # the limit is the union's, whatever the inputs' own sizes: 1001 x 1001 is fine by default
    closer = _rgbaz_layer(tmp_path / "closer.exr", shape=(1, 1), x0=1000, y0=1000, display=(0, 0, 63, 63))
    small = run_rgbaz("over", closer, near, "-o", tmp_path / "out.exr", "--max-pixels", 1_000_000)
    assert small.returncode == 2 and "1001 x 1001" in _one_error(small)
    ok = run_rgbaz("over", closer, near, "-o", tmp_path / "out.exr")
    assert ok.returncode == 0, ok.stderr
    assert read_layer(str(tmp_path / "out.exr")).data_window == Window(0, 0, 1000, 1000)


def test_huge_declared_window_info_is_bounded_and_says_so(tmp_path):
    big = tmp_path / "big.exr"
    zeros_file(big, 40000, 40000)  # 1.6e9 pixels of A in a few MB
    assert big.stat().st_size < 8 << 20
    t0 = time.time()
    proc = run_rgbaz("info", big)
    assert proc.returncode == 0, proc.stderr
    assert time.time() - t0 < 60 and _children_peak_rss_mb() < 1500
    assert "statistics from" in proc.stdout and "of 40000 rows" in proc.stdout
    header = run_rgbaz("info", big, "--header-only")
    assert header.returncode == 0 and "statistics" not in header.stdout
    # a command that needs the pixels refuses the window before allocating it
    over = run_rgbaz("over", big, "-o", tmp_path / "out.exr")
    assert over.returncode == 2
    line = _one_error(over, big)
    assert "(0,0)-(39999,39999)" in line and "40000 x 40000" in line


def test_windows_near_a_billion_name_the_file_and_window(tmp_path):
    # a valid 400 kB file of 2e8 pixels (OpenImageIO itself refuses a side above 2^20)
    wide = tmp_path / "wide.exr"
    zeros_file(wide, 1_000_000, 200, x0=-500_000)
    for cmd in (["over", wide], ["merge", wide], ["flatten", wide], ["diff", wide, wide]):
        proc = run_rgbaz(*cmd, *(["-o", tmp_path / "out.exr"] if cmd[0] != "diff" else []))
        assert proc.returncode == 2, proc.stderr
        line = _one_error(proc, wide)
        assert "(-500000,0)-(499999,199)" in line and "too big" not in line and "memory" not in line
    assert run_rgbaz("info", wide, "--header-only").returncode == 0
    # a few hundred bytes that claim 2e9 pixels: refused as the damaged file it is
    claims = tmp_path / "claims.exr"
    declared_file(claims, (-500_000, 0, 499_999, 1999))
    proc = run_rgbaz("over", claims, "-o", tmp_path / "out.exr")
    assert proc.returncode == 2
    line = _one_error(proc, claims)
    assert "too big" not in line and "memory" not in line and "internal" not in line
    # layers near +-1e9: each is fine, their union is not
    left = _rgbaz_layer(tmp_path / "left.exr", shape=(1, 1), x0=-1_000_000_000)
    right = _rgbaz_layer(tmp_path / "right.exr", shape=(1, 1), x0=1_000_000_000)
    proc = run_rgbaz("over", left, right, "-o", tmp_path / "out.exr")
    assert proc.returncode == 2
    line = _one_error(proc, left)
    assert "(-1000000000,0)" in line and "(1000000000,0)" in line
    alone = run_rgbaz("over", right, "-o", tmp_path / "out.exr")
    assert alone.returncode == 0, alone.stderr
    assert read_layer(str(tmp_path / "out.exr")).data_window.x0 == 1_000_000_000


def test_offset_beyond_exr_coordinates(tmp_path):
    proc = run_rgbaz("over", SUB1, "--offset", "0=2000000000,0", "-o", tmp_path / "out.exr")
    assert proc.returncode == 2
    line = _one_error(proc, SUB1)
    assert "--offset" in line and "2000000000" in line


def test_max_pixels_knobs(tmp_path):
    out = tmp_path / "out.exr"  # SUB1 is 13 x 13 = 169 pixels
    proc = run_rgbaz("over", SUB1, "-o", out, env={"RGBAZ_MAX_PIXELS": "100"})
    assert proc.returncode == 2 and "169 pixels" in _one_error(proc, SUB1)
    assert run_rgbaz("over", SUB1, "-o", out, "--max-pixels", 169, env={"RGBAZ_MAX_PIXELS": "100"}).returncode == 0
    assert run_rgbaz("over", SUB1, "-o", out, env={"RGBAZ_MAX_PIXELS": "0"}).returncode == 0  # no limit
    bad = run_rgbaz("over", SUB1, "-o", out, env={"RGBAZ_MAX_PIXELS": "lots"})
    assert bad.returncode == 2 and "RGBAZ_MAX_PIXELS" in _one_error(bad)


def test_deep_inputs_are_limited_too(tmp_path):
    w = Window(0, 0, 9, 9)
    offsets = np.arange(101, dtype=np.int64) * 3  # 3 samples a pixel
    n = int(offsets[-1])
    deep = DeepLayer(offsets, np.full((n, 4), 0.1, np.float32), np.arange(n, dtype=np.float32) + 1,
                     np.arange(n, dtype=np.float32) + 1, w, w)
    path = tmp_path / "deep.exr"
    write_deep(deep, str(path))
    proc = run_rgbaz("flatten", path, "-o", tmp_path / "out.exr", "--max-pixels", 200)
    assert proc.returncode == 2 and "300 samples" in _one_error(proc, path)
    assert run_rgbaz("flatten", path, "-o", tmp_path / "out.exr", "--max-pixels", 300).returncode == 0


# --------------------------------------------------------------------------- 6: a FIFO as input

def test_fifo_input_is_read_once(tmp_path):
    fifo = tmp_path / "in.exr"
    os.mkfifo(fifo)
    data = SUB1.read_bytes()
    for args in (["info", fifo], ["over", fifo, "-o", tmp_path / "out.exr"]):
        writer = threading.Thread(target=fifo.write_bytes, args=(data,), daemon=True)
        writer.start()
        proc = run_rgbaz(*args, timeout=60)
        assert proc.returncode == 0, proc.stderr
        writer.join(10)
        assert not writer.is_alive()
    ref = tmp_path / "ref.exr"
    assert run_rgbaz("over", SUB1, "-o", ref).returncode == 0
    assert exr_content(tmp_path / "out.exr") == exr_content(ref)


# --------------------------------------------------------------------------- 7: --threads

@pytest.mark.parametrize("n", ["100000", "2147483648", "-1"])
def test_threads_out_of_range_is_a_usage_error(n):
    proc = run_rgbaz("info", SUB1, "--threads", n)
    assert proc.returncode == 2
    assert "--threads" in _one_error(proc)


def test_threads_at_the_bound_works():
    assert run_rgbaz("info", SUB1, "--threads", 1024).returncode == 0


# --------------------------------------------------------------------------- 9: silent wrong answers

@pytest.mark.parametrize("flag", [["--fail", "nan"], ["--fail", "-1"], ["--tolerance", "nan"]])
def test_diff_refuses_thresholds_that_cannot_work(flag):
    proc = run_rgbaz("diff", SUB1, SUB2, *flag)
    assert proc.returncode == 2
    assert flag[0] in _one_error(proc) and proc.stdout == ""


def _hot(path, **kw):
    return _rgbaz_layer(path, r=60000.0, a=0.5, **kw)


@pytest.mark.parametrize("cmd", ["over", "comp"])
def test_half_overflow_is_written_as_float(tmp_path, cmd):
    a = _hot(tmp_path / "a.exr", z=1.0)
    b = _hot(tmp_path / "b.exr", z=2.0)
    out = tmp_path / "out.exr"
    proc = run_rgbaz(cmd, a, b, "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "rgbaz: warning:" in proc.stderr and "R exceeds the half range" in proc.stderr
    layer = read_layer(str(out))
    assert layer.rgba.dtype == np.float32 and layer.channel_types["R"] == "float"
    np.testing.assert_allclose(layer.rgba[..., 0], 60000 + 0.5 * 60000)
    # asked for half, it is inf, and says so
    forced = run_rgbaz(cmd, a, b, "-o", out, "--half")
    assert forced.returncode == 0 and "written as inf" in forced.stderr and "RuntimeWarning" not in forced.stderr


def test_half_overflow_in_flatten(tmp_path):
    w = Window(0, 0, 0, 0)
    deep = DeepLayer(np.array([0, 2], np.int64), np.array([[60000, 0, 0, 0.5], [60000, 0, 0, 0.5]], np.float32),
                     np.array([1, 2], np.float32), np.array([1, 2], np.float32), w, w,
                     channel_types={c: "half" for c in "RGBA"})
    path = tmp_path / "deep.exr"
    write_deep(deep, str(path))
    proc = run_rgbaz("flatten", path, "-o", tmp_path / "flat.exr")
    assert proc.returncode == 0, proc.stderr
    assert "exceed the half range" in proc.stderr and "RuntimeWarning" not in proc.stderr
    flat = read_layer(str(tmp_path / "flat.exr"))
    assert np.isfinite(flat.rgba).all() and flat.rgba[0, 0, 0] == pytest.approx(90000)


def test_blur_says_when_a_subframe_has_no_z(tmp_path):
    a = _rgbaz_layer(tmp_path / "a.exr", z=1.0)
    b = _rgbaz_layer(tmp_path / "b.exr", z=None)
    proc = run_rgbaz("blur", a, b, "-o", tmp_path / "out.exr", "--no-strobe-check")
    assert proc.returncode == 0, proc.stderr
    assert "no Z channel" in proc.stderr and "b.exr" in proc.stderr
    assert read_layer(str(tmp_path / "out.exr")).z is None


def test_prefixed_only_colour_is_refused_with_the_layers_named(tmp_path):
    shape = (4, 4)
    path = _write_flat(tmp_path / "rgba_only.exr", {f"rgba.{c}": np.full(shape, 0.5, np.float16) for c in "RGBA"})
    proc = run_rgbaz("over", path, "-o", tmp_path / "out.exr")
    assert proc.returncode == 2
    line = _one_error(proc, path)
    assert "no R, G, B, A or Y channel" in line and f"use {path}:rgba" in line
    ok = run_rgbaz("over", f"{path}:rgba", "-o", tmp_path / "out.exr")
    assert ok.returncode == 0, ok.stderr
    assert float(read_layer(str(tmp_path / "out.exr")).rgba[0, 0, 3]) == 0.5


def test_half_and_float_together_is_an_error(tmp_path):
    for cmd in (["over", SUB1], ["merge", SUB1]):
        proc = run_rgbaz(*cmd, "-o", tmp_path / "out.exr", "--half", "--float")
        assert proc.returncode == 2 and "--half and --float" in _one_error(proc)
    assert not (tmp_path / "out.exr").exists()


def test_comp_debug_coverage_on_the_output_is_refused(tmp_path):
    a, b = SAMPLES / "crossing_planes" / "layer0.exr", SAMPLES / "crossing_planes" / "layer1.exr"
    out = tmp_path / "out.exr"
    proc = run_rgbaz("comp", a, b, "-o", out, "--debug-coverage", out)
    assert proc.returncode == 2 and "same file" in _one_error(proc)
    link = tmp_path / "link.exr"
    link.symlink_to(out)
    out.write_bytes(b"x")
    assert run_rgbaz("comp", a, b, "-o", out, "--debug-coverage", link).returncode == 2


def test_shadow_light_dir_of_huge_numbers(tmp_path):
    caster = SAMPLES / "shadow_sphere" / "caster.exr"
    huge = run_rgbaz("shadow", caster, "--light-dir", "-1e308,-1e308,-1e308", "-o", tmp_path / "huge.exr")
    unit = run_rgbaz("shadow", caster, "--light-dir", "-1,-1,-1", "-o", tmp_path / "unit.exr")
    assert huge.returncode == 0 and unit.returncode == 0, huge.stderr
    assert huge.stderr == "" and unit.stderr == ""
    assert exr_content(tmp_path / "huge.exr") == exr_content(tmp_path / "unit.exr")


# --------------------------------------------------------------------------- 10: every error is one line

def _damaged_copy(tmp_path):
    """static.exr with bytes of its compressed pixel chunks flipped (the header and tables intact)."""
    data = bytearray(STATIC.read_bytes())
    rng = np.random.default_rng(12)
    for i in rng.integers(len(data) // 2, len(data), 16):
        data[i] ^= 0x5A
    path = tmp_path / "damaged.exr"
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("cmd", ["over", "info", "diff"])
def test_corrupt_chunks_give_one_line(tmp_path, cmd):
    bad = _damaged_copy(tmp_path)
    args = {"over": ["over", bad, "-o", tmp_path / "out.exr"], "info": ["info", bad], "diff": ["diff", bad, bad]}
    proc = run_rgbaz(*args[cmd])
    assert proc.returncode == 2
    _one_error(proc, bad)
    assert proc.stdout == ""


def test_library_warnings_are_one_line_each(tmp_path):
    # strobe analysis over an infinite alpha (a numpy division once warned here, with its source line)
    a = _rgbaz_layer(tmp_path / "a.exr", a=float("inf"), shape=(8, 8))
    b = _rgbaz_layer(tmp_path / "b.exr", a=1.0, shape=(8, 8), x0=4)
    proc = run_rgbaz("blur", a, b, "-o", tmp_path / "out.exr")
    assert proc.returncode == 0, proc.stderr
    for line in proc.stderr.splitlines():
        assert line.startswith("rgbaz: "), proc.stderr
    assert "Warning" not in proc.stderr


def test_warnings_through_the_handler_are_one_line(tmp_path, capfd):
    """Any warning a library raises while a command runs prints as one ``rgbaz: warning:`` line."""
    import warnings

    from rgbaz.cli import main as cli_main

    cli_main._quiet = False
    saved = warnings.showwarning
    try:
        warnings.showwarning = cli_main._show_warning
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            np.array([1e6], np.float64).astype(np.float16)
            warnings.warn("two\nlines", UserWarning, stacklevel=1)
    finally:
        warnings.showwarning = saved
    err = capfd.readouterr().err.strip().splitlines()
    assert err == ["rgbaz: warning: overflow encountered in cast (RuntimeWarning)",
                   "rgbaz: warning: two lines (UserWarning)"]

