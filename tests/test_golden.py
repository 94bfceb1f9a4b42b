"""Golden command-line tests, as OpenImageIO's testsuite does them.

Each folder in ``tests/golden/`` is one case:

* ``cmd``: one shell line per command, run in a scratch copy of the folder
  (``rgbaz`` is the installed command; inputs are the folder's files or
  ``$SAMPLES/...`` for sample layers; ``$EXR`` is ../shared/exr-images and
  the case is skipped when a command uses it and it is absent);
* ``expected_rc`` (optional): the exit status of the last command (default 0);
* ``expected_stderr`` (optional): a regular expression the last command's
  stderr must match (full match of the stripped text);
* ``ref/NAME.exr``: a reference output; the case's command must write
  ``NAME.exr`` and it must match pixel for pixel within ``tolerance``
  (optional file, default 0: identical values) and have the same windows
  and channels.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import EXR_IMAGES, SAMPLES

#: the full `make test` only: `make test-fast` is the quick loop (README)
pytestmark = pytest.mark.slow

GOLDEN = Path(__file__).parent / "golden"
CASES = sorted(p.name for p in GOLDEN.iterdir() if (p / "cmd").exists()) if GOLDEN.exists() else []


def _case(name):
    """A case whose commands read ``$EXR`` (the real sample images) carries the realfiles marker."""
    uses_real = "$EXR" in (GOLDEN / name / "cmd").read_text()
    return pytest.param(name, marks=[pytest.mark.realfiles] if uses_real else [])


def _read_all(path):
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    if spec.deep:
        data = inp.read_native_deep_image()
        counts = np.array([data.samples(i) for i in range(data.pixels)])
        vals = [[data.deep_value(p, c, s) for p in range(data.pixels) for s in range(data.samples(p))]
                for c in range(data.channels)]
        inp.close()
        return spec, ("deep", counts, [np.asarray(v, np.float64) for v in vals])
    px = inp.read_image(0, 0, 0, spec.nchannels, "float")
    inp.close()
    return spec, np.asarray(px, np.float64)


def _windows(spec):
    return ((spec.x, spec.y, spec.width, spec.height),
            (spec.full_x, spec.full_y, spec.full_width, spec.full_height), tuple(spec.channelnames))


@pytest.mark.parametrize("case", [_case(c) for c in CASES])
def test_golden(case, tmp_path):
    src = GOLDEN / case
    work = tmp_path / case
    shutil.copytree(src, work)
    lines = [line for line in (src / "cmd").read_text().splitlines() if line.strip() and not line.startswith("#")]
    if any("$EXR" in line for line in lines) and not EXR_IMAGES.exists():
        pytest.skip(f"real files: {EXR_IMAGES} not present")
    env = dict(os.environ, SAMPLES=str(SAMPLES), EXR=str(EXR_IMAGES),
               PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    env.pop("RGBAZ_DEBUG", None)
    proc = None
    for line in lines:
        proc = subprocess.run(line, shell=True, cwd=work, env=env, capture_output=True, text=True,
                              timeout=300)
        if line is not lines[-1]:
            assert proc.returncode == 0, f"{line}\n{proc.stderr}"
    want_rc = int((src / "expected_rc").read_text()) if (src / "expected_rc").exists() else 0
    assert proc.returncode == want_rc, f"rc {proc.returncode} != {want_rc}\n{proc.stderr}"
    if (src / "expected_stderr").exists():
        pat = (src / "expected_stderr").read_text().strip()
        assert re.fullmatch(pat, proc.stderr.strip(), re.S), proc.stderr
    if want_rc != 0:
        assert "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    tol = float((src / "tolerance").read_text()) if (src / "tolerance").exists() else 0.0
    for ref in sorted((src / "ref").glob("*.exr")) if (src / "ref").exists() else []:
        out = work / ref.name
        assert out.exists(), f"{ref.name} was not written"
        rs, rp = _read_all(ref)
        os_, op = _read_all(out)
        assert _windows(rs) == _windows(os_)
        if isinstance(rp, tuple):
            assert np.array_equal(rp[1], op[1])
            for a, b in zip(rp[2], op[2], strict=True):
                np.testing.assert_allclose(b, a, rtol=0, atol=tol)
        else:
            np.testing.assert_allclose(op, rp, rtol=0, atol=tol, equal_nan=True)
