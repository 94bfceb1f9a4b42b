"""card and cards as shot commands (rgbaz.shot): every executor gives the same bytes, and no card
output may overwrite what the command reads."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from conftest import run_rgbaz
from test_cards import CAM90, write_png, write_reference


def _scene(tmp_path):
    for f in range(1, 5):
        write_reference(tmp_path / f"like.{f:04d}.exr", CAM90, CAM90.display_window)
    rng = np.random.default_rng(3)
    write_png(tmp_path / "a.png", (rng.random((12, 16, 4)) * 255).astype(np.uint8))
    for k in range(1, 3):
        write_png(tmp_path / f"fire.{k:02d}.png", (rng.random((6, 6, 4)) * 255).astype(np.uint8))
    (tmp_path / "p.csv").write_text("1,0,0,10\n4,2,1,12\n")
    cards = [{"image": "a.png", "at": [0, 0, 10], "size": 3},
             {"loop": "fire.##.png", "path": "p.csv", "size": 1.5, "facing": "cylindrical"}]
    (tmp_path / "c.json").write_text(json.dumps(cards))
    return tmp_path


def _data(path):
    from rgbaz.io import read

    layer = read(str(path))
    if hasattr(layer, "offsets"):
        return layer.offsets.tobytes() + layer.rgba.tobytes() + layer.z.tobytes()
    return layer.rgba.tobytes() + layer.z.tobytes()


@pytest.mark.parametrize("deep", [False, True])
def test_card_shot_under_parallel_is_the_pipeline_bytes(tmp_path, deep):
    d = _scene(tmp_path)
    base = ["cards", d / "c.json", "--like", d / "like.####.exr", "--frames", "1-4"] + (["--deep"] if deep else [])
    r = run_rgbaz(*base, "-o", d / "one.####.exr")
    assert r.returncode == 0, r.stderr
    r = run_rgbaz(*base, "--parallel", "2", "-o", d / "par.####.exr")
    assert r.returncode == 0, r.stderr
    assert "4 done" in r.stderr.strip().splitlines()[-1]
    for f in range(1, 5):
        # the same files, header included (the command line differs only in the output's name)
        assert _data(d / f"par.{f:04d}.exr") == _data(d / f"one.{f:04d}.exr")
    assert not [p for p in os.listdir(d) if p.startswith(".rgbaz")]


def test_card_shot_on_a_dask_cluster_is_the_single_process_bytes(tmp_path):
    distributed = pytest.importorskip("distributed")
    from rgbaz.shot import ShotRequest, plan, run_items
    from rgbaz.shot.task import DONE

    from rgbaz.ops.cardspec import read_card_list
    from rgbaz.ops.cards import Quality

    d = _scene(tmp_path)

    def request(out):
        return ShotRequest("cards", [], str(d / out), files=dict(like=str(d / "like.####.exr")), frames="1-4",
                           options=dict(specs=read_card_list(str(d / "c.json")), time=None, subframes=None,
                                        quality=Quality(), write_options=dict(colour_type="half")))

    serial = []
    run_items(plan(request("one.####.exr")).items, serial.append, scheduler="serial")
    assert {o.status for o in serial} == {DONE}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as c, distributed.Client(c) as client:
        outcomes = []
        run_items(plan(request("dask.####.exr")).items, outcomes.append, scheduler="dask", address=client)
        assert sorted(o.frame for o in outcomes) == [1, 2, 3, 4] and {o.status for o in outcomes} == {DONE}
        # and through the command line
        r = run_rgbaz("cards", d / "c.json", "--like", d / "like.####.exr", "--frames", "1-4",
                      "--scheduler", c.scheduler_address, "-o", d / "cli.####.exr", timeout=300)
        assert r.returncode == 0 and "4 done" in r.stderr, r.stderr
    for f in range(1, 5):
        assert _data(d / f"dask.{f:04d}.exr") == _data(d / f"one.{f:04d}.exr")
        assert _data(d / f"cli.{f:04d}.exr") == _data(d / f"one.{f:04d}.exr")


@pytest.mark.parametrize("case", ["like-single", "like-shot", "texture-single", "texture-shot", "loop-sprite",
                                  "card-list", "keyframes", "through-a-link", "json-log"])
def test_card_output_naming_an_input_is_refused_before_any_work(tmp_path, case):
    d = _scene(tmp_path)
    at = ["--at", "0,0,10"]
    if case == "like-single":
        args = ["card", d / "a.png", "--like", d / "like.0001.exr", *at, "-o", d / "like.0001.exr"]
    elif case == "like-shot":  # every frame's output is its own reference
        args = ["card", d / "a.png", "--like", d / "like.####.exr", *at, "--frames", "1-3",
                "-o", d / "like.####.exr"]
    elif case == "texture-single":
        args = ["card", d / "a.png", "--like", d / "like.0001.exr", *at, "-o", d / "a.png"]
    elif case == "texture-shot":  # frame 2 of the output is the card list's second sprite
        args = ["cards", d / "c.json", "--like", d / "like.####.exr", "--frames", "1-3", "-o", d / "fire.##.png"]
    elif case == "loop-sprite":  # frame 2 of the output is a sprite that frame 3 shows
        args = ["card", "--loop", d / "fire.##.png", "--like", d / "like.####.exr", *at, "--frames", "2-4",
                "-o", d / "fire.##.png"]
    elif case == "card-list":  # a name without an extension is written as EXR: a list can be named so
        (d / "clist").write_text((d / "c.json").read_text())
        args = ["cards", d / "clist", "--like", d / "like.0001.exr", "-o", d / "clist", "--frames", "1"]
    elif case == "keyframes":
        (d / "keys").write_text("1,0,0,10\n4,2,1,12\n")
        args = ["card", d / "a.png", "--like", d / "like.0001.exr", "--path", d / "keys", "--time", "1",
                "-o", d / "keys"]
    elif case == "json-log":  # the JSON log is written too
        args = ["card", d / "a.png", "--like", d / "like.####.exr", *at, "--frames", "1-2", "--json-log", d / "a.png",
                "-o", d / "o.####.exr"]
    else:
        os.symlink(d, d / "alias")
        args = ["card", d / "a.png", "--like", d / "like.####.exr", *at, "--frames", "1-4",
                "-o", d / "alias" / "like.####.exr"]
    keep = {p: p.read_bytes() for p in d.iterdir() if p.is_file()}
    r = run_rgbaz(*args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "names the input" in lines[0] and "would overwrite" in lines[0], r.stderr
    assert {p: p.read_bytes() for p in d.iterdir() if p.is_file()} == keep  # nothing written, nothing new
