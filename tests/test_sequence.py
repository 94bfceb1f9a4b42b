"""Frame patterns and frame lists (rgbaz.core.sequence, on fileseq)."""
from __future__ import annotations

import time

import pytest

from rgbaz.core.errors import UsageError
from rgbaz.core.sequence import (MAX_FRAMES, expand_pattern, find_pattern, frame_ranges, frame_set, parse_frames,
                            split_two_tokens)


@pytest.mark.parametrize("name, frame, want", [
    ("fg.####.exr", 7, "fg.0007.exr"),
    ("fg.@@@@.exr", 7, "fg.0007.exr"),
    ("fg.#.exr", 7, "fg.7.exr"),  # one digit per '#': not oiiotool's (or fileseq's default) four
    ("fg.#.exr", 1234, "fg.1234.exr"),
    ("fg.%04d.exr", 12, "fg.0012.exr"),
    ("fg.%d.exr", 12, "fg.12.exr"),
    ("fg.$F4.exr", 3, "fg.0003.exr"),
    ("render_%04d_beauty.exr", 5, "render_0005_beauty.exr"),
    ("a.b/fg.####.exr", 9, "a.b/fg.0009.exr"),
    ("fg.1001-1100#.exr", 1005, "fg.1005.exr"),
    ("fg.@@.exr", -3, "fg.-03.exr"),
    ("fg.####.exr:left", 2, "fg.0002.exr:left"),
])
def test_patterns(name, frame, want):
    assert find_pattern(name).path(frame) == want


def test_inline_range_and_plain_names(tmp_path):
    p = find_pattern("fg.1001-1100x2#.exr")
    assert p.inline == "1001-1100x2" and p.display == "fg.#.exr"
    assert find_pattern("plate.exr") is None
    assert find_pattern("fg.0001.exr") is None  # digits are a file, not a token
    literal = tmp_path / "odd#name.exr"
    literal.write_bytes(b"")
    assert find_pattern(str(literal)) is None  # a file that exists under its name is never a pattern


@pytest.mark.parametrize("name", ["a/####/x.exr", "fg.#.#.exr", "fg.1-x#.exr"])
def test_bad_patterns_are_usage_errors(name):
    with pytest.raises(UsageError):
        find_pattern(name)


def test_frames_on_disk_are_exact(tmp_path):
    for n in ("fg.0001.exr", "fg.0002.exr", "fg.0010.exr", "fg.7.exr", "fg.00003.exr", "fg.0004.exr.tmp",
              "fg.-0002.exr", "other.0005.exr"):
        (tmp_path / n).write_bytes(b"")
    p = find_pattern(str(tmp_path / "fg.####.exr"))
    assert p.frames_on_disk() == [-2, 1, 2, 10]
    assert find_pattern(str(tmp_path / "fg.#.exr")).frames_on_disk() == [7]


def test_frame_lists():
    assert parse_frames("1001-1100x2,1200")[:3] == [1001, 1003, 1005]
    assert len(parse_frames("1001-1100x2,1200")) == 51
    assert parse_frames("10-8") == [10, 9, 8]
    assert parse_frames("-3--1") == [-3, -2, -1]
    assert parse_frames("1-5,3") == [1, 2, 3, 4, 5]  # a repeated frame is made once
    assert frame_ranges([5, 1, 2, 3, 9, 10]) == "1-3,5,9-10"
    for bad in ("1-x", "", "1.5", "a"):
        with pytest.raises(UsageError):
            parse_frames(bad)


def test_huge_frame_lists_are_never_expanded():
    t = time.perf_counter()
    assert len(frame_set("1-9999999")) == 9999999  # a range, not a list
    with pytest.raises(UsageError, match="more than"):
        parse_frames("1-99999999")
    with pytest.raises(UsageError, match="more than"):
        parse_frames(f"1-{MAX_FRAMES + 1}")
    assert time.perf_counter() - t < 2.0


def test_old_expand_pattern_kept():
    assert expand_pattern("sub.@@.exr", [-3]) == ["sub.-03.exr"]
    assert expand_pattern("a/sub.####.exr", [9]) == ["a/sub.0009.exr"]


def test_two_tokens():
    frame_pat = split_two_tokens("shots/a.b/sub.####.@@.exr")
    assert frame_pat.path(1001) == "shots/a.b/sub.1001.@@.exr"
    assert find_pattern(frame_pat.path(1001)).path(3) == "shots/a.b/sub.1001.03.exr"
    assert split_two_tokens("sub.####.exr") is None
    with pytest.raises(UsageError):
        split_two_tokens("a.#.#.#.exr")
