"""Cards and text inputs: --max-pixels, degenerate placements, numbers that overflow, text files that
are not text: each a one-line error (exit 2) before any work, or a clear warning (issue 21 part 5)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import run_rgbaz
from test_cards import CAM90, write_png, write_reference


@pytest.fixture
def scene(tmp_path):
    write_reference(tmp_path / "like.exr", CAM90, CAM90.display_window)  # 100 x 100
    write_png(tmp_path / "a.png", np.full((4, 4, 4), 200, np.uint8))
    return tmp_path


def one_line_error(r, *words):
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rgbaz: error: "), r.stderr
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def card(d, *args, **kw):
    return run_rgbaz("card", d / "a.png", "--like", d / "like.exr", *args, **kw)


# ---------------------------------------------------------------- --max-pixels

def test_max_pixels_refuses_a_large_texture_from_its_header(scene):
    write_png(scene / "big.png", np.zeros((150, 160, 4), np.uint8))  # 24000 pixels
    r = run_rgbaz("card", scene / "big.png", "--like", scene / "like.exr", "--at", "0,0,10", "--max-pixels", "15000",
                  "-o", scene / "o.exr")
    one_line_error(r, "big.png", "texture", "24000 pixels", "--max-pixels")
    assert not (scene / "o.exr").exists()


def test_max_pixels_counts_the_mip_chain(scene):
    write_png(scene / "t.png", np.zeros((100, 100, 4), np.uint8))  # 10000 texels, 13000+ with its mip levels
    r = run_rgbaz("card", scene / "t.png", "--like", scene / "like.exr", "--at", "0,0,10", "--max-pixels", "12000",
                  "-o", scene / "o.exr")
    one_line_error(r, "t.png", "mip levels")
    r = run_rgbaz("card", scene / "t.png", "--like", scene / "like.exr", "--at", "0,0,10", "--max-pixels", "20000",
                  "-o", scene / "o.exr")
    assert r.returncode == 0, r.stderr


def test_max_pixels_refuses_the_reference_window(scene):
    r = card(scene, "--at", "0,0,10", "--max-pixels", "5000", "-o", scene / "o.exr")  # 100 x 100 display window
    one_line_error(r, "like.exr", "10000 pixels")


def test_max_pixels_refuses_deep_sample_counts_before_allocating(scene):
    cards = [{"image": "a.png", "at": [0, 0, 1 + k], "size": 4 * (1 + k), "facing": "view-plane"} for k in range(20)]
    (scene / "c.json").write_text(json.dumps(cards))
    base = ["cards", scene / "c.json", "--like", scene / "like.exr", "--max-pixels", "15000"]
    r = run_rgbaz(*base, "-o", scene / "flat.exr")  # 20 full-screen cards, flat: one 100 x 100 layer
    assert r.returncode == 0, r.stderr
    r = run_rgbaz(*base, "--deep", "-o", scene / "deep.exr")  # 200000 samples
    one_line_error(r, "deep card layer", "200000 samples")
    assert not (scene / "deep.exr").exists()


def test_subframes_has_an_upper_bound(scene):
    r = card(scene, "--at", "0,0,10", "--time", "1", "--subframes", "100000000", "-o", scene / "s.####.exr",
             timeout=60)
    one_line_error(r, "--subframes")


# ---------------------------------------------------------------- placement

def test_fixed_card_with_its_normal_along_up_is_an_error_naming_the_option(scene):
    r = card(scene, "--at", "0,0,10", "--facing", "fixed", "--normal", "0,2,0", "-o", scene / "o.exr")
    one_line_error(r, "--normal", "--up")
    r = card(scene, "--at", "0,0,10", "--facing", "fixed", "--normal", "0,0,-1", "--up", "0,0,3", "-o", scene / "o.exr")
    one_line_error(r, "--up")
    (scene / "c.json").write_text(json.dumps([{"image": "a.png", "at": [0, 0, 10], "facing": "fixed",
                                               "normal": [0, 1, 0]}]))
    r = run_rgbaz("cards", scene / "c.json", "--like", scene / "like.exr", "-o", scene / "o.exr")
    one_line_error(r, "c.json: card 0", "parallel")
    assert not (scene / "o.exr").exists()


@pytest.mark.parametrize("args, words", [
    (["--size", "1e20"], ["1e+20", "world units"]),
    (["--size", "1e300"], ["1e+300"]),
    (["--at", "0,0,1e308"], ["--at"]),
    (["--camera-fov", "1e-300"], ["--camera-fov"]),
])
def test_numbers_that_would_overflow_are_one_line_errors(scene, args, words):
    r = card(scene, "--at", "0,0,10", *args, "-o", scene / "o.exr")
    line = one_line_error(r, *words)
    assert "overflow" not in r.stderr and "RuntimeWarning" not in line


def test_huge_directions_are_directions(scene):
    r = card(scene, "--at", "0,0,10", "--facing", "fixed", "--normal", "0,1e300,-1e300", "-o", scene / "o.exr")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    r = card(scene, "--at", "0,0,10", "--up", "0,1e300,0", "-o", scene / "o2.exr")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert (scene / "o2.exr").read_bytes() != b""


# ---------------------------------------------------------------- text files that are not text

@pytest.mark.parametrize("kind", ["card-list", "path-csv", "path-json", "nested-list", "nested-path", "long-number"])
def test_bad_text_inputs_are_one_line_errors_naming_the_file(scene, kind):
    f = scene / "in.json"
    if kind == "card-list":
        f.write_bytes(b'[{"image": "a\xff.png", "at": [0, 0, 10]}]')
    elif kind == "path-csv":
        f = scene / "p.csv"
        f.write_bytes(b"1,0,0,10\n\xfe\xff2,0,0,10\n")
    elif kind == "path-json":
        f.write_bytes(b'[[1, 0, 0, 10], [2, 0, 0, "\xff"]]')
    elif kind in ("nested-list", "nested-path"):
        f.write_text("[" * 100_000)
    else:
        f.write_text('[{"image": "a.png", "at": [0, 0, ' + "1" * 5000 + "]}]")
    if kind in ("path-csv", "path-json", "nested-path"):
        r = card(scene, "--path", f, "--time", "1", "-o", scene / "o.exr")
    else:
        r = run_rgbaz("cards", f, "--like", scene / "like.exr", "-o", scene / "o.exr")
    one_line_error(r, f.name)


@pytest.mark.parametrize("t", ["inf", "nan", "-inf"])
def test_time_not_finite_with_subframes(scene, t):
    r = card(scene, "--at", "0,0,10", "--time", t, "--subframes", "3", "-o", scene / "s.####.exr")
    one_line_error(r, "--time")


# ---------------------------------------------------------------- messages

def test_card_list_messages(scene):
    def run_list(entry):
        (scene / "c.json").write_text(json.dumps([dict({"image": "a.png", "at": [0, 0, 10]}, **entry)]))
        return run_rgbaz("cards", scene / "c.json", "--like", scene / "like.exr", "-o", scene / "o.exr")

    line = one_line_error(run_list({"size": "x"}), "size")
    assert line.count("c.json") == 1 and line.count("card 0") == 1, line
    line = one_line_error(run_list({"size": [1, 2, 3]}), "size")
    assert line.count("card 0") == 1, line
    (scene / "c.json").write_text('[{"image": "a.png", "at": [0, 0, 10], "size": Infinity}]')
    line = one_line_error(run_rgbaz("cards", scene / "c.json", "--like", scene / "like.exr", "-o", scene / "o.exr"))
    assert "inf" in line and "zero size" not in line, line
    line = one_line_error(run_list({"image": None}), "image")
    assert "None" not in line, line
    r = run_list({"color": [1e30, 1, 1]})
    assert r.returncode == 0, r.stderr
    assert "half range" in r.stderr and "--half" not in r.stderr and "--float" in r.stderr, r.stderr


def test_a_card_pattern_output_needs_frames(scene):
    (scene / "c.json").write_text(json.dumps([{"image": "a.png", "at": [0, 0, 10]}]))
    r = run_rgbaz("cards", scene / "c.json", "--like", scene / "like.exr", "-o", scene / "cc.####.exr")
    one_line_error(r, "--frames")
    assert not (scene / "cc.####.exr").exists()
    r = card(scene, "--at", "0,0,10", "--time", "2", "-o", scene / "cc.####.exr")
    one_line_error(r, "--frames")
    assert not (scene / "cc.####.exr").exists()


def _flat(path, value=0.5):
    from rgbaz.io import write_layer
    from rgbaz.core.model import Layer, Window

    w = Window(0, 0, 7, 7)
    write_layer(Layer(np.full((8, 8, 4), value, np.float32), np.ones((8, 8), np.float32), w, w), str(path))


def test_blur_subframe_list_errors_name_subframes(tmp_path):
    for f in (1, 2):
        for s in (1, 2):
            _flat(tmp_path / f"sub.{f:04d}.{s:02d}.exr")
        _flat(tmp_path / f"s.{f:04d}.exr")
    r = run_rgbaz("blur", tmp_path / "sub.####.@@.exr", "--subframes", "1-99999999", "-o", tmp_path / "b.####.exr")
    line = one_line_error(r, "--subframes")
    assert "--frames" not in line
    r = run_rgbaz("blur", tmp_path / "s.####.exr", "--subframes", "99999999999", "-o", tmp_path / "b.####.exr",
                  timeout=60)
    one_line_error(r, "--subframes")


def test_missing_black_names_the_missing_frame_not_its_damaged_neighbour(tmp_path):
    _flat(tmp_path / "d.0001.exr")
    _flat(tmp_path / "d.0004.exr")
    _flat(tmp_path / "bg.exr")
    (tmp_path / "d.0002.exr").write_bytes((tmp_path / "d.0001.exr").read_bytes()[:300])  # damaged
    r = run_rgbaz("over", tmp_path / "d.####.exr", tmp_path / "bg.exr", "--frames", "1-4", "--missing", "black",
                  "--json-log", tmp_path / "log.json", "-o", tmp_path / "m.####.exr")
    assert r.returncode == 2, r.stderr
    rec = {x["frame"]: x for x in map(json.loads, (tmp_path / "log.json").read_text().splitlines())}
    assert rec[3]["status"] == "failed" and rec[3]["error"].startswith(str(tmp_path / "d.0003.exr")), rec[3]
    assert "d.0002.exr" in rec[3]["error"]  # why the stand-in failed, as the detail


def test_disagreeing_inline_frame_lists_are_refused(tmp_path):
    for f in (1, 2):
        _flat(tmp_path / f"a.{f:04d}.exr")
    for f in (5, 6):
        _flat(tmp_path / f"b.{f:04d}.exr")
    r = run_rgbaz("over", tmp_path / "a.1-2#.exr", tmp_path / "b.5-6#.exr", "-o", tmp_path / "o.####.exr")
    one_line_error(r, "inline", "1-2", "5-6")
    assert not list(tmp_path.glob("o.*"))


# ---------------------------------------------------------------- file names that are not UTF-8

def test_an_input_named_with_a_non_utf8_byte_simply_reads(tmp_path):
    import os

    d = os.fsdecode(tmp_path)
    name = os.path.join(d, os.fsdecode(b"fg\xff.exr"))  # a POSIX name is bytes; Python keeps 0xff as a surrogate
    _flat(tmp_path / "fg.exr", 0.25)
    _flat(tmp_path / "bg.exr", 0.5)
    os.link(tmp_path / "fg.exr", name)
    r = run_rgbaz("over", name, tmp_path / "bg.exr", "-o", tmp_path / "o1.exr")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    r = run_rgbaz("over", tmp_path / "fg.exr", tmp_path / "bg.exr", "-o", tmp_path / "o2.exr")
    from rgbaz.io import read_layer

    a, b = read_layer(str(tmp_path / "o1.exr")), read_layer(str(tmp_path / "o2.exr"))
    assert a.rgba.tobytes() == b.rgba.tobytes()
    r = run_rgbaz("info", name, input=b"")  # bytes out: the name is printed as the bytes it is
    assert r.returncode == 0 and b"fg\xff.exr: 1 part" in r.stdout, r.stderr
    # a texture and a reference so named
    write_reference(os.path.join(d, os.fsdecode(b"like\xfe.exr")), CAM90, CAM90.display_window)
    tex = os.path.join(d, os.fsdecode(b"t\xe9.png"))
    write_png(tmp_path / "t.png", np.full((4, 4, 4), 200, np.uint8))
    os.link(tmp_path / "t.png", tex)
    r = run_rgbaz("card", tex, "--like", os.path.join(d, os.fsdecode(b"like\xfe.exr")), "--at", "0,0,10",
                  "-o", tmp_path / "c.exr")
    assert r.returncode == 0 and r.stderr == "", r.stderr
