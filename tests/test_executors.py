"""Issue 21, parts 3 and 4: ``--parallel`` and Dask keep the single-process guarantees, and nothing hangs.

Every test runs the installed ``rgbaz`` as a user would (a real process, real signals, real pipes), except
the ones that drive the pipeline's threads directly.  The frames are small (24 x 16), so what is measured
is the machinery, not the compositing.  ``RGBAZ_TEST_COMMIT_DELAY`` (rgbaz/io/atomic.py) holds each frame
after its file is complete and before the rename, so that a signal or a second run lands mid-shot.
"""
from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import threading
import time

import numpy as np
import psutil
import pytest

from conftest import exr_content, fill_disk, rgbaz_cmd, run_rgbaz
from rgbaz.io import write_layer
from test_shot import layer, write_seq


def _start(args, env=None, **kw) -> subprocess.Popen:
    e = dict(os.environ)
    e.pop("RGBAZ_DEBUG", None)
    e.update(env or {})
    kw.setdefault("stdout", subprocess.PIPE)
    kw.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen(rgbaz_cmd() + [str(a) for a in args], env=e, **kw)


def _shot(tmp_path, frames=6, stem="fg"):
    fg = write_seq(tmp_path, stem, range(1, frames + 1), seed=1)
    bg = tmp_path / "bg.exr"
    if not bg.exists():
        write_layer(layer(np.random.default_rng(2)), str(bg))
    return fg, str(bg)


def _temps(folder) -> list[str]:
    return sorted(n for n in os.listdir(folder) if n.startswith((".rgbaz", "rgbaz-")))


def _errors(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.startswith("rgbaz: error:")]


def _workers(pid: int, want: int, timeout: float = 60.0) -> list[psutil.Process]:
    """The worker processes of rgbaz process ``pid`` (not multiprocessing's resource tracker), once
    ``want`` of them run."""
    t0 = time.time()
    while time.time() - t0 < timeout:
        try:
            kids = psutil.Process(pid).children(recursive=True)
        except psutil.NoSuchProcess:
            break
        workers = [k for k in kids if "resource_tracker" not in " ".join(_cmdline(k))]
        if len(workers) >= want:
            return workers
        time.sleep(0.05)
    raise AssertionError(f"{want} worker processes did not start")


def _cmdline(p: psutil.Process) -> list[str]:
    try:
        return p.cmdline()
    except psutil.Error:
        return []


def _wait_line(stream, pred, timeout=60.0) -> list[str]:
    """Read lines from ``stream`` (in a thread) until one matches ``pred``; returns the lines read."""
    lines, hit = [], threading.Event()

    def read():
        for raw in stream:
            lines.append(raw.decode(errors="replace").rstrip("\n"))
            if pred(lines[-1]):
                hit.set()
                return

    threading.Thread(target=read, daemon=True).start()
    assert hit.wait(timeout), f"no such line in: {lines}"
    return lines


# --------------------------------------------------------------------------- 3: one commit path

def test_parallel_writes_through_symlinks_and_streams_fifos(tmp_path):
    fg, bg = _shot(tmp_path, frames=3)
    real, out = tmp_path / "real", tmp_path / "out"
    real.mkdir()
    out.mkdir()
    for f in (1, 2):
        os.symlink(real / f"t.{f:04d}.exr", out / f"o.{f:04d}.exr")
    fifo = out / "o.0003.exr"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo, "rb").read()), daemon=True)
    reader.start()
    r = run_rgbaz("over", fg, bg, "--parallel", "2", "-o", out / "o.####.exr")
    assert r.returncode == 0, r.stderr
    reader.join(30)
    assert run_rgbaz("over", fg, bg, "-o", tmp_path / "one.####.exr").returncode == 0
    for f in (1, 2):
        assert os.path.islink(out / f"o.{f:04d}.exr")  # still a link: its target was written
        assert exr_content(real / f"t.{f:04d}.exr") == exr_content(tmp_path / f"one.{f:04d}.exr")
    assert os.path.exists(fifo) and not os.path.isfile(fifo)  # still the FIFO, and its reader got the file
    assert got
    (tmp_path / "streamed.exr").write_bytes(got[0])
    assert exr_content(tmp_path / "streamed.exr") == exr_content(tmp_path / "one.0003.exr")
    assert _temps(out) == []


def test_parallel_no_clobber_has_exactly_one_winner(tmp_path):
    fg, bg = _shot(tmp_path, frames=4)
    out = tmp_path / "o.####.exr"
    args = ["over", fg, bg, "--parallel", "2", "--no-clobber", "-o", out]
    env = {"RGBAZ_TEST_COMMIT_DELAY": "1.5"}  # both runs hold their finished frames at the same moment
    a, b = _start(args, env), _start(args, env)
    ra, rb = a.communicate(timeout=120), b.communicate(timeout=120)
    done = 0
    for _, err in (ra, rb):
        summary = err.decode().strip().splitlines()[-1]
        done += int(re.search(r": (\d+) done", summary).group(1))
    assert done == 4, (ra, rb)  # each frame was made by exactly one of the two runs
    assert sorted([a.returncode, b.returncode]) == [0, 2] or {a.returncode, b.returncode} == {2}, (ra, rb)
    assert _temps(tmp_path) == []


def test_one_frame_with_parallel_is_the_single_frame_command(tmp_path):
    fg, bg = _shot(tmp_path, frames=1)
    one = fg.replace("####", "0001")
    r = run_rgbaz("over", one, bg, "--parallel", "2", "-o", tmp_path / "p.exr")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert run_rgbaz("over", one, bg, "-o", tmp_path / "s.exr").returncode == 0
    assert exr_content(tmp_path / "p.exr") == exr_content(tmp_path / "s.exr")
    d = run_rgbaz("diff", one, bg, "--fail", "inf", "--parallel", "2")
    s = run_rgbaz("diff", one, bg, "--fail", "inf")
    assert (d.returncode, d.stdout, d.stderr) == (s.returncode, s.stdout, s.stderr) and d.returncode == 0, d.stderr


def test_sigterm_under_parallel_stops_at_once(tmp_path):
    fg, bg = _shot(tmp_path, frames=22)
    out = tmp_path / "out"
    out.mkdir()
    # each frame holds 1 s before its rename: finishing the shot would take 10 s more
    proc = _start(["over", fg, bg, "--parallel", "2", "-o", out / "o.####.exr"], {"RGBAZ_TEST_COMMIT_DELAY": "1"})
    workers = _workers(proc.pid, 2)
    lines = _wait_line(proc.stderr, lambda ln: " done " in ln)
    t = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    rc = proc.wait(timeout=60)
    took = time.perf_counter() - t
    rest = proc.stderr.read().decode()
    assert rc == 143, rest
    assert took < 6.0, f"{took:.1f} s to stop"
    assert [ln for ln in rest.splitlines() if ln.strip()] == _errors(rest) and len(_errors(rest)) == 1, rest
    assert "terminated (SIGTERM)" in rest and "Traceback" not in rest
    assert len(list(out.glob("o.*.exr"))) < 22, "it finished the shot first"
    assert len(lines) < 22
    time.sleep(0.5)
    assert not [w for w in workers if w.is_running() and w.status() != psutil.STATUS_ZOMBIE]
    assert _temps(out) == []  # the workers' temporary files went with them


def test_sigkill_of_the_parent_ends_the_workers(tmp_path):
    fg, bg = _shot(tmp_path, frames=22)
    proc = _start(["over", fg, bg, "--parallel", "2", "-o", tmp_path / "o.####.exr"],
                  {"RGBAZ_TEST_COMMIT_DELAY": "0.5"})
    _workers(proc.pid, 2)
    time.sleep(0.5)
    children = psutil.Process(proc.pid).children(recursive=True)  # the workers and the resource tracker
    assert len(children) >= 2
    proc.kill()
    proc.wait(30)
    gone, alive = psutil.wait_procs(children, timeout=10)
    assert not alive, [(_cmdline(p), p.status()) for p in alive]


def test_a_stale_staging_folder_is_removed_by_a_later_run(tmp_path):
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f".rgbaz-staging-{dead.pid}-0123abcd"
    stale.mkdir()
    (stale / "o.0001.exr").write_bytes(b"half")
    old = time.time() - 3600
    os.utime(stale / "o.0001.exr", (old, old))
    os.utime(stale, (old, old))
    fresh = tmp_path / f".rgbaz-staging-{os.getpid()}-0123abce"  # a live run's: kept
    fresh.mkdir()
    os.utime(fresh, (old, old))
    fg, bg = _shot(tmp_path, frames=1)
    r = run_rgbaz("over", fg.replace("####", "0001"), bg, "-o", tmp_path / "o.exr")
    assert r.returncode == 0, r.stderr
    assert not stale.exists() and fresh.exists()


def test_a_killed_worker_fails_no_frame(tmp_path):
    fg, bg = _shot(tmp_path, frames=14)
    out = tmp_path / "out"
    out.mkdir()
    log = tmp_path / "log.jsonl"
    proc = _start(["over", fg, bg, "--parallel", "2", "-o", out / "o.####.exr", "--json-log", log],
                  {"RGBAZ_TEST_COMMIT_DELAY": "0.3"})
    workers = _workers(proc.pid, 2)
    _wait_line(proc.stderr, lambda ln: " done " in ln)
    workers[0].kill()
    _, err = proc.communicate(timeout=120)
    err = err.decode()
    assert proc.returncode == 0, err
    assert sorted(p.name for p in out.glob("o.*.exr")) == [f"o.{f:04d}.exr" for f in range(1, 15)]
    assert sorted(json.loads(x)["frame"] for x in log.read_text().splitlines()) == list(range(1, 15))
    assert _temps(out) == []  # the killed worker's temporary file was removed by the run




def test_parallel_full_disk_names_the_output(tiny_fs, tmp_path):
    fg, bg = _shot(tmp_path, frames=2)
    fill_disk(tiny_fs)
    r = run_rgbaz("over", fg, bg, "--parallel", "2", "-o", tiny_fs / "o.####.exr")
    assert r.returncode == 1, r.stderr
    errors = _errors(r.stderr)
    assert errors and all(str(tiny_fs / "o.000") in e for e in errors), r.stderr
    assert "staging" not in r.stderr and ".tmp" not in r.stderr
    assert [n for n in os.listdir(tiny_fs) if n != "filler"] == []


# --------------------------------------------------------------------------- 3: Dask

@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as c:
        yield c


def test_dask_resolves_relative_paths_on_the_client(tmp_path, cluster):
    _shot(tmp_path, frames=3)
    log = "log.jsonl"
    (tmp_path / "sub").mkdir()
    r = run_rgbaz("over", "fg.####.exr", "bg.exr", "--scheduler", cluster.scheduler_address, "-o",
                  "sub/o.####.exr", "--json-log", log, cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "sub").glob("o.*.exr")) == [f"o.{f:04d}.exr" for f in (1, 2, 3)]
    records = [json.loads(x) for x in (tmp_path / log).read_text().splitlines()]
    assert sorted(x["output"] for x in records) == [f"sub/o.{f:04d}.exr" for f in (1, 2, 3)]  # as given
    assert records[0]["inputs"][0].startswith("fg.")
    # one frame (no pattern) on the cluster says what the single-frame command says: nothing
    r = run_rgbaz("over", "fg.0001.exr", "bg.exr", "--scheduler", cluster.scheduler_address, "-o", "one.exr",
                  cwd=tmp_path, timeout=120)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert (tmp_path / "one.exr").exists()


class _FakeServer:
    """A TCP server on 127.0.0.1 that accepts and then stays silent or answers ``reply``; it stops
    itself after ``life`` seconds (and when the test ends)."""

    def __init__(self, reply: bytes | None = None, life: float = 60.0):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.reply, self.until = reply, time.time() + life
        self.conns = []
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self):
        while time.time() < self.until:
            try:
                c, _ = self.sock.accept()
            except (TimeoutError, OSError):
                continue
            self.conns.append(c)
            if self.reply:
                try:
                    c.sendall(self.reply)
                except OSError:
                    pass
        self.close()

    def close(self):
        self.until = 0
        for c in self.conns:
            c.close()
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@pytest.mark.parametrize("reply", [None, b"HTTP/1.0 400 Bad request\r\n\r\n", b"\x10" + b"\0" * 7],
                         ids=["silent", "http", "bytes"])
def test_scheduler_that_is_not_dask_fails_in_seconds(tmp_path, reply):
    pytest.importorskip("distributed")
    fg, bg = _shot(tmp_path, frames=2)
    with _FakeServer(reply) as server:
        t = time.perf_counter()
        r = run_rgbaz("over", fg, bg, "--scheduler", f"tcp://127.0.0.1:{server.port}", "-o", tmp_path / "o.####.exr",
                      timeout=60, env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"})
        took = time.perf_counter() - t
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Dask scheduler" in r.stderr and "memory" not in r.stderr and "Traceback" not in r.stderr
    assert took < 20, took


def test_scheduler_deadline_is_ten_seconds(tmp_path):
    pytest.importorskip("distributed")
    fg, bg = _shot(tmp_path, frames=2)
    with _FakeServer(None) as server:
        t = time.perf_counter()
        r = run_rgbaz("over", fg, bg, "--scheduler", f"127.0.0.1:{server.port}", "-o", tmp_path / "o.####.exr",
                      timeout=60)
        took = time.perf_counter() - t
    assert r.returncode == 1 and "within 10 s" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert 9 < took < 25, took


@pytest.mark.parametrize("address", ["notanaddress", "", "tcp://host:99999", "foo://x:1"])
def test_bad_scheduler_address_is_a_usage_error(tmp_path, address):
    pytest.importorskip("distributed")
    fg, bg = _shot(tmp_path, frames=2)
    r = run_rgbaz("over", fg, bg, "--scheduler", address, "-o", tmp_path / "o.####.exr", "--json-log",
                  tmp_path / "log")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "--scheduler" in r.stderr, r.stderr
    assert not (tmp_path / "log").exists() and not list(tmp_path.glob("o.*"))  # before any work


# --------------------------------------------------------------------------- 4: nothing hangs

def test_pipeline_ends_when_its_writer_thread_fails():
    """The reporter (on the writer thread) raises at the first frame: the run ends, it does not wait for
    a buffer that thread will never give back."""
    from rgbaz.shot.commands import StaticCache
    from rgbaz.shot.runner import run_pipeline
    from rgbaz.shot.task import DONE, FrameTask, Outcome

    class Boom(Exception):
        pass

    def on_outcome(o):
        time.sleep(0.5)  # meanwhile this thread computes the next frames and waits for a buffer
        raise Boom()

    items = [Outcome(1, 1, 8, DONE, [], None)]
    items += [FrameTask("diff", f, f, 8, ("a.exr", "b.exr"), None) for f in range(2, 9)]
    err = []
    t = threading.Thread(target=lambda: _catch(err, run_pipeline, items, on_outcome, StaticCache()), daemon=True)
    t.start()
    t.join(20)
    assert not t.is_alive(), "the pipeline hung"
    assert err and isinstance(err[0], Boom)


def _catch(into, fn, *args):
    try:
        fn(*args)
    except BaseException as e:  # noqa: BLE001
        into.append(e)


@pytest.mark.parametrize("attempt", range(4))
def test_json_log_on_a_full_device_ends_a_pipelined_shot(tmp_path, attempt):
    fg, bg = _shot(tmp_path, frames=6)
    r = run_rgbaz("over", fg, bg, "-o", tmp_path / "o.####.exr", "--json-log", "/dev/full", timeout=60)
    assert r.returncode == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert "Traceback" not in r.stderr
    assert "/dev/full: cannot write the JSON log: No space left on device" in r.stderr
    assert lines[-1].startswith("rgbaz: over: ") and "/dev/full" in lines[-1] and lines[-1].endswith("exit 1")


def test_json_log_on_a_full_device_in_parallel(tmp_path):
    fg, bg = _shot(tmp_path, frames=6)
    r = run_rgbaz("over", fg, bg, "--parallel", "2", "-o", tmp_path / "o.####.exr", "--json-log", "/dev/full",
                  timeout=60)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines()[-1].endswith("exit 1") and "/dev/full" in r.stderr.strip().splitlines()[-1]


def test_a_closed_stderr_does_not_stop_the_work(tmp_path):
    a = write_seq(tmp_path, "a", range(1, 41), seed=1)
    b = write_seq(tmp_path, "b", range(1, 41), seed=2)
    r_fd, w_fd = os.pipe()
    proc = _start(["comp", a, b, "-o", tmp_path / "x.####.exr"], stdout=w_fd, stderr=w_fd)
    os.close(w_fd)
    with os.fdopen(r_fd, "rb") as reader:
        first = reader.readline()  # what `2>&1 | head -1` reads; then the reader is gone
    assert first
    rc = proc.wait(timeout=120)
    assert rc == 0
    assert len(list(tmp_path.glob("x.*.exr"))) == 40


def test_single_frame_json_log_is_checked_before_any_work(tmp_path):
    fg, bg = _shot(tmp_path, frames=1)
    one = fg.replace("####", "0001")
    r = run_rgbaz("over", one, bg, "-o", tmp_path / "o.exr", "--json-log", tmp_path / "no" / "log.json")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert str(tmp_path / "no" / "log.json") in r.stderr and "JSON log" in r.stderr
    assert not (tmp_path / "o.exr").exists()
    r = run_rgbaz("over", one, bg, "-o", tmp_path / "o.exr", "--json-log", "/dev/full")
    assert r.returncode == 1 and r.stderr.strip().splitlines() == [
        "rgbaz: error: /dev/full: cannot write: No space left on device"], r.stderr
    # and a shot's
    r = run_rgbaz("over", fg, bg, "-o", tmp_path / "s.####.exr", "--json-log", tmp_path / "no" / "log.json")
    assert r.returncode == 2 and "JSON log" in r.stderr and not list(tmp_path.glob("s.*")), r.stderr


def test_single_frame_json_log_on_a_full_disk_leaves_no_empty_log(tiny_fs, tmp_path):
    fg, bg = _shot(tmp_path, frames=1)
    fill_disk(tiny_fs)
    r = run_rgbaz("over", fg.replace("####", "0001"), bg, "-o", tmp_path / "o.exr", "--json-log", tiny_fs / "log")
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1 and str(tiny_fs / "log") in r.stderr, \
        r.stderr
    assert sorted(os.listdir(tiny_fs)) == ["filler"]
    # a shot's log that cannot take its first line is not left empty either
    r = run_rgbaz("over", fg, bg, "-o", tmp_path / "s.####.exr", "--json-log", tiny_fs / "log")
    assert r.returncode == 1 and str(tiny_fs / "log") in r.stderr, r.stderr
    assert sorted(os.listdir(tiny_fs)) == ["filler"]


def test_card_shot_with_json_log_on_a_full_device(tmp_path):
    from test_cards import CAM90, write_png, write_reference

    like = write_reference(tmp_path / "like.exr", CAM90, CAM90.display_window)
    write_png(tmp_path / "a.png", np.full((4, 4, 4), 200, np.uint8))
    r = run_rgbaz("card", tmp_path / "a.png", "--like", like, "--at", "0,0,10", "--frames", "1-3",
                  "-o", tmp_path / "c.####.exr", "--json-log", "/dev/full", timeout=60)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("rgbaz: card: ") and "/dev/full" in last and last.endswith("exit 1"), r.stderr
