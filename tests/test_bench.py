"""``rgbaz bench``: it runs on a small scene, writes its four files, and its errors are ``rgbaz diff``'s.

No timing is asserted (speed is measured by benchmarks, never by tests).
"""
from __future__ import annotations

import csv
import json
import math

import pytest

from conftest import SAMPLES, run_rgbaz

SCENE = SAMPLES / "crossing_planes"


def rgba_rmse(diff_json: dict) -> float:
    """RMSE over R, G, B, A together from ``rgbaz diff --json`` (each channel has the same pixels)."""
    ch = diff_json["channels"]
    return math.sqrt(sum(ch[c]["rmse"] ** 2 for c in "RGBA") / 4)


@pytest.fixture(scope="module")
def bench_out(tmp_path_factory):
    if not (SCENE / "scene.json").exists():
        pytest.skip("sample_layers/crossing_planes is not there")
    out = tmp_path_factory.mktemp("bench")
    proc = run_rgbaz("bench", "--layers", SCENE, "--repeat", 1, "--out", out, "--no-deep", timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_writes_the_four_files(bench_out):
    out, proc = bench_out
    for name in ("bench.json", "bench.csv", "bench.md", "bench.png"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    result = json.loads((out / "bench.json").read_text())
    methods = {r["method"] for r in result["rows"] if r["scene"] == "crossing_planes"}
    expected = {"over (input order)", "over (depth-sorted)", "zmin", "comp analytic", "comp auto",
                "comp auto float32", "comp auto float32->half"} | {f"comp subsample:{k}" for k in (2, 4, 8, 16)}
    assert expected <= methods
    with open(out / "bench.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["method"] for r in rows} >= expected
    assert "comp subsample:16" in proc.stdout and "comp subsample:16" in (out / "bench.md").read_text()
    assert "rgbaz bench:" in proc.stderr  # progress goes to stderr


def _row(out, method):
    result = json.loads((out / "bench.json").read_text())
    return next(r for r in result["rows"] if r["scene"] == "crossing_planes" and r["method"] == method)


@pytest.mark.parametrize("method", ["zmin", "comp auto"])
def test_error_columns_agree_with_rgbaz_diff(bench_out, tmp_path, method):
    out, _ = bench_out
    row = _row(out, method)
    js = json.loads((SCENE / "scene.json").read_text())
    layers = [SCENE / f for f in js["layers"]]
    target = tmp_path / "result.exr"
    cmd = ["zmin", *layers] if method == "zmin" else ["comp", *layers, "--method", "auto"]
    assert run_rgbaz(*cmd, "-o", target).returncode == 0
    truth = SCENE / js["truth"]
    whole = run_rgbaz("diff", target, truth, "--json")
    assert whole.returncode == 0, whole.stderr
    d = json.loads(whole.stdout)
    assert row["rmse"] == pytest.approx(rgba_rmse(d), rel=1e-9, abs=1e-12)
    assert row["max_abs"] == pytest.approx(max(d["channels"][c]["max_abs"] for c in "RGBA"), rel=1e-9)
    masked = run_rgbaz("diff", target, truth, "--json", "--mask", SCENE / js["masks"]["confused"])
    assert row["rmse_confused"] == pytest.approx(rgba_rmse(json.loads(masked.stdout)), rel=1e-9, abs=1e-12)
    assert row["error_vs"] == "truth.exr RGBA"


def test_ratios_are_to_the_named_baseline(bench_out):
    out, _ = bench_out
    base = _row(out, "zmin")
    row = _row(out, "comp subsample:4")
    assert row["baseline"] == "zmin" and base["time_ratio"] == pytest.approx(1.0)
    assert row["rmse_ratio"] == pytest.approx(row["rmse"] / base["rmse"])
    assert row["time_ratio"] == pytest.approx(row["median_s"] / base["median_s"])
    assert row["min_s"] <= row["median_s"] <= row["max_s"]


def test_whole_process_rows_when_oiiotool_is_there(bench_out, oiiotool):
    out, _ = bench_out
    result = json.loads((out / "bench.json").read_text())
    proc = {r["method"]: r for r in result["rows"] if r["timing"].startswith("whole process")}
    assert {"rgbaz zmin", "oiiotool --zover", "I/O floor (python, rgbaz.io)"} <= set(proc)
    z = proc["rgbaz zmin"]
    assert z["vs_oiiotool"] == pytest.approx(z["median_s"] / proc["oiiotool --zover"]["median_s"])
    assert z["peak_rss_mb"] is None or z["peak_rss_mb"] > 1
    # the process's output is the in-process zmin's: the same error against truth
    assert z["rmse"] == pytest.approx(_row(out, "zmin")["rmse"], rel=1e-9)


def test_missing_layers_folder_is_a_usage_error(tmp_path):
    proc = run_rgbaz("bench", "--layers", tmp_path / "nope", "--repeat", 1)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "rgbaz: error:" in proc.stderr


def test_folder_without_scenes_is_a_usage_error(tmp_path):
    proc = run_rgbaz("bench", "--layers", tmp_path, "--repeat", 1)
    assert proc.returncode == 2 and "no scene folders" in proc.stderr


def test_pareto_front():
    from rgbaz.bench import pareto_front

    pts = [(1.0, 5.0), (2.0, 1.0), (3.0, 2.0), (4.0, 0.5), (5.0, 0.499)]
    # (3, 2) is beaten by (2, 1); (5, 0.499) is within 1% of (4, 0.5): not worth the time
    assert pareto_front(pts) == [0, 1, 3]
    assert pareto_front(pts, rel_tol=0.0) == [0, 1, 3, 4]


def test_out_that_is_a_file_fails_before_any_work(tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    proc = run_rgbaz("bench", "--layers", SCENE, "--repeat", 1, "--out", target, timeout=60)
    assert proc.returncode == 2 and "is not a folder" in proc.stderr
    assert "rgbaz bench:" not in proc.stderr  # no scene was run
