"""``rgbaz info``: header facts, value statistics and deep sample statistics.

Synthetic files are written with the OpenEXR bindings and every reported
number is recomputed here with numpy; the real images in
../shared/exr-images are cross-checked against the OpenEXR bindings' own
header values and deep sample counts (skipped when the folder is absent).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import EXR_IMAGES, exr_images, run_rgbaz

OpenEXR = pytest.importorskip("OpenEXR")

from rgbaz.apps.info import channel_stats, describe, sample_histogram  # noqa: E402
from rgbaz.io import check_file, read_deep_counts  # noqa: E402


def _write(path, channels, **header):
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    hdr.update(header)
    OpenEXR.File(hdr, dict(channels)).write(str(path))
    return path


def _box(x0, y0, x1, y1):
    return (np.array([x0, y0], np.int32), np.array([x1, y1], np.int32))


def _ref_stats(v):
    v = np.asarray(v, np.float64).ravel()
    fin = v[np.isfinite(v)]
    return {"count": v.size, "finite": fin.size, "nan": int(np.isnan(v).sum()),
            "posinf": int((v == np.inf).sum()), "neginf": int((v == -np.inf).sum()),
            "zero": int((v == 0).sum()),
            "min": float(fin.min()) if fin.size else None, "max": float(fin.max()) if fin.size else None}


# --------------------------------------------------------------------------- helpers

def test_channel_stats_matches_reference():
    rng = np.random.default_rng(3)
    v = rng.normal(size=500).astype(np.float32) * 100
    v[::7] = np.nan
    v[::11] = np.inf
    v[::13] = -np.inf
    v[::17] = 0
    assert channel_stats(v) == _ref_stats(v)
    assert channel_stats(np.array([np.nan, np.inf]))["min"] is None


def test_sample_histogram_bins_cover_every_pixel():
    rng = np.random.default_rng(4)
    counts = rng.integers(0, 70, size=1000)
    hist = sample_histogram(counts)
    assert sum(b["pixels"] for b in hist) == counts.size
    assert hist[0] == {"min": 0, "max": 0, "pixels": int((counts == 0).sum())}
    assert hist[-1]["min"] <= counts.max() <= hist[-1]["max"]
    for lo, hi in zip(hist, hist[1:], strict=False):
        assert hi["min"] == lo["max"] + 1
    for b in hist:
        assert b["pixels"] == int(((counts >= b["min"]) & (counts <= b["max"])).sum())


# --------------------------------------------------------------------------- flat files

@pytest.fixture
def flat_file(tmp_path):
    h, w = 6, 5
    rng = np.random.default_rng(5)
    z = rng.uniform(1, 100, (h, w)).astype(np.float32)
    z[0, 0], z[1, 1], z[2, 2], z[3, 3] = np.inf, np.nan, 0.0, -np.inf
    a = rng.uniform(0, 1, (h, w)).astype(np.float16)
    left_z = rng.uniform(5, 6, (h, w)).astype(np.float16)
    cam = np.arange(16, dtype=np.float32).reshape(4, 4)
    path = _write(tmp_path / "flat.exr", {
        "R": rng.random((h, w)).astype(np.float16), "G": rng.random((h, w)).astype(np.float16),
        "B": rng.random((h, w)).astype(np.float16), "A": a, "Z": z,
        "left.Z": left_z, "id": np.arange(h * w, dtype=np.uint32).reshape(h, w)},
        dataWindow=_box(10, 20, 14, 25), displayWindow=_box(0, 0, 63, 47),
        worldToCamera=cam, worldToNDC=cam * 2)
    return path, dict(z=z, a=a, left_z=left_z, cam=cam)


def test_flat_header_and_stats(flat_file):
    path, ref = flat_file
    d = describe(str(path))
    assert not d["multipart"] and not d["deep"] and len(d["parts"]) == 1
    p = d["parts"][0]
    assert p["data_window"] == [10, 20, 14, 25] and p["display_window"] == [0, 0, 63, 47]
    assert (p["width"], p["height"]) == (5, 6) and p["data_inside_display"]
    assert p["compression"] == "zip" and p["type"] == "scanlineimage"
    types = {c["name"]: c["type"] for c in p["channels"]}
    assert types == {"A": "half", "B": "half", "G": "half", "R": "half", "Z": "float",
                     "id": "uint", "left.Z": "half"}
    assert sorted(p["layers"][""]) == ["A", "B", "G", "R", "Z", "id"] and p["layers"]["left"] == ["Z"]
    assert set(p["stats"]) == {"A", "Z", "left.Z"}
    assert p["stats"]["Z"] == _ref_stats(ref["z"])
    assert p["stats"]["A"] == _ref_stats(ref["a"])
    assert p["stats"]["left.Z"] == _ref_stats(ref["left_z"])
    assert p["camera"]["worldToCamera"] == ref["cam"].tolist()
    assert p["camera"]["worldToNDC"] == (ref["cam"] * 2).tolist()


def test_all_channels_and_header_only(flat_file):
    path, _ = flat_file
    d = describe(str(path), all_channels=True)
    st = d["parts"][0]["stats"]
    assert set(st) == {"R", "G", "B", "A", "Z", "left.Z", "id"}
    assert st["id"]["min"] == 0 and st["id"]["max"] == 29  # uint read as uint, not normalised
    assert "stats" not in describe(str(path), stats=False)["parts"][0]


def test_cli_json_text_stdin_and_errors(flat_file, tmp_path):
    path, ref = flat_file
    proc = run_rgbaz("info", "--json", path)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)  # strict JSON: no NaN/Infinity tokens
    assert doc["files"][0]["parts"][0]["stats"]["Z"]["nan"] == 1
    text = run_rgbaz("info", path)
    assert text.returncode == 0 and "(10,20)-(14,25)" in text.stdout and "nan 1" in text.stdout
    stdin = run_rgbaz("info", "--json", "-", input=path.read_bytes())
    assert stdin.returncode == 0, stdin.stderr
    sd = json.loads(stdin.stdout)["files"][0]
    assert sd["file"] == "-" and sd["parts"] == doc["files"][0]["parts"]
    bad = tmp_path / "bad.exr"
    bad.write_bytes(path.read_bytes()[:300])
    both = run_rgbaz("info", "--json", path, bad, tmp_path / "missing.exr")
    assert both.returncode == 2
    errs = both.stderr.strip().splitlines()
    assert len(errs) == 2 and all(e.startswith("rgbaz: error: ") for e in errs), both.stderr
    assert "missing.exr: no such file" in errs[1]
    files = json.loads(both.stdout)["files"]
    assert files[0]["parts"] and "error" in files[1] and "error" in files[2]


def test_multipart_and_window_outside_display(tmp_path):
    h, w = 4, 3
    parts = [OpenEXR.Part({"compression": OpenEXR.PIZ_COMPRESSION, "type": OpenEXR.scanlineimage,
                           "dataWindow": _box(-5, -5, -5 + w - 1, -5 + h - 1),
                           "displayWindow": _box(0, 0, 9, 9)},
                          {"R": np.ones((h, w), np.float32), "A": np.full((h, w), 0.5, np.float32)}, "beauty"),
             OpenEXR.Part({"compression": OpenEXR.NO_COMPRESSION, "type": OpenEXR.scanlineimage,
                           "dataWindow": _box(0, 0, w - 1, h - 1), "displayWindow": _box(0, 0, 9, 9)},
                          {"Z": np.full((h, w), 7.0, np.float32)}, "depth")]
    OpenEXR.File(parts).write(str(tmp_path / "mp.exr"))
    d = describe(str(tmp_path / "mp.exr"))
    assert d["multipart"] and [p["name"] for p in d["parts"]] == ["beauty", "depth"]
    assert d["parts"][0]["data_window"] == [-5, -5, -3, -2] and not d["parts"][0]["data_inside_display"]
    assert d["parts"][0]["compression"] == "piz" and d["parts"][1]["compression"] == "none"
    assert d["parts"][0]["stats"]["A"]["min"] == 0.5 and d["parts"][1]["stats"]["Z"]["max"] == 7.0


# --------------------------------------------------------------------------- deep files

def _deep_file(path, h, w, seed=6, compression=OpenEXR.ZIPS_COMPRESSION):
    rng = np.random.default_rng(seed)
    Z = np.empty((h, w), dtype=object)
    A = np.empty((h, w), dtype=object)
    counts = rng.integers(0, 7, (h, w))
    counts[0, :] = 0
    for y in range(h):
        for x in range(w):
            n = counts[y, x]
            Z[y, x] = np.sort(rng.uniform(1, 50, n)).astype(np.float32) if n else None
            A[y, x] = rng.uniform(0, 1, n).astype(np.float16) if n else None
    OpenEXR.File({"compression": compression, "type": OpenEXR.deepscanline,
                  "dataWindow": _box(3, 4, 3 + w - 1, 4 + h - 1), "displayWindow": _box(0, 0, 31, 31)},
                 {"Z": Z.copy(), "A": A.copy()}).write(str(path))
    zs = np.concatenate([v for v in Z.ravel() if v is not None])
    as_ = np.concatenate([v for v in A.ravel() if v is not None])
    return counts, zs, as_


@pytest.mark.parametrize("compression", [OpenEXR.ZIPS_COMPRESSION, OpenEXR.NO_COMPRESSION])
def test_deep_sample_statistics(tmp_path, compression):
    counts, zs, as_ = _deep_file(tmp_path / "deep.exr", 9, 11, compression=compression)
    d = describe(str(tmp_path / "deep.exr"))
    p = d["parts"][0]
    assert d["deep"] and p["deep"] and p["type"] == "deepscanline"
    s = p["samples"]
    assert s["total"] == counts.sum() and s["max_per_pixel"] == counts.max()
    assert s["mean_per_pixel"] == pytest.approx(counts.mean())
    assert s["empty_pixels"] == (counts == 0).sum()
    assert s["histogram"] == sample_histogram(counts)
    assert p["stats"]["Z"] == _ref_stats(zs)
    assert p["stats"]["A"] == _ref_stats(as_)


def test_info_does_not_import_numba(tmp_path, flat_file):
    import subprocess
    import sys
    _deep_file(tmp_path / "deep.exr", 4, 4)
    code = ("import sys; from rgbaz.apps.info import describe; "
            f"describe({str(flat_file[0])!r}); describe({str(tmp_path / 'deep.exr')!r}); "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


# --------------------------------------------------------------------------- real files

def _real_files():
    if not EXR_IMAGES.exists():
        return []
    return sorted(p for p in EXR_IMAGES.rglob("*.exr") if "Damaged" not in p.parts)


@pytest.mark.realfiles
def test_real_files_against_openexr_bindings():
    exr_images()
    files = _real_files()
    proc = run_rgbaz("info", "--json", *files, timeout=300)
    docs = {d["file"]: d for d in json.loads(proc.stdout)["files"]}
    failures = [d for d in docs.values() if "error" in d]
    # the only unreadable file outside Damaged/ is the empty placeholder Ground.exr
    assert [d["file"] for d in failures] == [str(f) for f in files if f.stat().st_size == 0], proc.stderr
    assert proc.returncode == (2 if failures else 0)
    checked = 0
    for f in files:
        if f.stat().st_size == 0:
            continue
        d = docs[str(f)]
        ref = OpenEXR.File(str(f), separate_channels=True, header_only=True)
        parsed = check_file(str(f))
        assert len(d["parts"]) == len(ref.parts), f
        for p, rp in zip(d["parts"], ref.parts, strict=True):
            hdr = rp.header
            dw, disp = hdr["dataWindow"], hdr["displayWindow"]
            assert p["data_window"] == [*map(int, dw[0]), *map(int, dw[1])], f
            assert p["display_window"] == [*map(int, disp[0]), *map(int, disp[1])], f
            ref_channels = sorted(c.name for c in hdr["channels"])
            assert sorted(c["name"] for c in p["channels"]) == ref_channels, f
            # types from rgbaz's own header parser (the bindings give types only with pixels)
            ref_types = {c.name: c.type for c in parsed[p["index"]].channels}
            assert {c["name"]: c["type"] for c in p["channels"]} == ref_types, f
            if "name" in hdr:
                assert p["name"] == hdr["name"]
            checked += 1
    assert checked >= 30


@pytest.mark.realfiles
@pytest.mark.parametrize("rel", ["v2/LowResLeftView/Balls.exr", "v2/LowResLeftView/Trunks.exr"])
def test_real_deep_counts_against_openexr_bindings(rel):
    path = exr_images(rel)
    d = describe(str(path))
    p = d["parts"][0]
    ref = OpenEXR.File(str(path), separate_channels=True).parts[0].channels
    zobj = ref["Z"].pixels
    counts = np.fromiter((0 if v is None else len(v) for v in zobj.ravel()), dtype=np.int64, count=zobj.size)
    assert p["samples"]["total"] == counts.sum()
    assert p["samples"]["max_per_pixel"] == counts.max()
    assert p["samples"]["empty_pixels"] == (counts == 0).sum()
    assert p["samples"]["histogram"] == sample_histogram(counts)
    zs = np.concatenate([v for v in zobj.ravel() if v is not None])
    assert p["stats"]["Z"] == _ref_stats(zs)
    # the numba-free count reader of rgbaz.io.deep must agree
    assert np.array_equal(read_deep_counts(str(path)).ravel(), counts)


@pytest.mark.realfiles
def test_real_flat_stats_against_openexr_bindings():
    path = exr_images("Beachball", "singlepart.0001.exr")
    p = describe(str(path))["parts"][0]
    ch = OpenEXR.File(str(path), separate_channels=True).parts[0].channels
    for name in ("Z", "A", "left.Z", "left.A"):
        assert p["stats"][name] == _ref_stats(ch[name].pixels), name
