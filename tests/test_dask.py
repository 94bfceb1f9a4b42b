"""Frames on a Dask distributed cluster (rgbaz[dask]): the tests start a LocalCluster themselves."""
from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from conftest import run_rgbaz
from rgbaz.io import write_layer
from test_shot import data, layer, write_seq

distributed = pytest.importorskip("distributed")

from rgbaz.shot import ShotRequest, plan, run_items  # noqa: E402
from rgbaz.shot.task import DONE, FAILED  # noqa: E402

#: the full `make test` only: `make test-fast` is the quick loop (README)
pytestmark = pytest.mark.slow

W = __import__("rgbaz.core.model", fromlist=["Window"]).Window(0, 0, 511, 255)


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as c, distributed.Client(c) as client:
        client.run(lambda: __import__("rgbaz.shot.commands"))  # worker start-up outside the timed tests
        yield c, client


def _shot(tmp_path, frames=8, window=W):
    fg = write_seq(tmp_path, "fg", range(1, frames + 1), seed=1, window=window)
    bg = tmp_path / "bg.exr"
    write_layer(layer(np.random.default_rng(2), window=window), str(bg))
    return fg, str(bg)


def _request(fg, bg, out):
    return ShotRequest("comp", [fg, bg], str(out), options=dict(read_options={}, write_options={}))


def _leftovers(folder):
    return [p.name for p in folder.iterdir() if p.name.startswith(".rgbaz")]


def test_dask_outputs_are_the_single_process_bytes(tmp_path, cluster):
    _, client = cluster
    fg, bg = _shot(tmp_path)
    single = []
    run_items(plan(_request(fg, bg, tmp_path / "one.####.exr")).items, single.append, scheduler="serial")
    outcomes = []
    run_items(plan(_request(fg, bg, tmp_path / "dask.####.exr")).items, outcomes.append, scheduler="dask",
              address=client)
    assert sorted(o.frame for o in outcomes) == list(range(1, 9)) and {o.status for o in outcomes} == {DONE}
    assert all(o.timings and o.seconds > 0 for o in outcomes)  # timings come back from the workers
    for f in range(1, 9):
        assert data(tmp_path / f"dask.{f:04d}.exr") == data(tmp_path / f"one.{f:04d}.exr")
    assert not _leftovers(tmp_path)


def test_a_frame_error_is_that_frames_failure(tmp_path, cluster):
    c, client = cluster
    fg, bg = _shot(tmp_path, frames=4)
    with open(tmp_path / "fg.0003.exr", "r+b") as fh:
        fh.truncate(300)
    outcomes = []
    done = threading.Event()

    def go():
        run_items(plan(_request(fg, bg, tmp_path / "o.####.exr")).items, outcomes.append, scheduler="dask",
                  address=client)
        done.set()

    threading.Thread(target=go, daemon=True).start()
    assert done.wait(60), "the run hung"
    by = {o.frame: o for o in outcomes}
    assert by[3].status == FAILED and "fg.0003.exr" in by[3].error and by[3].exit_code == 2
    assert all(by[f].status == DONE for f in (1, 2, 4))

    # the same through the command line: --scheduler ADDRESS, one summary, exit 2
    p = run_rgbaz("comp", fg, bg, "--scheduler", c.scheduler_address, "-o", tmp_path / "cli.####.exr",
                  "--json-log", tmp_path / "log.jsonl", timeout=120)
    assert p.returncode == 2, p.stderr
    assert "3 done" in p.stderr and "1 failed (3: " in p.stderr
    assert len(open(tmp_path / "log.jsonl").read().splitlines()) == 4
    for f in (1, 2, 4):
        assert data(tmp_path / f"cli.{f:04d}.exr") == data(tmp_path / f"o.{f:04d}.exr")


def test_unreachable_scheduler_is_one_line(tmp_path):
    fg, bg = _shot(tmp_path, frames=2, window=type(W)(0, 0, 7, 7))
    p = run_rgbaz("over", fg, bg, "--scheduler", "tcp://127.0.0.1:9", "-o", tmp_path / "o.####.exr", timeout=120,
                  env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"})
    assert p.returncode == 1 and p.stderr.count("\n") == 1 and "Dask scheduler" in p.stderr


# last: the cluster has one worker less until the nanny restarts it
def test_a_killed_worker_has_its_frames_rerun(tmp_path, cluster):
    _, client = cluster
    fg, bg = _shot(tmp_path, frames=10)
    run_items(plan(_request(fg, bg, tmp_path / "one.####.exr")).items, lambda o: None, scheduler="serial")
    pids = list(client.run(os.getpid).values())
    outcomes, killed = [], []

    def on_outcome(o):
        outcomes.append(o)
        if not killed:  # the other worker is in the middle of a frame: kill it
            victim = pids[0]
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    t = time.perf_counter()
    run_items(plan(_request(fg, bg, tmp_path / "dask.####.exr")).items, on_outcome, scheduler="dask",
              address=client)
    assert time.perf_counter() - t < 60
    assert killed
    assert sorted(o.frame for o in outcomes) == list(range(1, 11)), [(o.frame, o.status, o.error) for o in outcomes]
    assert {o.status for o in outcomes} == {DONE}, [(o.frame, o.error) for o in outcomes if o.status != DONE]
    for f in range(1, 11):
        assert data(tmp_path / f"dask.{f:04d}.exr") == data(tmp_path / f"one.{f:04d}.exr")
    assert not _leftovers(tmp_path)  # nothing half-written from the killed attempt
