"""No output overwrites an input (issue 21, part 2), and a missing output folder is bad usage (part 6).

Every file a run writes (each frame's output, side outputs, the JSON log) is checked against every
file it reads (each frame of every input, static inputs, files of options, sub-frames), by the file it
resolves to, before any work: a clash is one exit-2 line naming both, and no file is touched.
"""
from __future__ import annotations

import json
import os
import time

import pytest
from conftest import cli, small_layer

from rgbaz.core.errors import UsageError
from rgbaz.io import write_layer
from rgbaz.io.clash import check_folder, check_writes
from rgbaz.shot import ShotRequest, plan




def _write(path, seed=0):
    write_layer(small_layer(seed), str(path))
    return str(path)




@pytest.fixture
def shot(tmp_path, monkeypatch):
    """a.0998-1001.exr, plate.exr and p.1001.exr in the working folder; their bytes, to see nothing changed."""
    monkeypatch.chdir(tmp_path)
    for f in range(998, 1002):
        _write(tmp_path / f"a.{f:04d}.exr", f)
    _write(tmp_path / "plate.exr", 1)
    _write(tmp_path / "p.1001.exr", 2)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    return tmp_path, before


def _untouched(d, before):
    """Nothing written, nothing changed (and no temporary file left)."""
    now = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file() and not p.is_symlink()}
    assert now == {k: v for k, v in before.items() if k in now} and set(now) <= set(before), sorted(now)


def _refused(code, err, *names):
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("rgbaz: error: "), err
    for n in names:
        assert n in err, (n, err)


# --------------------------------------------------------------------------- 1: later frames, aliases

def test_output_pattern_naming_later_input_frames(shot, capsys):
    d, before = shot
    # frames 998-1001: a.#.exr is a.998.exr ... a.1000.exr, a.1001.exr: the last two are inputs
    code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "-o", "a.#.exr")
    _refused(code, err, "a.1000.exr", "overwrite the input")
    _untouched(d, before)


def test_output_through_a_symlinked_folder(shot, capsys):
    d, before = shot
    os.symlink(".", d / "alias")
    code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "-o", "alias/a.####.exr")
    _refused(code, err, "alias/a.0998.exr", "a.0998.exr (the same file)")
    _untouched(d, before)
    # the input's name spelled another way: ./, an absolute path, a/.. in the folder
    os.mkdir(d / "sub")
    for out in ("./a.####.exr", str(d / "a.####.exr"), "sub/../a.####.exr"):
        code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "-o", out)
        _refused(code, err, "overwrite the input")
    _untouched(d, before)


def test_output_name_that_is_a_symlink_to_an_input(shot, capsys):
    d, before = shot
    os.mkdir(d / "out")
    os.symlink("../a.1000.exr", d / "out" / "o.0999.exr")  # written through: a.1000.exr would be replaced
    code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "-o", "out/o.####.exr")
    _refused(code, err, "out/o.0999.exr", "a.1000.exr")
    _untouched(d, before)
    # an input that is a symlink to an output: writing the output changes what the input reads
    os.symlink("out/x.0998.exr", d / "b.exr")
    _write(d / "out" / "x.0998.exr", 5)
    code, _, err = cli(capsys, "over", "a.####.exr", "b.exr", "-o", "out/x.####.exr")
    _refused(code, err, "out/x.0998.exr", "b.exr")


def test_output_that_is_a_hard_link_of_an_input(shot, capsys):
    d, before = shot
    os.link(d / "a.1000.exr", d / "o.0999.exr")
    code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "-o", "o.####.exr")
    _refused(code, err, "o.0999.exr", "a.1000.exr", "one device and inode")
    os.unlink(d / "o.0999.exr")
    _untouched(d, before)


# --------------------------------------------------------------------------- 2: static inputs

def test_static_input_named_by_a_later_output_frame(shot, capsys):
    d, before = shot
    code, _, err = cli(capsys, "over", "a.####.exr", "p.1001.exr", "-o", "p.####.exr")
    _refused(code, err, "p.1001.exr", "overwrite the input")
    _untouched(d, before)
    code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "--matte", "p.1001.exr", "-o", "p.####.exr")
    _refused(code, err, "p.1001.exr")
    _untouched(d, before)


def test_every_file_option_is_an_input(shot):
    """shadow's --onto, --light-view and --receiver, diff's --mask, blur's --static: by the planner, before
    any file is read."""
    d, _ = shot
    for files in (dict(onto="p.1001.exr"), dict(light_view="p.1001.exr"), dict(receiver="p.1001.exr"),
                  dict(onto="p.####.exr")):
        with pytest.raises(UsageError, match="overwrite the input"):
            plan(ShotRequest("shadow", ["a.####.exr"], "p.####.exr", files=files))
    with pytest.raises(UsageError, match="--json-log names the input a.1000.exr"):
        plan(ShotRequest("diff", ["a.####.exr", "plate.exr"], None, files=dict(mask=None), json_log="a.1000.exr"))
    with pytest.raises(UsageError, match="-o names the input p.1001.exr"):
        plan(ShotRequest("blur", ["a.####.exr"], "p.####.exr", files=dict(static="p.1001.exr"), subframes="1",
                         frames="1001"))


def test_merge_views_inputs_are_each_views_file(shot):
    d, _ = shot
    os.mkdir(d / "left")
    with pytest.raises(UsageError, match="-o names the input left/m.0998.exr"):
        plan(ShotRequest("merge", ["%V/m.####.exr"], "left/m.####.exr", frames="998-999",
                         options=dict(views=["left", "right"])))


# --------------------------------------------------------------------------- 3, 4: side outputs, the JSON log

def test_debug_coverage_naming_an_input(shot, capsys):
    d, before = shot
    code, _, err = cli(capsys, "comp", "a.####.exr", "plate.exr", "--debug-coverage", "a.####.exr",
                       "-o", "o.####.exr")
    _refused(code, err, "--debug-coverage", "a.0998.exr")
    code, _, err = cli(capsys, "comp", "a.0998.exr", "plate.exr", "--debug-coverage", "plate.exr", "-o", "o.exr")
    _refused(code, err, "--debug-coverage", "plate.exr")
    _untouched(d, before)
    assert not (d / "o.exr").exists()


def test_json_log_naming_an_input(shot, capsys):
    d, before = shot
    code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "-o", "o.####.exr", "--json-log", "plate.exr")
    _refused(code, err, "--json-log", "plate.exr")
    code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "-o", "o.####.exr", "--json-log", "a.1001.exr")
    _refused(code, err, "--json-log", "a.1001.exr")
    code, _, err = cli(capsys, "over", "a.0998.exr", "plate.exr", "-o", "o.exr", "--json-log", "plate.exr")
    _refused(code, err, "--json-log", "plate.exr")
    code, _, err = cli(capsys, "diff", "a.####.exr", "a.####.exr", "--json-log", "a.0999.exr")
    _refused(code, err, "--json-log", "a.0999.exr")
    _untouched(d, before)
    assert not list(d.glob("o.*"))


def test_two_writes_of_one_file(shot, capsys):
    d, before = shot
    code, _, err = cli(capsys, "over", "a.0998.exr", "plate.exr", "-o", "o.exr", "--json-log", "o.exr")
    _refused(code, err, "--json-log and -o both write o.exr")
    # o.#.exr and o.####.exr are one file from frame 1000 on
    code, _, err = cli(capsys, "comp", "a.####.exr", "plate.exr", "--debug-coverage", "o.#.exr",
                       "-o", "o.####.exr")
    _refused(code, err, "--debug-coverage and -o both write o.1000.exr")
    code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "-o", "o.####.exr", "--json-log", "o.1000.exr")
    _refused(code, err, "--json-log and -o both write o.1000.exr")
    _untouched(d, before)


def test_single_frame_output_may_be_its_input(shot, capsys):
    """The documented exception: one frame's -o may name its input (read whole before the atomic rename)."""
    d, before = shot
    code, _, err = cli(capsys, "over", "a.0998.exr", "plate.exr", "-o", "plate.exr")
    assert code == 0, err
    assert (d / "plate.exr").read_bytes() != before["plate.exr"]  # a.0998 over the plate, in its place
    # a shot of that frame is refused
    code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "--frames", "998", "-o", "a.####.exr")
    _refused(code, err, "a.0998.exr")


# --------------------------------------------------------------------------- 6: blur shots

def test_blur_shot_outputs_are_checked_against_the_sub_frames(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for f in (1, 2):
        for k in (1, 2):
            _write(tmp_path / f"sub.{f:04d}.{k:02d}.exr", 10 * f + k)
    _write(tmp_path / "s.8016.exr", 3)
    _write(tmp_path / "s.8017.exr", 4)
    _write(tmp_path / "bg.exr", 5)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    code, _, err = cli(capsys, "blur", "sub.####.@@.exr", "-o", "sub.####.01.exr")
    _refused(code, err, "sub.0001.01.exr", "overwrite the input")
    code, _, err = cli(capsys, "blur", "s.####.exr", "--subframes", "1", "--frames", "8016-8017", "-o", "s.####.exr")
    _refused(code, err, "s.8016.exr", "overwrite the input")
    code, _, err = cli(capsys, "blur", "sub.####.@@.exr", "--static", "bg.exr", "-o", "bg.####.exr",
                       "--frames", "1-2", "--report", "sub.0002.02.exr")
    _refused(code, err, "--report", "sub.0002.02.exr")
    code, _, err = cli(capsys, "blur", "sub.####.@@.exr", "--static", "bg.exr", "-o", "b.####.exr",
                       "--json-log", "bg.exr")
    _refused(code, err, "--json-log", "bg.exr")
    # one blurred frame: its --report and --json-log may not name a sub-frame either
    code, _, err = cli(capsys, "blur", "s.####.exr", "--frames", "8016-8017", "-o", "one.exr", "--report",
                       "s.8017.exr")
    _refused(code, err, "--report", "s.8017.exr")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


# --------------------------------------------------------------------------- part 6: a missing output folder

@pytest.mark.parametrize("args, folder", [
    (("over", "a.0998.exr", "plate.exr", "-o", "nope/o.exr"), "nope"),
    (("over", "a.####.exr", "plate.exr", "-o", "nope/o.####.exr"), "nope"),
    (("over", "a.####.exr", "plate.exr", "-o", "o.####.exr", "--json-log", "logs/x.jsonl"), "logs"),
    (("over", "a.0998.exr", "plate.exr", "-o", "o.exr", "--json-log", "logs/x.jsonl"), "logs"),
    (("comp", "a.0998.exr", "plate.exr", "-o", "o.exr", "--debug-coverage", "cov/c.exr"), "cov"),
    (("comp", "a.####.exr", "plate.exr", "-o", "o.####.exr", "--debug-coverage", "cov/c.####.exr"), "cov"),
    (("over", "a.0998.exr", "plate.exr", "-o", "plate.exr/o.exr"), "plate.exr is not a folder"),
])
def test_missing_output_folder_is_a_usage_error_before_any_work(shot, capsys, args, folder):
    d, before = shot
    code, _, err = cli(capsys, *args)
    _refused(code, err, folder, "cannot write")
    assert "does not exist" in err or "not a folder" in err
    _untouched(d, before)
    assert not [p for p in d.iterdir() if p.name.startswith(("o.", "x", ".rgbaz"))]


# --------------------------------------------------------------------------- the function itself (cards use it)

def test_check_writes_for_other_planners(tmp_path):
    (tmp_path / "ref.0001.exr").write_bytes(b"x")
    ref, tex = str(tmp_path / "ref.0001.exr"), str(tmp_path / "tree.png")
    check_writes([ref, tex], [(str(tmp_path / "card.0001.exr"), "-o")])
    with pytest.raises(UsageError, match="-o names the input .*tree.png"):
        check_writes([ref, tex], [(tex, "-o")])
    check_writes([ref], [(ref, "-o")], in_place={ref})
    with pytest.raises(UsageError, match="--json-log and -o both write"):
        check_writes([], [(ref, "-o"), (ref, "--json-log")], in_place={ref})
    # streams are not files: two writes to /dev/null are fine
    if os.path.exists("/dev/null"):
        check_writes(["/dev/null"], [("/dev/null", "-o"), ("/dev/null", "--json-log")])
    check_writes(["-"], [("-", "-o")])
    with pytest.raises(UsageError, match="the folder .*nope does not exist"):
        check_folder(str(tmp_path / "nope" / "x.exr"), "--json-log")


def test_check_writes_is_cheap_for_long_shots(tmp_path):
    """100,000 frames of two inputs and an output: one listing per folder, no stat per file."""
    n = 100_000
    reads = [str(tmp_path / f"{s}.{f:06d}.exr") for s in "ab" for f in range(n)]
    writes = [(str(tmp_path / f"o.{f:06d}.exr"), "-o") for f in range(n)]
    t = time.process_time()
    check_writes(reads, writes)
    assert time.process_time() - t < 10
    with pytest.raises(UsageError, match="o.099999.exr"):
        check_writes(reads + [writes[-1][0]], writes)


def test_json_log_of_a_refused_run_is_not_written(shot, capsys):
    d, _ = shot
    code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "-o", "a.#.exr", "--json-log", "log.jsonl")
    assert code == 2 and not (d / "log.jsonl").exists()
    code, _, err = cli(capsys, "over", "a.####.exr", "plate.exr", "-o", "o.####.exr", "--json-log", "log.jsonl")
    assert code == 0, err
    assert [json.loads(line)["status"] for line in open(d / "log.jsonl")] == ["done"] * 4
