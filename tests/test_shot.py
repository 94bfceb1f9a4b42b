"""Shots: frame patterns on every command, static inputs, gaps, missing frames, resume, the JSON log,
the pipeline's bounded buffers and byte-identical outputs whatever the scheduler."""
from __future__ import annotations

import json
import os
import threading
import time

import numpy as np
import pytest

from conftest import cli, exr_content, run_rgbaz
from rgbaz.io import write_layer
from rgbaz.core.model import Layer, Window
from rgbaz.shot import PROGRESS_RE, ShotRequest, plan, run_items
from rgbaz.shot import commands as shot_commands
from rgbaz.shot.commands import StaticCache
from rgbaz.shot.runner import run_pipeline
from rgbaz.shot.task import DONE, FrameTask

DISPLAY = Window(0, 0, 23, 15)


def layer(rng, *, z=True, half=True, window=DISPLAY):
    h, w = window.shape
    a = rng.uniform(0, 1, (h, w, 1))
    rgba = np.concatenate([rng.uniform(0, 1, (h, w, 3)) * a, a], axis=2)
    rgba[rng.uniform(0, 1, (h, w)) < 0.2] = 0
    return Layer(rgba=rgba.astype(np.float16 if half else np.float32),
                 z=rng.uniform(1, 10, (h, w)).astype(np.float32) if z else None,
                 data_window=window, display_window=DISPLAY,
                 channel_types={**{c: "half" if half else "float" for c in "RGBA"}, **({"Z": "float"} if z else {})})


def write_seq(folder, stem, frames, seed=0, **kw):
    rng = np.random.default_rng(seed)
    for f in frames:
        write_layer(layer(rng, **kw), str(folder / f"{stem}.{f:04d}.exr"))
    return str(folder / f"{stem}.####.exr")




def data(path) -> bytes:
    return exr_content(path)  # the rgbaz:commandLine attribute differs between the runs compared


@pytest.fixture
def shot(tmp_path):
    fg = write_seq(tmp_path, "fg", range(1, 6), seed=1)
    bg = tmp_path / "bg.exr"
    write_layer(layer(np.random.default_rng(2)), str(bg))
    return tmp_path, fg, str(bg)


def test_a_shot_is_the_single_frame_commands(shot, capsys):
    d, fg, bg = shot
    code, _, err = cli(capsys, "over", fg, bg, "-o", d / "out.####.exr")
    assert code == 0, err
    for f in range(1, 6):
        code, _, one_err = cli(capsys, "over", d / f"fg.{f:04d}.exr", bg, "-o", d / "one.exr")
        assert code == 0 and one_err == "" and data(d / "one.exr") == data(d / f"out.{f:04d}.exr")
    lines = [line for line in err.splitlines() if line.startswith("rgbaz: frame ")]
    assert len(lines) == 5 and all(PROGRESS_RE.match(line) for line in lines)
    assert "5 of 5 frames (1-5): 5 done" in err


@pytest.mark.parametrize("name", ["fg.%04d.exr", "fg.@@@@.exr", "fg.1-5####.exr", "fg.$F4.exr"])
def test_pattern_forms(shot, capsys, name):
    d, _, bg = shot
    code, _, err = cli(capsys, "over", d / name, bg, "-o", d / "o.%04d.exr")
    assert code == 0, err
    assert sorted(p.name for p in d.glob("o.*.exr")) == [f"o.{f:04d}.exr" for f in range(1, 6)]


def test_static_input_is_read_once(shot):
    d, fg, bg = shot
    p = plan(ShotRequest("over", [fg, bg], str(d / "o.####.exr"), options=dict(write_options={})))
    assert p.shot and len(p.tasks) == 5 and all(bg in t.static for t in p.tasks)
    cache = StaticCache()
    outcomes = []
    run_items(p.items, outcomes.append, scheduler="pipeline", cache=cache)
    assert [o.status for o in outcomes] == [DONE] * 5
    assert (cache.reads, cache.hits) == (1, 4)


def test_frames_and_gaps(shot, capsys):
    d, fg, bg = shot
    os.remove(d / "fg.0003.exr")
    code, _, err = cli(capsys, "over", fg, bg, "-o", d / "out.####.exr", "--json-log", d / "log.jsonl")
    assert code == 2
    assert "fg.0003.exr: no such file" in err and "1 missing an input (3)" in err
    assert sorted(p.name for p in d.glob("out.*.exr")) == [f"out.{f:04d}.exr" for f in (1, 2, 4, 5)]
    log = [json.loads(line) for line in open(d / "log.jsonl")]
    assert [r["status"] for r in log] == ["done", "done", "missing", "done", "done"]
    assert {"frame", "inputs", "output", "seconds", "warnings", "status"} <= set(log[0])
    assert log[2]["inputs"] == [str(d / "fg.0003.exr"), bg] and log[0]["output"] == str(d / "out.0001.exr")

    code, _, err = cli(capsys, "over", fg, bg, "-o", d / "skip.####.exr", "--missing", "skip")
    assert code == 0 and "1 skipped (3)" in err and not (d / "skip.0003.exr").exists()

    code, _, err = cli(capsys, "over", fg, bg, "-o", d / "black.####.exr", "--missing", "black")
    assert code == 0, err
    cli(capsys, "over", bg, "-o", d / "bg_only.exr")
    assert data(d / "black.0003.exr") == data(d / "bg_only.exr")  # an empty layer over bg is bg

    code, _, err = cli(capsys, "over", fg, bg, "--frames", "2,4-5", "-o", d / "some.####.exr")
    assert code == 0 and sorted(p.name for p in d.glob("some.*")) == ["some.0002.exr", "some.0004.exr",
                                                                      "some.0005.exr"]


def test_huge_frame_list_is_a_quick_error(shot):
    d, fg, bg = shot
    t = time.perf_counter()
    p = run_rgbaz("over", fg, bg, "--frames", "1-99999999", "-o", d / "o.####.exr")
    assert p.returncode == 2 and p.stderr.count("\n") == 1
    assert "1-99999999: more than 100000 frames" in p.stderr and "fg.####.exr has 1-5" in p.stderr
    p = run_rgbaz("over", fg, bg, "--frames", "1-200000", "-o", d / "o.####.exr")
    assert p.returncode == 2 and "is 200000 frames" in p.stderr and "fg.####.exr has 1-5" in p.stderr
    p = run_rgbaz("blur", d / "fg.####.exr", "--frames", "1-99999999", "-o", d / "b.exr")
    assert p.returncode == 2 and "fg.####.exr has 1-5" in p.stderr
    assert time.perf_counter() - t < 20  # two process start-ups, no list of a hundred million names


def test_skip_existing_resumes(shot, capsys):
    d, fg, bg = shot
    assert cli(capsys, "over", fg, bg, "-o", d / "o.####.exr")[0] == 0
    os.remove(d / "o.0004.exr")
    before = {f: os.stat(d / f"o.{f:04d}.exr").st_mtime_ns for f in (1, 2, 3, 5)}
    code, _, err = cli(capsys, "over", fg, bg, "-o", d / "o.####.exr", "--skip-existing", "--json-log",
                       d / "log.jsonl")
    assert code == 0, err
    assert [json.loads(line)["status"] for line in open(d / "log.jsonl")] == ["skipped"] * 3 + ["done", "skipped"]
    assert {f: os.stat(d / f"o.{f:04d}.exr").st_mtime_ns for f in (1, 2, 3, 5)} == before


def test_failed_frames_do_not_stop_the_run(shot, capsys):
    d, fg, bg = shot
    with open(d / "fg.0002.exr", "r+b") as fh:  # damaged: bad input, exit 2
        fh.truncate(200)
    os.mkdir(d / "o.0004.exr")  # a folder where the frame's output goes: a bad output name (exit 2)
    code, _, err = cli(capsys, "over", fg, bg, "-o", d / "o.####.exr")
    assert code == 2
    summary = err.strip().splitlines()[-1]
    assert "3 done" in summary and "2 failed" in summary and "2: " in summary and "4: " in summary
    assert err.count("rgbaz: error: frame 2:") == 1 and err.count("rgbaz: error: frame 4:") == 1
    os.replace(d / "fg.0001.exr", d / "keep.exr")
    os.replace(d / "fg.0003.exr", d / "fg.0002.exr")
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full to fail a write with")
    os.rmdir(d / "o.0004.exr")
    os.symlink("/dev/full", d / "o.0004.exr")  # written through to a full device: a failure while working
    code, _, err = cli(capsys, "over", fg, bg, "--frames", "2,4-5", "-o", d / "o.####.exr")
    assert code == 1, err  # only the write failed: exit 1
    assert "frame 4:" in err and os.path.islink(d / "o.0004.exr")
    assert not [p for p in d.iterdir() if p.name.startswith(".rgbaz")]  # nothing half-written left


def test_usage_errors(shot, capsys):
    d, fg, bg = shot
    for args, what in [
        (("over", fg, bg, "-o", d / "one.exr"), "give -o a frame pattern"),
        (("over", fg, bg, "-o", fg), "overwrite the input"),
        (("over", fg, bg, "-o", "-"), "standard output"),
        (("over", fg, d / "nope.exr", "-o", d / "o.####.exr"), "nope.exr: no such file"),
        (("over", d / "x.####.exr", bg, "-o", d / "o.####.exr"), "no frames of it on disk"),
        (("over", fg, bg, "--frames", "1-x", "-o", d / "o.####.exr"), "bad frame list"),
        (("over", fg, bg, "--parallel", "2", "--scheduler", "tcp://127.0.0.1:1", "-o", d / "o.####.exr"),
         "give one"),
        (("diff", fg, bg, "--missing", "black"), "is not one of 'error', 'skip'"),  # not offered
        (("diff", fg, bg, "--skip-existing"), "No such option"),  # diff writes nothing
        (("over", bg, bg, "--frames", "1-3", "-o", d / "o.exr"), "no input or -o is a frame pattern"),
    ]:
        code, _, err = cli(capsys, *args)
        assert code == 2 and err.count("\n") == 1 and what in err, (args, err)
    assert not list(d.glob("o.*"))
    cli(capsys, "over", fg, bg, "-o", d / "o.####.exr")
    code, _, err = cli(capsys, "over", fg, bg, "-o", d / "o.####.exr", "--no-clobber")
    assert code == 2 and "5 failed" in err


def test_side_outputs_and_plain_json_log(shot, capsys):
    d, fg, bg = shot
    code, _, err = cli(capsys, "comp", fg, bg, "--debug-coverage", d / "cov.####.exr", "-o", d / "o.####.exr")
    assert code == 0, err
    assert sorted(p.name for p in d.glob("cov.*")) == [f"cov.{f:04d}.exr" for f in range(1, 6)]
    code, _, err = cli(capsys, "comp", fg, bg, "--debug-coverage", d / "cov.exr", "-o", d / "o.####.exr")
    assert code == 2 and "--debug-coverage" in err and not (d / "cov.exr").exists()
    code, _, err = cli(capsys, "over", d / "fg.0001.exr", bg, "-o", d / "one.exr", "--json-log", d / "one.jsonl")
    assert code == 0 and err == ""
    (rec,) = [json.loads(line) for line in open(d / "one.jsonl")]
    assert rec["status"] == "done" and rec["output"] == str(d / "one.exr") and rec["frame"] is None
    code, _, err = cli(capsys, "over", d / "nope.exr", bg, "-o", d / "two.exr", "--json-log", d / "two.jsonl")
    assert code == 2 and json.loads(open(d / "two.jsonl").read())["status"] == "failed"


def test_outputs_identical_whatever_the_threads_and_workers(shot, capsys):
    d, fg, bg = shot
    runs = [("t1", ("--threads", "1")), ("t2", ("--threads", "2")), ("p2", ("--parallel", "2"))]
    for name, extra in runs:
        p = run_rgbaz("comp", fg, bg, "-o", d / f"{name}.####.exr", *extra)
        assert p.returncode == 0, p.stderr
    for f in range(1, 6):
        blobs = {data(d / f"{name}.{f:04d}.exr") for name, _ in runs}
        assert len(blobs) == 1
    assert not [p for p in d.iterdir() if p.name.startswith(".rgbaz")]  # no temporary file is left


def test_every_command_takes_patterns(tmp_path, capsys):
    d = tmp_path
    a = write_seq(d, "a", (1, 2), seed=3)
    b = write_seq(d, "b", (1, 2), seed=4)
    for cmd in ("zmin", "comp", "merge"):
        ext = "exr"
        code, _, err = cli(capsys, cmd, a, b, "-o", d / f"{cmd}.####.{ext}")
        assert code == 0, (cmd, err)
        cli(capsys, cmd, d / "a.0002.exr", d / "b.0002.exr", "-o", d / f"{cmd}_one.exr")
        assert data(d / f"{cmd}.0002.exr") == data(d / f"{cmd}_one.exr"), cmd
    code, _, err = cli(capsys, "flatten", d / "merge.####.exr", "-o", d / "flat.%04d.exr")
    assert code == 0, err
    cli(capsys, "flatten", d / "merge.0001.exr", "-o", d / "flat_one.exr")
    assert data(d / "flat.0001.exr") == data(d / "flat_one.exr")
    code, out, err = cli(capsys, "diff", a, b, "--json", "--fail", "inf")
    assert code == 0, err
    docs = [json.loads(line) for line in out.splitlines()]
    assert [x["frame"] for x in docs] == [1, 2]
    code, out, err = cli(capsys, "diff", a, a, "--fail", "0")
    assert code == 0 and out.count("frame ") == 2
    code, out, err = cli(capsys, "diff", a, b, "--fail", "0.001")
    assert code == 1 and "2 failed" in err
    code, out, err = cli(capsys, "info", a, "--header-only", "--frames", "1-3")
    assert code == 2 and "a.0003.exr: no such file" in err and out.count("a.000") >= 2


def test_blur_shots(tmp_path, capsys):
    d = tmp_path
    rng = np.random.default_rng(5)
    for f in (1, 2):
        for k in (1, 2, 3):
            write_layer(layer(rng), str(d / f"sub.{f:04d}.{k:02d}.exr"))
    # a second token names each frame's sub-frames
    code, _, err = cli(capsys, "blur", d / "sub.####.@@.exr", "--subframes", "1-3", "-o", d / "bl.####.exr")
    assert code == 0, err
    for f in (1, 2):
        cli(capsys, "blur", *[d / f"sub.{f:04d}.{k:02d}.exr" for k in (1, 2, 3)], "-o", d / "one.exr")
        assert data(d / "one.exr") == data(d / f"bl.{f:04d}.exr")
    code, _, err = cli(capsys, "blur", d / "sub.####.@@.exr", "-o", d / "disk.####.exr")  # indices on disk
    assert code == 0 and data(d / "disk.0002.exr") == data(d / "bl.0002.exr")
    # a step: frame F's sub-frames are F*N ... F*N+N-1
    for f in (1, 2):
        for k in range(3):
            os.link(d / f"sub.{f:04d}.{k + 1:02d}.exr", d / f"hi.{f * 3 + k:04d}.exr")
    code, _, err = cli(capsys, "blur", d / "hi.####.exr", "--subframes", "3", "--frames", "1-2",
                       "-o", d / "st.####.exr")
    assert code == 0, err
    assert data(d / "st.0001.exr") == data(d / "bl.0001.exr") and data(d / "st.0002.exr") == data(d / "bl.0002.exr")
    code, _, err = cli(capsys, "blur", d / "hi.####.exr", "-o", d / "x.####.exr")
    assert code == 2 and "--subframes N" in err
    # the one-output form keeps its meaning: --frames are the sub-frames
    code, _, err = cli(capsys, "blur", d / "hi.####.exr", "--frames", "3-5", "-o", d / "one2.exr")
    assert code == 0 and data(d / "one2.exr") == data(d / "bl.0001.exr")


def test_shadow_shot_with_static_receiver(tmp_path, capsys):
    rng = np.random.default_rng(6)
    write_seq(tmp_path, "c", (1, 2), seed=6)
    write_layer(layer(rng), str(tmp_path / "ground.exr"))
    cam = ("--camera-fov", "60", "--camera-matrix", "1,0,0,0,0,1,0,0,0,0,1,0,0,-2,0,1", "--light-dir", "0,-1,0",
           "--method", "flatten", "--onto", tmp_path / "ground.exr")
    code, _, err = cli(capsys, "shadow", tmp_path / "c.####.exr", *cam, "-o", tmp_path / "s.####.exr")
    assert code == 0, err
    code, _, err = cli(capsys, "shadow", tmp_path / "c.0002.exr", *cam, "-o", tmp_path / "s_one.exr")
    assert code == 0, err
    assert data(tmp_path / "s.0002.exr") == data(tmp_path / "s_one.exr")


# --------------------------------------------------------------------------- the pipeline's buffers

class _Tracker:
    def __init__(self):
        self.lock = threading.Lock()
        self.inputs = self.outputs = self.max_inputs = self.max_outputs = 0
        self.reading_threads, self.writing_threads = set(), set()


class _Buffer:
    def __init__(self, tracker, kind):
        self.tracker, self.kind = tracker, kind
        with tracker.lock:
            setattr(tracker, kind, getattr(tracker, kind) + 1)
            k = "max_" + kind
            setattr(tracker, k, max(getattr(tracker, k), getattr(tracker, kind)))

    def __del__(self):
        with self.tracker.lock:
            setattr(self.tracker, self.kind, getattr(self.tracker, self.kind) - 1)


def test_pipeline_keeps_two_buffers_and_overlaps(monkeypatch):
    tr = _Tracker()

    def read(task, cache):
        tr.reading_threads.add(threading.current_thread().name)
        time.sleep(0.01)
        return _Buffer(tr, "inputs")

    def compute(task, payload, msgs):
        time.sleep(0.02 if task.index % 3 else 0.0)
        if task.index == 4:
            raise ValueError("frame 4 breaks")
        return _Buffer(tr, "outputs")

    def write(task, result, msgs):
        tr.writing_threads.add(threading.current_thread().name)
        time.sleep(0.03 if task.index % 2 else 0.0)

    monkeypatch.setitem(shot_commands.STAGES, "fake", (read, compute, write))
    tasks = [FrameTask("fake", f, i, 12, (), None) for i, f in enumerate(range(1001, 1013), 1)]
    outcomes = []
    t = time.perf_counter()
    run_pipeline(tasks, outcomes.append, StaticCache())
    wall = time.perf_counter() - t
    assert [o.frame for o in outcomes] == list(range(1001, 1013))  # in frame order
    assert [o.status for o in outcomes].count("failed") == 1 and "frame 4 breaks" in outcomes[3].error
    assert tr.max_inputs <= 2 and tr.max_outputs <= 2 and tr.inputs == 0 and tr.outputs == 0
    assert tr.reading_threads == {"rgbaz-read"} and tr.writing_threads == {"rgbaz-write"}
    serial = sum(o.seconds for o in outcomes)
    assert wall < serial  # the stages overlapped
