"""Threads in one process: a shot loses no line and fails no frame at random (issue 21, part 1).

A pipelined shot decodes on one thread while others print; capturing what the C libraries print
(:mod:`rgbaz.io.quiet`) must take none of that output (:mod:`rgbaz.core.stdio` has the rule), and no thread may
meet a module that another is still importing (:func:`rgbaz.core.threads.configure_threads`,
:func:`rgbaz.shot.commands.prepare`).  The load test runs the real CLI with two busy loops beside it.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor

import pytest

from conftest import run_rgbaz
from rgbaz.shot import PROGRESS_RE
from test_shot import write_seq

FRAMES = 10
RUNS = 20


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    d = tmp_path_factory.mktemp("frames")
    fg = write_seq(d, "fg", range(1, FRAMES + 1), seed=1)
    bg = write_seq(d, "bg", range(1, FRAMES + 1), seed=2)
    return d, fg, bg


def _progress(stderr: str) -> list[tuple[int, str]]:
    return [(int(m.group(1)), m.group(4)) for m in map(PROGRESS_RE.match, stderr.splitlines()) if m]


def _summary(command: str) -> str:
    return f"rgbaz: {command}: {FRAMES} of {FRAMES} frames (1-{FRAMES}): {FRAMES} done; exit 0"


def _check_diff(proc) -> str | None:
    """None when a ``diff --json`` shot said everything it should, else what is wrong."""
    if proc.returncode != 0:
        return f"exit {proc.returncode}: {proc.stderr[-500:]}"
    lines = proc.stdout.splitlines()
    if len(lines) != FRAMES:
        return f"{len(lines)} JSON lines of {FRAMES}: {proc.stdout[-300:]!r}"
    try:
        docs = [json.loads(line) for line in lines]
    except ValueError as e:
        return f"a JSON line does not parse ({e}): {proc.stdout[-300:]!r}"
    if [d.get("frame") for d in docs] != list(range(1, FRAMES + 1)):
        return f"JSON lines for frames {[d.get('frame') for d in docs]}"
    return _check_progress(proc, "diff")


def _check_progress(proc, command: str) -> str | None:
    if proc.returncode != 0:
        return f"exit {proc.returncode}: {proc.stderr[-500:]}"
    if _progress(proc.stderr) != [(f, "done") for f in range(1, FRAMES + 1)]:
        return f"progress lines {_progress(proc.stderr)}: {proc.stderr[-500:]!r}"
    if _summary(command) not in proc.stderr.splitlines():
        return f"no summary line: {proc.stderr[-500:]!r}"
    if "error" in proc.stderr or "Traceback" in proc.stderr:
        return f"an error: {proc.stderr[-500:]!r}"
    return None


@pytest.mark.slow
def test_shots_under_load_lose_no_line_and_fail_no_frame(frames):
    """20 ``diff --json`` and 20 ``over`` shots of 10 frames, two at a time, beside two busy loops:
    every JSON line, progress line and summary is there and every exit status is 0."""
    d, fg, bg = frames
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        def diff(k):
            return "diff", k, _check_diff(run_rgbaz("diff", fg, bg, "--json", "--fail", "inf", timeout=300))

        def over(k):
            out = d / f"over{k}.####.exr"
            proc = run_rgbaz("over", fg, bg, "-o", out, timeout=300)
            bad = _check_progress(proc, "over")
            if bad is None:
                missing = [f for f in range(1, FRAMES + 1) if not (d / f"over{k}.{f:04d}.exr").exists()]
                bad = f"frames {missing} were not written" if missing else None
            return "over", k, bad

        with ThreadPoolExecutor(2) as pool:
            jobs = [pool.submit(fn, k) for k in range(RUNS) for fn in (diff, over)]
            results = [j.result() for j in jobs]
    finally:
        for p in busy:
            p.kill()
            p.wait()
    bad = [f"{cmd} run {k}: {why}" for cmd, k, why in results if why]
    assert not bad, f"{len(bad)} of {len(results)} runs: " + "\n".join(bad)


# --------------------------------------------------------------------------- the capture's rule

def _python(code: str):
    """``code`` in a fresh interpreter, its stdout and stderr pipes (real descriptors, as a shot has)."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=120)


_OTHER_THREAD = """
    import os, sys, threading
    from rgbaz.io.quiet import library_output

    def capture_while_another_thread_prints():
        inside, printed = threading.Event(), threading.Event()

        def other():
            inside.wait(10)
            print("print from another thread", flush=True)
            os.write(sys.stdout.fileno(), b"os.write from another thread\\n")
            sys.stderr.write("stderr from another thread\\n")
            sys.stderr.flush()
            printed.set()

        t = threading.Thread(target=other)
        t.start()
        with library_output() as said:
            inside.set()
            printed.wait(10)
            sys.stdout.write("the bindings say\\n")  # as the OpenEXR bindings warn, through sys.stdout
            os.write(2, b"what the library says\\n")  # as OpenEXR's C code does
        t.join()
        return said
"""


def test_a_capture_takes_no_other_threads_output():
    """As the command line runs (streams separated): another thread's print, os.write to stdout's descriptor
    and stderr lines all arrive, and the capture holds exactly what was written on descriptor 2 meanwhile."""
    proc = _python(_OTHER_THREAD + """
    from rgbaz.core.stdio import separate_streams

    with separate_streams():
        said = capture_while_another_thread_prints()
        print("said:", repr(said.text), said.redirected)
    """)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout.splitlines()
    assert "print from another thread" in out and "os.write from another thread" in out
    assert "said: 'the bindings say\\nwhat the library says\\n' True" in out
    assert proc.stderr.splitlines() == ["stderr from another thread"]


def test_a_script_with_threads_is_not_redirected():
    """rgbaz used from a script (streams not separated) with another thread alive: the descriptors are not
    redirected, so nothing of the other thread's is lost (C code's text reaches stderr), and the capturing
    thread's sys.stdout text is still taken; alone on one thread, the descriptors are captured too."""
    proc = _python(_OTHER_THREAD + """
    said = capture_while_another_thread_prints()
    print("said:", repr(said.text), getattr(said, "redirected", None))
    with library_output() as alone:
        os.write(2, b"captured when alone\\n")
    print("alone:", repr(alone.text), getattr(alone, "redirected", None))
    """)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout.splitlines()
    assert "print from another thread" in out and "os.write from another thread" in out
    assert "said: 'the bindings say\\n' False" in out and "alone: 'captured when alone\\n' True" in out
    assert "the bindings say" not in out
    assert sorted(proc.stderr.splitlines()) == ["stderr from another thread", "what the library says"]


def test_nested_capture_gets_its_own_share():
    proc = _python("""
    import os
    from rgbaz.io.quiet import library_output

    with library_output() as outer:
        os.write(1, b"before\\n")
        with library_output() as inner:
            os.write(2, b"inner\\n")
    print(repr(outer.text), repr(inner.text))
    """)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["'before\\ninner\\n' 'inner\\n'"]


# --------------------------------------------------------------------------- imports and thread pools

_RACE = """
    import sys, threading
    from rgbaz.core.threads import configure_threads

    configure_threads(2)
    assert "OpenImageIO" not in sys.modules
    errors, done = [], threading.Event()
    start = threading.Barrier(4)

    def importer():
        start.wait()
        import OpenImageIO  # noqa: F401
        done.set()

    def configurer():
        start.wait()
        try:
            while not done.is_set():
                configure_threads(2)
            configure_threads(2)
        except Exception as e:
            errors.append(f"{type(e).__name__}: {e}")

    threads = [threading.Thread(target=importer)] + [threading.Thread(target=configurer) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    import OpenImageIO
    print(errors or "ok", OpenImageIO.get_int_attribute("threads"))
"""


def test_configure_threads_racing_an_openimageio_import():
    """configure_threads on three threads while a fourth imports OpenImageIO: never an AttributeError from
    the half-imported module, and the pool is set once the import is done."""
    for _ in range(4):  # each in a fresh interpreter: the import happens once per process
        proc = _python(_RACE)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.split() == ["ok", "2"], proc.stdout


def test_every_command_says_what_its_stages_import():
    from rgbaz.shot.commands import STAGE_MODULES, STAGES

    assert set(STAGE_MODULES) == set(STAGES)


# --------------------------------------------------------------------------- --debug

def test_debug_shows_a_failed_frames_traceback(frames, tmp_path):
    """A shot's failed frame: one error line, and with --debug its traceback too (never without)."""
    d, _, bg = frames
    for f in (1, 2, 3):
        (tmp_path / f"fg.{f:04d}.exr").write_bytes((d / f"fg.{f:04d}.exr").read_bytes())
    damaged = tmp_path / "fg.0002.exr"
    damaged.write_bytes(damaged.read_bytes()[:400])  # the header, no pixels
    args = ("over", tmp_path / "fg.####.exr", d / "bg.0001.exr", "-o", tmp_path / "o.####.exr")
    plain = run_rgbaz(*args)
    assert plain.returncode == 2 and "Traceback" not in plain.stderr
    errors = [line for line in plain.stderr.splitlines() if line.startswith("rgbaz: error: frame 2: ")]
    assert len(errors) == 1, plain.stderr
    debug = run_rgbaz("--debug", *args)
    assert debug.returncode == 2 and errors[0] in debug.stderr.splitlines()
    assert debug.stderr.count("Traceback (most recent call last):") == 1, debug.stderr
    trace = debug.stderr[debug.stderr.index("Traceback"):debug.stderr.index(errors[0])]
    assert "InputError" in trace and 'File "' in trace
    after = run_rgbaz(*args, "--debug")  # the command's own --debug
    assert after.returncode == 2 and after.stderr.count("Traceback (most recent call last):") == 1, after.stderr


@pytest.mark.parametrize("how", [(), ("--parallel", "2")], ids=["pipeline", "parallel"])
def test_a_damaged_frame_in_a_shot_is_one_line(frames, tmp_path, how):
    """Corrupt pixel chunks in one frame of a pipelined shot (or in a worker process): what OpenEXR prints (on
    descriptor 2 and, from the bindings, through sys.stdout on the reader thread) is captured; the frame
    fails with one line."""
    import numpy as np

    d, _, _ = frames
    for f in (1, 2, 3):
        (tmp_path / f"fg.{f:04d}.exr").write_bytes((d / f"fg.{f:04d}.exr").read_bytes())
    damaged = tmp_path / "fg.0002.exr"
    data = bytearray(damaged.read_bytes())
    for i in np.random.default_rng(12).integers(len(data) // 2, len(data), 16):
        data[i] ^= 0x5A
    damaged.write_bytes(bytes(data))
    proc = run_rgbaz("over", tmp_path / "fg.####.exr", d / "bg.0001.exr", *how, "-o", tmp_path / "o.####.exr")
    assert proc.returncode == 2 and proc.stdout == "", proc.stdout
    lines = proc.stderr.splitlines()
    assert all(line.startswith("rgbaz: ") for line in lines), proc.stderr
    errors = [line for line in lines if line.startswith("rgbaz: error:")]
    assert len(errors) == 1 and errors[0].startswith(f"rgbaz: error: frame 2: {damaged}: "), proc.stderr
    assert sorted(f for f, status in _progress(proc.stderr)) == [1, 2, 3]
