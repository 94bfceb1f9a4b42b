"""``rgbaz bench`` and the source tree's speed-against-error harness.

``rgbaz bench`` runs on a small scene, writes its files, and its errors are
``rgbaz diff``'s; it needs nothing an installed package lacks (no oiiotool,
no sample images beside the checkout, matplotlib only for the plot).
``benchmarks/speed_error.py`` adds the whole-process rows next to oiiotool.

No timing is asserted (speed is measured by benchmarks, never by tests).
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from dataclasses import asdict

import pytest

from conftest import ROOT, SAMPLES, run_rgbaz
from rgbaz.apps import bench as B

SCENE = SAMPLES / "crossing_planes"
#: the cheapest scene (one method family, over only)
SMALL_SCENE = SAMPLES / "silhouettes"
SPEED_ERROR = ROOT / "benchmarks" / "speed_error.py"


def rgba_rmse(diff_json: dict) -> float:
    """RMSE over R, G, B, A together from ``rgbaz diff --json`` (each channel has the same pixels)."""
    ch = diff_json["channels"]
    return math.sqrt(sum(ch[c]["rmse"] ** 2 for c in "RGBA") / 4)


def need(scene):
    if not (scene / "scene.json").exists():
        pytest.skip(f"sample_layers/{scene.name} is not there")


@pytest.fixture(scope="module")
def bench_out(tmp_path_factory):
    need(SCENE)
    out = tmp_path_factory.mktemp("bench")
    proc = run_rgbaz("bench", "--layers", SCENE, "--repeat", 1, "--out", out, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out, proc


@pytest.fixture(scope="module")
def harness_out(tmp_path_factory):
    """``benchmarks/speed_error.py`` on the same scene: rgbaz bench's rows plus whole processes."""
    need(SCENE)
    out = tmp_path_factory.mktemp("speed-error")
    proc = subprocess.run([sys.executable, str(SPEED_ERROR), "--layers", str(SCENE), "--repeat", "1",
                           "--out", str(out), "--no-deep"], capture_output=True, text=True, timeout=600)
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
    wrote = [line.split("wrote ", 1)[1] for line in proc.stderr.splitlines() if "rgbaz bench: wrote " in line]
    assert sorted(wrote) == sorted(str(out / n) for n in ("bench.json", "bench.csv", "bench.md", "bench.png"))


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
    whole = run_rgbaz("diff", target, truth, "--json", "--fail", "inf")
    assert whole.returncode == 0, whole.stderr
    d = json.loads(whole.stdout)
    assert row["rmse"] == pytest.approx(rgba_rmse(d), rel=1e-9, abs=1e-12)
    assert row["max_abs"] == pytest.approx(max(d["channels"][c]["max_abs"] for c in "RGBA"), rel=1e-9)
    masked = run_rgbaz("diff", target, truth, "--json", "--fail", "inf", "--mask", SCENE / js["masks"]["confused"])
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


def test_rgbaz_bench_runs_no_processes(bench_out):
    """Whole processes and oiiotool are the source tree's harness, not the installed command's."""
    out, _ = bench_out
    result = json.loads((out / "bench.json").read_text())
    assert not [r for r in result["rows"] if r["timing"].startswith("whole process")]
    assert {r["family"] for r in result["rows"]} == {"intersecting", "deep"}
    assert "oiiotool" not in result["settings"]
    assert "Whole processes" not in (out / "bench.md").read_text()


@pytest.mark.slow  # the harness times whole processes: about a minute
def test_whole_process_rows_when_oiiotool_is_there(harness_out, oiiotool):
    out, _ = harness_out
    result = json.loads((out / "bench.json").read_text())
    proc = {r["method"]: r for r in result["rows"] if r["timing"].startswith("whole process")}
    assert {"rgbaz zmin", "oiiotool --zover", "I/O floor (python, rgbaz.io)"} <= set(proc)
    z = proc["rgbaz zmin"]
    assert z["vs_oiiotool"] == pytest.approx(z["median_s"] / proc["oiiotool --zover"]["median_s"])
    assert z["peak_rss_mb"] is None or z["peak_rss_mb"] > 1
    assert z["baseline"] == "I/O floor (python, rgbaz.io)"
    assert z["time_ratio"] == pytest.approx(z["median_s"] / proc["I/O floor (python, rgbaz.io)"]["median_s"])
    # the process's output is the in-process zmin's: the same error against truth
    assert z["rmse"] == pytest.approx(_row(out, "zmin")["rmse"], rel=1e-9)
    assert "## Whole processes, side by side" in (out / "bench.md").read_text()
    assert result["settings"]["oiiotool"] != "oiiotool not found"


@pytest.mark.slow  # the harness times whole processes: about a minute
def test_harness_has_rgbaz_bench_rows(harness_out, bench_out):
    """The harness is rgbaz bench plus rows: the same methods, the same errors (deterministic)."""
    h_out, _ = harness_out
    r_out, _ = bench_out
    harness = {r["method"]: r for r in json.loads((h_out / "bench.json").read_text())["rows"]
               if not r["timing"].startswith("whole process")}
    rgbaz = {r["method"]: r for r in json.loads((r_out / "bench.json").read_text())["rows"]}
    assert set(harness) == set(rgbaz)
    for method, row in rgbaz.items():
        if row["rmse"] is None:  # an I/O floor: time only
            assert harness[method]["rmse"] is None, method
            continue
        assert harness[method]["rmse"] == pytest.approx(row["rmse"], rel=1e-12), method


def test_deep_rows_time_against_the_io_floor_and_meet_the_identities(bench_out):
    """holdout, frontier, deepen and recolor rows: timed against the deep I/O floor, errors against the
    identities of docs/deep.md (half precision: the flattened images are half)."""
    out, _ = bench_out
    rows = {r["method"]: r for r in json.loads((out / "bench.json").read_text())["rows"] if r["family"] == "deep"}
    assert set(rows) == {"deep I/O floor", "deepen", "holdout", "holdout --frontier", "recolor --target-alpha"}
    for r in rows.values():
        assert r["baseline"] == "deep I/O floor" and r["median_s"] > 0 and r["time_ratio"] > 0
    assert rows["deepen"]["rmse"] == 0
    assert rows["holdout"]["max_abs"] < 2 ** -10
    assert rows["recolor --target-alpha"]["max_abs"] < 2 ** -10


def test_motion_rows_on_the_sample_scene():
    """The blur benchmark: error falls with more sub-frames and with more vector samples."""
    scene = SAMPLES / "moving_disc"
    need(scene)
    meta = json.loads((scene / "scene.json").read_text())
    rows = B.motion_rows(scene, meta, 1, subframe_counts=(4, 16, 64), sample_counts=(4, 32))
    assert [r.method for r in rows] == ["accumulate 4", "accumulate 16", "accumulate 64", "vector 4", "vector 32"]
    for r in rows:
        assert r.family == "motion" and r.error_vs == "truth.exr RGBA"
        assert r.median_s > 0 and r.rmse <= r.rmse_moving
    acc = [r.rmse_moving for r in rows[:3]]
    assert acc[0] > acc[1] > acc[2]  # error falls with more sub-frames
    assert rows[2].max_abs < 5e-3  # 64 sub-frames: the truth's own sampling
    assert rows[3].rmse_moving > rows[4].rmse_moving


def test_evenly_chosen_takes_the_slice_centres():
    assert B.evenly_chosen(64, 4) == [8, 24, 40, 56]
    assert B.evenly_chosen(5, 8) == [0, 1, 2, 3, 4]


def test_missing_layers_folder_is_a_usage_error(tmp_path):
    proc = run_rgbaz("bench", "--layers", tmp_path / "nope", "--repeat", 1)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "rgbaz: error:" in proc.stderr


def test_folder_without_scenes_is_a_usage_error(tmp_path):
    proc = run_rgbaz("bench", "--layers", tmp_path, "--repeat", 1)
    assert proc.returncode == 2 and "no scene folders" in proc.stderr


def test_default_layers_from_a_checkout(tmp_path, monkeypatch):
    """Run from elsewhere, rgbaz bench still finds the sample_layers/ of the checkout it runs from."""
    if B.checkout_root() is None:
        pytest.skip("rgbaz is not running from its checkout (not an editable install)")
    monkeypatch.chdir(tmp_path)
    assert B.find_layers_dir() == B.checkout_root() / "sample_layers"
    (tmp_path / "sample_layers").mkdir()
    assert B.find_layers_dir() == tmp_path / "sample_layers"  # the current folder's first


def test_installed_package_is_not_a_checkout(tmp_path, monkeypatch):
    site = tmp_path / "site-packages" / "rgbaz"
    site.mkdir(parents=True)
    monkeypatch.setattr(B, "__file__", str(site / "bench.py"))
    assert B.checkout_root() is None
    (tmp_path / "site-packages" / "sample_layers").mkdir()  # a stray folder is not a checkout either
    assert B.checkout_root() is None


def test_no_layers_outside_a_checkout_asks_for_layers(tmp_path):
    """An installed rgbaz (no checkout) run where there is no sample_layers/: one line, exit 2."""
    code = ("import sys, rgbaz.apps.bench as b\n"
            "b.checkout_root = lambda: None\n"
            "from rgbaz.cli.main import main\n"
            "main(['bench', '--repeat', '1'])\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0
    assert proc.stderr.startswith("rgbaz: error:") and "--layers DIR" in proc.stderr
    assert "Traceback" not in proc.stderr


def _tiny_result(tmp_path):
    rows = []
    for method, t, e in (("a", 1.0, 2.0), ("b", 2.0, 1.0)):
        r = B.Row("intersecting", "s", method, rmse=e)
        r.set_times([t])
        rows.append(r)
    B.add_ratios(rows)
    return {"machine": {"nproc": 1}, "settings": {"repeat": 1, "command": "test"},
            "rows": [asdict(r) for r in rows], "notes": []}


def test_without_matplotlib_there_is_no_plot_and_a_note(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    result = _tiny_result(tmp_path)
    paths = B.write_outputs(result, tmp_path / "out")
    assert [p.name for p in paths] == ["bench.json", "bench.csv", "bench.md"]
    assert not (tmp_path / "out" / "bench.png").exists()
    assert result["notes"] == [B.NO_MATPLOTLIB]
    assert B.NO_MATPLOTLIB in json.loads((tmp_path / "out" / "bench.json").read_text())["notes"]
    assert B.NO_MATPLOTLIB in (tmp_path / "out" / "bench.md").read_text()


def test_with_matplotlib_the_plot_is_written(tmp_path):
    pytest.importorskip("matplotlib")
    result = _tiny_result(tmp_path)
    paths = B.write_outputs(result, tmp_path / "out")
    assert [p.name for p in paths] == ["bench.json", "bench.csv", "bench.md", "bench.png"]
    assert result["notes"] == []


def test_cli_without_matplotlib_is_a_note_not_a_traceback(tmp_path):
    """A stand-in ``matplotlib`` that fails to import, as when the bench extra is not installed."""
    need(SMALL_SCENE)
    fake = tmp_path / "fake"
    (fake / "matplotlib").mkdir(parents=True)
    (fake / "matplotlib" / "__init__.py").write_text("raise ImportError('No module named matplotlib')\n")
    out = tmp_path / "out"
    proc = run_rgbaz("bench", "--layers", SMALL_SCENE, "--repeat", 1, "--out", out, env={"PYTHONPATH": str(fake)},
                     timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert f"note: {B.NO_MATPLOTLIB}" in proc.stdout
    assert sorted(p.name for p in out.iterdir()) == ["bench.csv", "bench.json", "bench.md"]


def test_library_bench_imports_no_plotting_or_cli(tmp_path):
    """Importing rgbaz.apps.bench loads neither matplotlib, click, numba nor the benchmarks' harness."""
    code = ("import sys, rgbaz.apps.bench\n"
            "print(sorted(m for m in ('matplotlib', 'click', 'numba', 'harness') if m in sys.modules))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_pareto_front():
    pts = [(1.0, 5.0), (2.0, 1.0), (3.0, 2.0), (4.0, 0.5), (5.0, 0.499)]
    # (3, 2) is beaten by (2, 1); (5, 0.499) is within 1% of (4, 0.5): not worth the time
    assert B.pareto_front(pts) == [0, 1, 3]
    assert B.pareto_front(pts, rel_tol=0.0) == [0, 1, 3, 4]


def test_out_that_is_a_file_fails_before_any_work(tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    proc = run_rgbaz("bench", "--layers", SCENE, "--repeat", 1, "--out", target, timeout=60)
    assert proc.returncode == 2 and "is not a folder" in proc.stderr
    assert "rgbaz bench:" not in proc.stderr  # no scene was run
