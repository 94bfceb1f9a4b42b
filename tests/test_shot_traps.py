"""Smaller traps of ordinary shots (issue 21, part 6): --skip-existing skips only complete outputs and
says so in a single run's JSON log, --frames takes spaces, merge honours RGBAZ_COMPRESSION.
(A missing output folder: tests/test_no_overwrite.py.)"""
from __future__ import annotations

import json
import os

import pytest
from conftest import cli, small_layer

from rgbaz.io import write_layer
from rgbaz.io.exrheader import parse_file
from rgbaz.io.validate import is_complete
from rgbaz.core.sequence import parse_frames
from rgbaz.shot import ShotRequest, plan






@pytest.fixture
def shot(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for f in range(1, 5):
        write_layer(small_layer(f), str(tmp_path / f"fg.{f:04d}.exr"))
    write_layer(small_layer(9), str(tmp_path / "bg.exr"))
    return tmp_path


# --------------------------------------------------------------------------- --skip-existing

def test_skip_existing_skips_only_complete_outputs(shot, capsys):
    d = shot
    code, _, err = cli(capsys, "over", "fg.####.exr", "bg.exr", "--frames", "1,3", "-o", "o.####.exr")
    assert code == 0, err
    good = (d / "o.0001.exr").read_bytes()
    (d / "o.0002.exr").write_bytes(b"")  # a 0-byte output (a full disk, a killed copy)
    (d / "o.0003.exr").write_bytes((d / "o.0003.exr").read_bytes()[:300])  # a truncated one
    (d / "o.0004.exr").write_bytes(good[:4] + b"\0" * (len(good) - 4))  # a damaged header
    assert is_complete(str(d / "o.0001.exr"))
    assert not any(is_complete(str(d / f"o.{f:04d}.exr")) for f in (2, 3, 4))
    assert not is_complete(str(d)) and not is_complete(str(d / "nope.exr"))
    code, _, err = cli(capsys, "over", "fg.####.exr", "bg.exr", "-o", "o.####.exr", "--skip-existing",
                       "--json-log", "log.jsonl")
    assert code == 0, err
    assert [json.loads(line)["status"] for line in open(d / "log.jsonl")] == ["skipped", "done", "done", "done"]
    assert all(is_complete(str(d / f"o.{f:04d}.exr")) for f in range(1, 5))
    assert (d / "o.0001.exr").read_bytes() == good


def test_skip_existing_checks_other_formats_by_reading_them(shot, capsys):
    d = shot
    code, _, err = cli(capsys, "over", "fg.0001.exr", "bg.exr", "-o", "p.tif")
    assert code == 0, err
    assert is_complete(str(d / "p.tif"))
    (d / "q.tif").write_bytes((d / "p.tif").read_bytes()[:200])
    assert not is_complete(str(d / "q.tif"))


def test_blur_shot_skip_existing_remakes_an_empty_output(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for f in (1, 2):
        for k in (1, 2):
            write_layer(small_layer(10 * f + k), str(tmp_path / f"sub.{f:04d}.{k:02d}.exr"))
    (tmp_path / "b.0002.exr").write_bytes(b"")
    p = plan(ShotRequest("blur", ["sub.####.@@.exr"], "b.####.exr", skip_existing=True))
    assert len(p.tasks) == 2  # frame 2's empty output is made again, not skipped
    write_layer(small_layer(1), str(tmp_path / "b.0002.exr"))
    assert [t.frame for t in plan(ShotRequest("blur", ["sub.####.@@.exr"], "b.####.exr",
                                              skip_existing=True)).tasks] == [1]


def test_single_frame_skip_writes_its_json_log_record(shot, capsys):
    d = shot
    assert cli(capsys, "over", "fg.0001.exr", "bg.exr", "-o", "one.exr")[0] == 0
    code, _, err = cli(capsys, "over", "fg.0001.exr", "bg.exr", "-o", "one.exr", "--skip-existing",
                       "--json-log", "one.jsonl")
    assert code == 0 and err == "", err
    (rec,) = [json.loads(line) for line in open(d / "one.jsonl")]
    assert rec["status"] == "skipped" and rec["output"] == "one.exr" and rec["frame"] is None
    assert rec["inputs"] == ["fg.0001.exr", "bg.exr"] and "exists" in rec["reason"]
    # an empty output is not skipped: it is made, and the record says done
    (d / "one.exr").write_bytes(b"")
    code, _, err = cli(capsys, "over", "fg.0001.exr", "bg.exr", "-o", "one.exr", "--skip-existing",
                       "--json-log", "one.jsonl")
    assert code == 0, err
    assert json.loads(open(d / "one.jsonl").read())["status"] == "done" and is_complete(str(d / "one.exr"))


# --------------------------------------------------------------------------- --frames with spaces

def test_frame_lists_take_spaces_as_separators():
    assert parse_frames("1001 1003") == [1001, 1003]
    assert parse_frames("1001-1003 1005") == [1001, 1002, 1003, 1005]
    assert parse_frames(" 1001-1003, 1005  1007 ") == [1001, 1002, 1003, 1005, 1007]
    assert parse_frames("1001 - 1003") == [1001, 1002, 1003]  # spaces inside one range
    assert parse_frames("1-9 x 4") == [1, 5, 9]
    assert parse_frames("1 -3") == [1, -3]  # a minus sign after a space starts a negative frame


def test_frames_with_spaces_in_a_shot(shot, capsys):
    d = shot
    code, _, err = cli(capsys, "over", "fg.####.exr", "bg.exr", "--frames", "1 3", "-o", "o.####.exr")
    assert code == 0, err
    assert sorted(p.name for p in d.glob("o.*")) == ["o.0001.exr", "o.0003.exr"]
    p = plan(ShotRequest("over", ["fg.####.exr", "bg.exr"], "x.####.exr", frames="1-2 4"))
    assert p.frames == [1, 2, 4]


# --------------------------------------------------------------------------- merge's compression

def _compression(path) -> str:
    return parse_file(str(path)).parts[0].compression


def test_merge_honours_rgbaz_compression(shot, capsys, monkeypatch):
    d = shot
    monkeypatch.setenv("RGBAZ_COMPRESSION", "rle")
    code, _, err = cli(capsys, "merge", "fg.0001.exr", "bg.exr", "-o", "m.exr")
    assert code == 0, err
    assert _compression(d / "m.exr") == "rle"
    code, _, err = cli(capsys, "merge", "fg.0001.exr", "bg.exr", "-o", "n.exr", "--compression", "none")
    assert code == 0 and _compression(d / "n.exr") == "none"  # the command line wins
    monkeypatch.setenv("RGBAZ_COMPRESSION", "zip")  # zip's deep form is zips
    assert cli(capsys, "merge", "fg.0001.exr", "bg.exr", "-o", "z.exr")[0] == 0
    assert _compression(d / "z.exr") == "zips"
    monkeypatch.setenv("RGBAZ_COMPRESSION", "piz")  # flat-only: merge still works, and says why at -v
    code, _, err = cli(capsys, "merge", "fg.0001.exr", "bg.exr", "-o", "p.exr", "-v")
    assert code == 0 and _compression(d / "p.exr") == "zips" and "not a deep compression" in err
    monkeypatch.setenv("RGBAZ_COMPRESSION", "bogus")
    code, _, err = cli(capsys, "merge", "fg.0001.exr", "bg.exr", "-o", "b.exr")
    assert code == 2 and "RGBAZ_COMPRESSION=bogus" in err and err.count("\n") == 1
    assert not os.path.exists(d / "b.exr")
