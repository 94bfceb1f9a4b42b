"""Build the ahead-of-time kernels of :mod:`rgbaz.kernels.aot` (development time only).

``python -m rgbaz.kernels.aot_build [--if-stale]`` (``make aot``; ``make
setup`` runs it) compiles every kernel of :data:`~rgbaz.kernels.aot.EXPORTS`
with numba's ahead-of-time compiler (``numba.pycc``) into an extension
module next to the kernels and writes the stamp that run time checks.  This
is the only part of the ahead-of-time machinery that imports numba, and it
does so only when it builds (``--if-stale`` on a current build answers in
about 0.2 s).

pycc compiles with its own flags, so the build adjusts numba for its
duration (and restores it): each kernel gets the fastmath flags and the GIL
release of :data:`rgbaz.kernels.jit.PARALLEL`, the error model it has under
the JIT, the host's own CPU features, no reference counting (but in
:data:`REFCOUNTED`), and the kernels of :data:`PARFOR_PIPELINE` numba's
parallel pipeline with sequential lowering.

A failed build leaves numba's JIT in charge (slower start-up, the same
results): it writes a stamp saying why, warns and exits 0, so a machine
without a C compiler can still run rgbaz.  With ``RGBAZ_REQUIRE_AOT=1``
(CI) it exits 1 instead, and the tests that need the compiled kernels fail
rather than skip.
"""
from __future__ import annotations

import importlib
import json
import os
import sys
from pathlib import Path

from . import aot

#: set to 1 where the compiled kernels must exist (CI): a failed build exits 1, tests needing them fail
REQUIRE_ENV = "RGBAZ_REQUIRE_AOT"

#: kernels compiled through numba's parallel pipeline with its loops lowered in sequence (no thread
#: pool: that would need numba at run time).  Without the parfor passes these run 2-5x slower than
#: their jitted prange bodies.  On comp2_rows, flatten_rows and the N-layer over_rows, zmin_rows and
#: comp_rows the pipeline with sequential lowering changed results (row minima, flattened Z,
#: composites), so they keep the plain one, 1.4-2x slower per thread.  tests/test_aot.py checks every
#: kernel's bytes against the JIT.
PARFOR_PIPELINE = frozenset({"comp2_candidates", "tidy_count", "tidy_fill"})

#: kernels whose compiled copies keep numba's reference counting (NRT).  The others allocate nothing
#: (arrays come in preallocated), so their copies go without: under the plain pipeline every array
#: passed into an inlined helper is an alias whose count is raised and lowered with an atomic call,
#: per pixel (comp_rows ran 3x slower with it).  tidy_count sorts long runs with numba's sort,
#: which allocates.
REFCOUNTED = frozenset({"tidy_count"})

_SCALARS = {"i64": "int64", "f64": "float64", "bool": "boolean"}


def required() -> bool:
    """True when :data:`REQUIRE_ENV` asks for the compiled kernels (any value but empty or 0)."""
    return os.environ.get(REQUIRE_ENV, "") not in ("", "0")


def numba_signature(spec: str) -> str:
    """The numba signature of an argument spec of :data:`~rgbaz.kernels.aot.EXPORTS`.

    >>> numba_signature("u64:2 f32:1r bool i64")
    'void(uint64[:, ::1], float32[::1], boolean, int64)'
    """
    args = []
    for tok in spec.split():
        if ":" in tok:
            t, nd = tok.split(":")
            nd = int(nd.rstrip("r"))
            args.append(f"{aot.DTYPES[t]}[{', '.join([':'] * (nd - 1) + ['::1'])}]")
        else:
            args.append(_SCALARS[tok])
    return f"void({', '.join(args)})"


def _kernel(module: str, name: str):
    return getattr(importlib.import_module(f"rgbaz.kernels.{module}"), name)


def build(verbose: bool = True) -> Path:
    """Compile every kernel of :data:`~rgbaz.kernels.aot.EXPORTS` next to the kernels; write the stamp."""
    import warnings

    import numba
    from numba.core import codegen, compiler, cpu
    from numba.core.errors import NumbaPendingDeprecationWarning

    with warnings.catch_warnings():
        # numba.pycc announces on import that it will be removed (rgbaz uses it while numba has it)
        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
        import numba.pycc.compiler as pycc_compiler
        from numba.pycc import CC
    import numba.parfors.parfor as parfor

    from .jit import PARALLEL

    before = aot.fingerprint()

    class Flags(compiler.Flags):
        """pycc's flags plus what :data:`rgbaz.kernels.jit.PARALLEL` gives the jitted drivers: its
        fastmath flags and the GIL released (the same bytes as the JIT)."""

        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.fastmath = cpu.FastMathOptions(PARALLEL["fastmath"])
            self.release_gil = PARALLEL["nogil"]

    # the error model each kernel has under the JIT: numba compiles every prange body with numpy's
    # (no zero-division branches), a serial kernel keeps Python's (ZeroDivisionError)
    prange_drivers = {name for name, (module, _, _) in aot.EXPORTS.items()
                      if _kernel(module, name).targetoptions.get("parallel")}

    def compile_extra(typingctx, targetctx, func, args, return_type, flags, locals, **kw):
        flags = flags.copy()
        flags.error_model = "numpy" if func.__name__ in prange_drivers else "python"
        flags.nrt = func.__name__ in REFCOUNTED
        if func.__name__ in PARFOR_PIPELINE:
            flags.auto_parallel = cpu.ParallelOptions(True)
        return saved_compile(typingctx, targetctx, func, args, return_type, flags, locals, **kw)

    saved = pycc_compiler.Flags, codegen.AOTCPUCodegen._customize_tm_features
    saved_lowering = parfor.sequential_parfor_lowering
    saved_compile = pycc_compiler.compile_extra
    pycc_compiler.Flags = Flags
    pycc_compiler.compile_extra = compile_extra
    parfor.sequential_parfor_lowering = True
    # the host's own CPU features, as numba's JIT uses (not the CPU model's nominal set)
    codegen.AOTCPUCodegen._customize_tm_features = lambda self: self._get_host_cpu_features()
    try:
        for old in aot.HERE.glob(f"{aot.MODULE}.*"):
            if old != aot.STAMP:
                old.unlink()
        cc = CC(aot.MODULE)
        cc.output_dir = str(aot.HERE)
        cc.target_cpu = "host"
        cc.verbose = False
        for name, (module, _, specs) in aot.EXPORTS.items():
            fn = _kernel(module, name).py_func
            for k, spec in enumerate(specs):
                cc.export(aot.symbol(name, k), numba_signature(spec))(fn)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
            cc.compile()
    finally:
        pycc_compiler.Flags, codegen.AOTCPUCodegen._customize_tm_features = saved
        pycc_compiler.compile_extra = saved_compile
        parfor.sequential_parfor_lowering = saved_lowering
    if aot.fingerprint() != before:
        raise RuntimeError("the kernel sources changed during the build; run it again")
    lib = aot.library_file()
    if lib is None:
        raise RuntimeError(f"pycc wrote no {aot.MODULE} module into {aot.HERE}")
    aot.STAMP.write_text(json.dumps({"fingerprint": before, "library": aot.file_id(lib),
                                     "numba": numba.__version__, "exports": sorted(aot.EXPORTS)},
                                    indent=1) + "\n")
    if verbose:
        n = sum(len(s) for _, _, s in aot.EXPORTS.values())
        print(f"rgbaz: compiled {n} kernel signatures ahead of time into {lib.name}")
    return lib


def _current(stamp: dict) -> bool:
    """True when ``stamp`` is for the current sources, Python, numpy, numba and CPU, and either records
    a failure or names the module file that is there."""
    lib = aot.library_file()
    return stamp.get("fingerprint") == aot.fingerprint() and bool(
        stamp.get("failed") or (lib is not None and stamp.get("library") == aot.file_id(lib)))


def main(argv=None) -> int:
    """``python -m rgbaz.kernels.aot_build [--if-stale]``: build (``--if-stale``: only when the stamp is
    not current; a failed build is not retried until something it depends on changes).  Exit status
    0, or 1 for a failed build (a current failed one with ``--if-stale``) when :func:`required`."""
    import argparse
    import time

    ap = argparse.ArgumentParser(prog="python -m rgbaz.kernels.aot_build")
    ap.add_argument("--if-stale", action="store_true", help="build only when the stamp is not current")
    if ap.parse_args(argv).if_stale:
        stamp = aot.read_stamp()
        if _current(stamp):
            if stamp.get("failed") and required():
                print(f"rgbaz: error: the ahead-of-time kernels were not built ({stamp['failed']}) and "
                      f"{REQUIRE_ENV} is set", file=sys.stderr)
                return 1
            return 0
    t = time.perf_counter()
    aot.STAMP.unlink(missing_ok=True)
    try:
        build()
    except Exception as e:  # a failed build leaves numba's JIT in charge: slower start-up, same results
        why = f"{type(e).__name__}: {e}".splitlines()[0][:300]
        aot.STAMP.write_text(json.dumps({"fingerprint": aot.fingerprint(), "failed": why}, indent=1) + "\n")
        if required():
            print(f"rgbaz: error: the ahead-of-time kernels were not built ({why}) and {REQUIRE_ENV} is set",
                  file=sys.stderr)
            return 1
        print(f"rgbaz: warning: the ahead-of-time kernels were not built ({why}); "
              "commands will use numba's JIT", file=sys.stderr)
        return 0
    print(f"rgbaz: ahead-of-time build took {time.perf_counter() - t:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
