"""The wheel build's one addition to pyproject.toml: the ahead-of-time kernels go into the wheel.

Everything else (metadata, dependencies, packages) is in pyproject.toml.  ``build_py`` copies the
sources, then runs ``python -m rgbaz.kernels.aot_build --out <build_lib>/rgbaz/kernels``: it copies a
current build from the source tree (``make aot`` has run: seconds) or compiles one copy per target
(host and x86-64-v3, minutes).  A failed compile (no C compiler, no Python headers) warns and the wheel
carries no compiled kernels (rgbaz then runs numba's JIT and says so); with ``RGBAZ_REQUIRE_AOT=1`` it
fails the wheel build, as does a build environment without numba (``[build-system] requires`` has it).
An editable install (``pip install -e``, ``make setup``) skips this: ``make aot`` builds in place.
The wheel holds extension modules, so it is tagged for this platform and Python (docs/install.md).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.dist import Distribution

HERE = Path(__file__).resolve().parent


class BuildWithKernels(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        out = Path(self.build_lib).resolve() / "rgbaz" / "kernels"
        # the source tree's rgbaz, not an installed one: its kernels are what the wheel carries
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")])))
        done = subprocess.run([sys.executable, "-m", "rgbaz.kernels.aot_build", "--out", str(out)],
                              cwd=HERE, env=env)
        if done.returncode:
            raise SystemExit(f"rgbaz: the ahead-of-time kernel build failed (exit {done.returncode})")


class PlatformDistribution(Distribution):
    """The wheel carries compiled modules: tag it for this platform, not py3-none-any."""

    def has_ext_modules(self):
        return True


setup(cmdclass={"build_py": BuildWithKernels}, distclass=PlatformDistribution)
