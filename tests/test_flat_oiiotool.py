"""over and zmin agree with oiiotool --over and --zover on the sample layers (skipped without oiiotool)."""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from conftest import SAMPLES, run_rgbaz

pytestmark = pytest.mark.oiiotool

SCENES = ["silhouettes", "crossing_planes", "translucent"]


def layers_of(name):
    d = SAMPLES / name
    if not (d / "scene.json").exists():
        pytest.skip(f"{d} not generated")
    return [str(d / n) for n in json.loads((d / "scene.json").read_text())["layers"]]


def read_full(path):
    """RGBA and Z (if any) over the display window, float64 (outside the data window: empty)."""
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(str(path))
    spec = buf.spec()
    full = oiio.ROI(spec.full_x, spec.full_x + spec.full_width, spec.full_y, spec.full_y + spec.full_height)
    names = list(spec.channelnames)
    px = np.asarray(buf.get_pixels(oiio.FLOAT, full), np.float64)
    rgba = np.stack([px[..., names.index(c)] for c in "RGBA"], axis=-1)
    return rgba, (px[..., names.index("Z")] if "Z" in names else None)


@pytest.mark.parametrize("name", SCENES)
def test_over_agrees_with_oiiotool(name, oiiotool, tmp_path):
    files = layers_of(name)
    ours, theirs = tmp_path / "ours.exr", tmp_path / "theirs.exr"
    p = run_rgbaz("over", *files, "-o", ours)
    assert p.returncode == 0, p.stderr
    # build "f0 f1 --over" left to right: ((f0 over f1) over f2) == f0 over (f1 over f2) (associative)
    args = [oiiotool, files[0], files[1], "--over"]
    for f in files[2:]:
        args += [f, "--over"]
    subprocess.run(args + ["-o", str(theirs)], check=True, capture_output=True)
    a, _ = read_full(ours)
    b, _ = read_full(theirs)
    np.testing.assert_allclose(a, b, atol=2e-3)


@pytest.mark.parametrize("name", SCENES)
def test_zmin_agrees_with_oiiotool_zover(name, oiiotool, tmp_path):
    files = layers_of(name)
    ours, theirs = tmp_path / "ours.exr", tmp_path / "theirs.exr"
    p = run_rgbaz("zmin", *files, "-o", ours)
    assert p.returncode == 0, p.stderr
    args = [oiiotool, files[0], files[1], "--zover"]
    for f in files[2:]:
        args += [f, "--zover"]
    subprocess.run(args + ["-o", str(theirs)], check=True, capture_output=True)
    a, za = read_full(ours)
    b, zb = read_full(theirs)
    # oiiotool's zover is "nearer over farther"; where the nearer pixel is opaque (or nothing is
    # there) that is zmin exactly, so compare there.
    sure = (a[..., 3] >= 1.0) | (b[..., 3] == 0.0)
    assert sure.mean() > 0.5
    np.testing.assert_allclose(a[sure], b[sure], atol=1e-3)
