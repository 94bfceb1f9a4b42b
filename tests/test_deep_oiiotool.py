"""Merge + flatten of the Weta deep files against ``oiiotool --deepmerge --flatten``.

oiiotool (OpenImageIO's ``DeepData::merge_deep_pixels``) only tidies pixels
to which both images contribute samples: a pixel whose samples all come from
one input is copied, and its coincident (equal-Z) samples are never merged;
``--flatten`` then composites them with ``over`` in sort order instead of
the OpenEXR merge rule.  Where it does merge, it stores the merged sample
in the image's half channels.  Those are the only pixels where rgbaz and
oiiotool differ by more than half a half-float step, and this test checks
that every one of them is reproduced by emulating oiiotool's rule.
"""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

from conftest import exr_images
from rgbaz.io import read_deep
from rgbaz.kernels.deep import merge_colour
from rgbaz.ops.deep import flatten, merge, merge_flatten

NAMES = ("Leaves", "Balls", "Trunks")


@pytest.fixture(scope="module")
def weta(tmp_path_factory):
    from conftest import oiiotool_path

    exe = oiiotool_path()
    if not exe:
        pytest.skip("oiiotool not available")
    paths = [exr_images("v2", "LowResLeftView", f"{n}.exr") for n in NAMES]
    out = tmp_path_factory.mktemp("oiio") / "flat.exr"
    cmd = [exe, str(paths[0]), str(paths[1]), "--deepmerge", str(paths[2]), "--deepmerge", "--flatten", "-o", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(str(out))
    spec = buf.spec()
    px = buf.get_pixels(oiio.FLOAT)
    names = list(spec.channelnames)
    ref = np.stack([px[..., names.index(c)] for c in "RGBA"], -1)
    inputs = [read_deep(str(p)) for p in paths]
    return inputs, ref, (spec.x, spec.y)


def _ulp_half(v):
    v = np.maximum(np.abs(v), 2.0 ** -14)
    return 2.0 ** (np.floor(np.log2(v)) - 10)


def _samples(d, y, x):
    dw = d.data_window
    if not (dw.y0 <= y <= dw.y1 and dw.x0 <= x <= dw.x1):
        return []
    p = (y - dw.y0) * dw.width + (x - dw.x0)
    return [(float(d.z[i]), d.rgba[i].astype(np.float64)) for i in range(d.offsets[p], d.offsets[p + 1])]


def _oiiotool_pixel(per_input):
    """oiiotool's result for one pixel: copy if one input has samples, else sort + merge equal Z (in half)."""
    samples = sorted((s for ss in per_input for s in ss), key=lambda t: t[0])
    if sum(1 for ss in per_input if ss) > 1:
        merged = []
        for z, c in samples:
            if merged and merged[-1][0] == z:
                a1, a2 = min(max(merged[-1][1][3], 0), 1), min(max(c[3], 0), 1)
                m = [merge_colour(a1, merged[-1][1][k], a2, c[k]) for k in range(3)] + [a1 + a2 - a1 * a2]
                merged[-1] = (z, np.float16(m).astype(np.float64))
            else:
                merged.append((z, c))
        samples = merged
    acc = np.zeros(4)
    for _, c in samples:
        acc += (1 - acc[3]) * c
    return np.float16(acc).astype(np.float32)


def test_merge_flatten_matches_oiiotool(weta):
    inputs, ref, origin = weta
    flat = merge_flatten(inputs)
    assert flat.rgba.dtype == np.float16
    mine = np.zeros_like(ref)
    dw = flat.data_window
    mine[dw.y0 - origin[1]:dw.y1 - origin[1] + 1, dw.x0 - origin[0]:dw.x1 - origin[0] + 1] = flat.rgba
    diff = np.abs(mine - ref)
    rmse = np.sqrt((diff ** 2).mean(axis=(0, 1)))
    assert np.all(rmse < 1e-3), rmse
    assert np.array_equal(mine[..., 3], ref[..., 3])  # alpha agrees exactly
    beyond = np.argwhere((diff > 0.5 * _ulp_half(np.maximum(np.abs(mine), np.abs(ref)))).any(-1))
    assert len(beyond) < 100
    for y, x in beyond:
        per = [_samples(d, y + origin[1], x + origin[0]) for d in inputs]
        zs = [z for ss in per for z, _ in ss]
        assert len(set(zs)) < len(zs), f"pixel {x},{y} differs without coincident samples"
        emulated = _oiiotool_pixel(per)
        tol = 0.5 * _ulp_half(ref[y, x]) + 1e-7
        assert np.all(np.abs(emulated - ref[y, x]) <= tol), (x, y, mine[y, x], ref[y, x], emulated)


def test_cli_merge_then_flatten_equals_library(weta, tmp_path):
    from conftest import run_rgbaz
    from rgbaz.io import read_layer

    inputs, _, _ = weta
    paths = [str(exr_images("v2", "LowResLeftView", f"{n}.exr")) for n in NAMES]
    m, f, c = tmp_path / "m.exr", tmp_path / "f.exr", tmp_path / "c.exr"
    for args in (["merge", *paths, "-o", m], ["flatten", m, "-o", f], ["comp", *paths, "-o", c]):
        proc = run_rgbaz(*args)
        assert proc.returncode == 0, proc.stderr
    deep = read_deep(str(m))
    want = merge(inputs)
    assert deep.tidy and np.array_equal(deep.offsets, want.offsets)
    assert np.array_equal(deep.z, want.z)
    np.testing.assert_array_equal(deep.rgba, want.rgba.astype(np.float16).astype(np.float32))  # stored as half
    # flatten of the written (half) deep file, and comp straight from the inputs
    for out, lib in ((f, flatten(deep)), (c, merge_flatten(inputs))):
        got = read_layer(str(out))
        np.testing.assert_array_equal(got.rgba, lib.rgba)
        np.testing.assert_array_equal(got.z, lib.z)
