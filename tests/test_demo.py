"""``make demo`` (rgbaz.apps.demo): the README's first command runs every kind of scene in sample_layers."""
from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import SAMPLES

#: the full `make test` only: `make test-fast` is the quick loop (README)
pytestmark = pytest.mark.slow


def test_demo_runs_each_kind_of_scene(tmp_path):
    """One scene per operator (over, comp, shadow, blur without a truth image): exit 0, an output and a PNG
    preview per job, an RMSE where the scene has a truth image and "-" where it has none."""
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    for name in ("silhouettes", "crossing_planes", "shadow_sphere", "strobe_pan"):
        (scenes / name).symlink_to(SAMPLES / name)
    out = tmp_path / "demo"
    p = subprocess.run([sys.executable, "-m", "rgbaz.apps.demo", str(scenes), str(out)], capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    table = {tuple(line.split()[:2]): line.split()[-1] for line in p.stdout.splitlines()
             if line.split()[:1] and line.split()[0] in {"silhouettes", "crossing_planes", "shadow_sphere",
                                                          "strobe_pan"}}
    assert table[("strobe_pan", "blur")] == "-"
    for key in [("silhouettes", "over"), ("crossing_planes", "comp"), ("shadow_sphere", "shadow")]:
        assert float(table[key]) < 0.05, (key, table)
    assert (out / "strobe_pan.blur.exr").exists() and (out / "strobe_pan.blur.png").exists()
    assert (out / "silhouettes.truth.png").exists()
    assert "camera motion" in p.stderr
