"""Deep ``diff``: samples matched in depth order, sample-count differences, the flattened comparison,
OpenImageIO's nosamples / onesample regression pair, and the command line (plain and a shot)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import exr_images, run_rgbaz
from rgbaz.core.model import Window
from rgbaz.io import read_deep, write_deep
from rgbaz.ops import deep as od
from rgbaz.ops.deepdiff import diff_deep
from rgbaz.ops.metrics import DiffLimits, diff_layers
from test_deep_ops import make_deep, pixel_lists

ONE = Window(0, 0, 0, 0)
SAMPLE = (2.0, 2.0, (0.5, 0.25, 0.125), 0.5)


def test_nosamples_against_onesample_differ_in_both_orders():
    none, one = make_deep([[]], ONE), make_deep([[SAMPLE]], ONE)
    for a, b in ((none, one), (one, none)):
        r = diff_deep(a, b)
        assert r["differing_pixels"] == 1
        assert r["deep"]["count_differing_pixels"] == 1
        assert r["channels"]["Z"]["nonfinite_mismatch"] == 1  # the depth of a sample against none
        assert r["channels"]["A"]["max_abs"] == 0.5
        assert r["status"] == "FAILURE" and r["pixels_over_fail"] == 1
        # a sample against none fails whatever the per-pixel limit
        assert diff_deep(a, b, limits=DiffLimits(fail=math.inf, warn=math.inf))["status"] == "FAILURE"
        assert r["flattened"]["differing_pixels"] == 1


def test_no_samples_at_all_is_equal_and_file_order_does_not_matter():
    assert diff_deep(make_deep([[]], ONE), make_deep([[]], ONE))["differing_pixels"] == 0
    s2 = (1.0, 1.0, (0.1, 0.1, 0.1), 0.2)
    r = diff_deep(make_deep([[SAMPLE, s2]], ONE), make_deep([[s2, SAMPLE]], ONE))
    assert r["differing_pixels"] == 0 and r["deep"]["matched"] == 2
    assert r["channels"]["R"]["rmse"] == 0


def _naive(a, b):
    """Per pixel: samples sorted by (Z, ZBack) (stable), k-th against k-th, an absent one as the empty sample."""
    import naive_deep as nd

    differing, sq, n = 0, {c: 0.0 for c in "RGBA"}, 0
    for p in range(a.offsets.size - 1):
        sa = sorted(nd.pixel_samples(a, p), key=lambda s: (s[0], s[1]))
        sb = sorted(nd.pixel_samples(b, p), key=lambda s: (s[0], s[1]))
        empty = (math.inf, math.inf, [0.0, 0.0, 0.0], 0.0)
        k = max(len(sa), len(sb))
        sa += [empty] * (k - len(sa))
        sb += [empty] * (k - len(sb))
        diff = False
        for x, y in zip(sa, sb, strict=True):
            vx, vy = x[2][:3] + [x[3]], y[2][:3] + [y[3]]
            for c, u, v in zip("RGBA", vx, vy, strict=True):
                sq[c] += (u - v) ** 2
            diff |= vx != vy or x[0] != y[0]
            n += 1
        differing += diff
    return differing, {c: math.sqrt(v / n) if n else 0.0 for c, v in sq.items()}


@settings(max_examples=80, deadline=None)
@given(st.lists(pixel_lists, min_size=4, max_size=4), st.lists(pixel_lists, min_size=4, max_size=4))
def test_diff_matches_naive(a_pixels, b_pixels):
    w = Window(0, 0, 1, 1)
    a, b = make_deep(a_pixels, w), make_deep(b_pixels, w)
    r = diff_deep(a, b)
    differing, rmse = _naive(a, b)
    assert r["differing_pixels"] == differing
    for c in "RGBA":
        assert r["channels"][c]["rmse"] == pytest.approx(rmse[c], rel=1e-6, abs=1e-9)
    rev = diff_deep(b, a)
    assert rev["differing_pixels"] == differing  # symmetric
    assert r["flattened"]["channels"] == diff_layers(od.flatten(a), od.flatten(b), list("RGBA") + ["Z"])["channels"]


@pytest.mark.slow
def test_weta_against_itself_and_its_frontier_holdout():
    from rgbaz.ops.deepops import holdout_frontier

    balls = read_deep(str(exr_images("v2", "LowResLeftView", "Balls.exr")))
    leaves = read_deep(str(exr_images("v2", "LowResLeftView", "Leaves.exr")))
    same = diff_deep(balls, balls)
    assert same["differing_pixels"] == 0 and same["max_rmse"] == 0
    cut = holdout_frontier(balls, [leaves])
    r = diff_deep(balls, cut)
    cut_counts = np.zeros(cut.shape, np.int64)
    cut_counts[balls.data_window.slices_in(cut.data_window)] = np.diff(balls.offsets).reshape(balls.shape)
    differ = cut_counts != np.diff(cut.offsets).reshape(cut.shape)
    assert r["deep"]["count_differing_pixels"] == int(np.count_nonzero(differ))
    assert r["deep"]["b_unmatched"] == 0 and r["deep"]["a_unmatched"] == balls.total_samples - cut.total_samples


@pytest.mark.slow
def test_cli_deep_diff_json_fail_and_a_shot(tmp_path):
    for f, samples in ((1, [[]]), (2, [[SAMPLE]])):
        write_deep(make_deep(samples, ONE), str(tmp_path / f"a.{f:04d}.exr"))
        write_deep(make_deep([[SAMPLE]], ONE), str(tmp_path / f"b.{f:04d}.exr"))
    proc = run_rgbaz("diff", "a.0001.exr", "b.0001.exr", "--json", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr  # a FAILURE, as idiff says it
    doc = json.loads(proc.stdout)
    assert doc["deep"]["count_differing_pixels"] == 1 and doc["channels"]["Z"]["nonfinite_mismatch"] == 1
    assert doc["status"] == "FAILURE" and doc["failed"]
    proc = run_rgbaz("diff", "b.0001.exr", "a.0001.exr", "--fail", "1", cwd=tmp_path)
    assert proc.returncode == 1 and "FAILURE" in proc.stderr, proc.stderr
    same = run_rgbaz("diff", "b.0001.exr", "b.0002.exr", cwd=tmp_path)
    assert same.returncode == 0 and "PASS" in same.stdout, same.stdout + same.stderr
    proc = run_rgbaz("diff", "a.####.exr", "b.####.exr", "--json", cwd=tmp_path)
    lines = [json.loads(x) for x in proc.stdout.splitlines() if x.strip()]
    assert [x["frame"] for x in lines] == [1, 2]
    assert [x["differing_pixels"] for x in lines] == [1, 0]
