"""Build the ahead-of-time kernels of :mod:`rgbaz.kernels.aot` (build time only).

``python -m rgbaz.kernels.aot_build [--if-stale] [--targets host,x86-64-v2] [--out DIR]``
(``make aot``; ``make setup`` and a wheel build run it) compiles every kernel of
:data:`~rgbaz.kernels.aot.EXPORTS` with numba's ahead-of-time compiler
(``numba.pycc``) once per target CPU (:data:`~rgbaz.kernels.aot.TARGETS`: the
build machine's own, ``host``, and portable levels such as ``x86-64-v2``)
into an extension module ``_aot_kernels_<target>`` next to the kernels, and
writes the stamp that run time checks.  This is the only part of the
ahead-of-time machinery that imports numba, and it does so only when it
builds (``--if-stale`` on a current build answers in about 0.2 s).  Several
targets are built in parallel processes, one per core.  Building into another
folder (``--out``, the wheel's build folder) copies a current build from the
package folder instead of compiling it again.

pycc compiles with its own flags, so the build adjusts numba for its
duration (and restores it): each kernel gets the fastmath flags and the GIL
release of :data:`rgbaz.kernels.jit.PARALLEL`, the error model it has under
the JIT, for ``host`` the host's own CPU features (for a portable target
those of the named CPU level), no reference counting (but in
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
import shutil
import subprocess
import sys
import time
from pathlib import Path

from . import aot

#: set to 1 where the compiled kernels must exist (CI): a failed build exits 1, tests needing them fail
REQUIRE_ENV = "RGBAZ_REQUIRE_AOT"
#: the targets to build, comma-separated (default :data:`rgbaz.kernels.aot.DEFAULT_TARGETS`; empty: none)
TARGETS_ENV = "RGBAZ_AOT_TARGETS"

#: the one warning filtered while pycc is used: numba announces on importing numba.pycc that it is pending
#: deprecation (rgbaz uses it while numba has it); every other warning, numba's too, is shown
PYCC_WARNING = r"The 'pycc' module is pending deprecation"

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


def build(target: aot.Target | None = None, out: Path | None = None, verbose: bool = True) -> Path:
    """Compile every kernel of :data:`~rgbaz.kernels.aot.EXPORTS` for ``target`` (default: host) into
    ``out`` (default: next to the kernels); write its stamp."""
    import warnings

    target = target or aot.TARGETS["host"]
    out = Path(out or aot.HERE)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=PYCC_WARNING)
        import numba
        import numba.pycc.compiler as pycc_compiler
        from numba.core import codegen, compiler, cpu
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
    if not target.portable:
        # the host's own CPU features, as numba's JIT uses (not the CPU model's nominal set); a portable
        # target keeps pycc's default, the named CPU level's own features
        codegen.AOTCPUCodegen._customize_tm_features = lambda self: self._get_host_cpu_features()
    try:
        out.mkdir(parents=True, exist_ok=True)
        for old in out.glob(f"{target.module}.*"):
            old.unlink()
        cc = CC(target.module)
        cc.output_dir = str(out)
        cc.target_cpu = target.cpu
        cc.verbose = False
        for name, (module, _, specs) in aot.EXPORTS.items():
            fn = _kernel(module, name).py_func
            for k, spec in enumerate(specs):
                cc.export(aot.symbol(name, k), numba_signature(spec))(fn)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=PYCC_WARNING)
            cc.compile()
    finally:
        pycc_compiler.Flags, codegen.AOTCPUCodegen._customize_tm_features = saved
        pycc_compiler.compile_extra = saved_compile
        parfor.sequential_parfor_lowering = saved_lowering
    if aot.fingerprint() != before:
        raise RuntimeError("the kernel sources changed during the build; run it again")
    lib = target.library_file(out)
    if lib is None:
        raise RuntimeError(f"pycc wrote no {target.module} module into {out}")
    target.stamp(out).write_text(json.dumps(_stamp(target, before, lib) | {"numba": numba.__version__},
                                            indent=1) + "\n")
    if verbose:
        n = sum(len(s) for _, _, s in aot.EXPORTS.values())
        print(f"rgbaz: compiled {n} kernel signatures ahead of time for {target.name} into {lib.name}")
    return lib


def _stamp(target: aot.Target, fp: dict, lib: Path | None) -> dict:
    """The stamp of ``target``: what it was built from, for which CPU, and the module file (None: failed)."""
    stamp = {"target": target.name, "fingerprint": fp,
             "cpu": None if target.portable else aot.cpu_fingerprint(), "requires": sorted(target.requires)}
    if lib is not None:
        stamp |= {"library": aot.file_id(lib), "exports": sorted(aot.EXPORTS)}
    return stamp


def _current(target: aot.Target, where: Path) -> bool:
    """True when ``target``'s stamp in ``where`` is for the current sources, Python, numpy, numba and (host)
    CPU, and either records a failure or names the module file that is there."""
    stamp = aot.read_stamp(target, where)
    if not stamp or stamp.get("fingerprint") != aot.fingerprint() or stamp.get("requires") != sorted(target.requires):
        return False
    if not target.portable and stamp.get("cpu") != aot.cpu_fingerprint():
        return False
    lib = target.library_file(where)
    return bool(stamp.get("failed") or (lib is not None and stamp.get("library") == aot.file_id(lib)))


def default_targets() -> list[str]:
    """:data:`TARGETS_ENV` or :data:`rgbaz.kernels.aot.DEFAULT_TARGETS`."""
    env = os.environ.get(TARGETS_ENV)
    if env is None:
        return list(aot.DEFAULT_TARGETS)
    return [t.strip() for t in env.split(",") if t.strip()]


def _build_one(target: aot.Target, out: Path) -> str:
    """Build ``target`` into ``out`` in this process; "" or why it failed (recorded in its stamp)."""
    t = time.perf_counter()
    target.stamp(out).unlink(missing_ok=True)
    try:
        build(target, out)
    except Exception as e:  # a failed build leaves numba's JIT in charge: slower start-up, same results
        why = f"{type(e).__name__}: {e}".splitlines()[0][:300]
        out.mkdir(parents=True, exist_ok=True)
        target.stamp(out).write_text(json.dumps(_stamp(target, aot.fingerprint(), None) | {"failed": why},
                                                indent=1) + "\n")
        return why
    print(f"rgbaz: ahead-of-time build for {target.name} took {time.perf_counter() - t:.0f} s")
    return ""


def _reuse(target: aot.Target, out: Path) -> bool:
    """Copy a current, successful build of ``target`` from the package folder into ``out`` (a wheel build
    of a tree where ``make aot`` has run: the same sources, Python, numpy, numba and CPU give the same module)."""
    if out.resolve() == aot.HERE or not _current(target, aot.HERE) or aot.read_stamp(target).get("failed"):
        return False
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob(f"{target.module}.*"):
        old.unlink()
    shutil.copy2(target.library_file(), out)
    shutil.copy2(target.stamp(), out)
    print(f"rgbaz: reused the current ahead-of-time build for {target.name} ({target.library_file().name})")
    return True


def main(argv=None) -> int:
    """``python -m rgbaz.kernels.aot_build [--if-stale] [--targets T,...] [--out DIR] [--jobs N]``: build
    (``--if-stale``: only the targets whose stamp is not current; a failed build is not retried until
    something it depends on changes).  Exit status 0, or 1 when a build failed (or, with ``--if-stale``,
    a current failed one is there) and :func:`required`."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m rgbaz.kernels.aot_build")
    ap.add_argument("--if-stale", action="store_true", help="build only the targets whose stamp is not current")
    ap.add_argument("--targets", help=f"comma-separated, best first, from {', '.join(aot.TARGETS)} "
                                      f"(default: ${TARGETS_ENV} or {','.join(aot.DEFAULT_TARGETS)})")
    ap.add_argument("--out", type=Path, default=aot.HERE, help="where to write the modules (default: the package)")
    ap.add_argument("--jobs", type=int, default=0, help="parallel builds (default: one per core)")
    ap.add_argument("--no-reuse", action="store_true", help="with --out: compile even when the package "
                                                            "folder holds a current build")
    args = ap.parse_args(argv)
    names = [t.strip() for t in args.targets.split(",") if t.strip()] if args.targets is not None \
        else default_targets()
    unknown = [n for n in names if n not in aot.TARGETS]
    if unknown:
        print(f"rgbaz: error: unknown ahead-of-time target {', '.join(unknown)} (known: "
              f"{', '.join(aot.TARGETS)})", file=sys.stderr)
        return 2
    out = args.out.resolve()
    todo, failed_before = [], []
    for name in names:
        target = aot.TARGETS[name]
        if args.if_stale and _current(target, out):
            if aot.read_stamp(target, out).get("failed"):
                failed_before.append(name)
            continue
        if not args.no_reuse and _reuse(target, out):
            continue
        todo.append(target)
    jobs = args.jobs or len(os.sched_getaffinity(0))
    if len(todo) == 1 or jobs <= 1:
        for target in todo:
            why = _build_one(target, out)
            if why:
                _report(target.name, why)
    elif todo:  # one process per target (each adjusts numba's globals for its own CPU); each reports itself
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(aot.HERE.parents[1])] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])))
        running = []
        for target in todo:
            while sum(p.poll() is None for p in running) >= jobs:
                time.sleep(0.5)
            running.append(subprocess.Popen([sys.executable, "-m", "rgbaz.kernels.aot_build", "--targets",
                                             target.name, "--out", str(out), "--no-reuse", "--jobs", "1"], env=env))
        for p in running:
            p.wait()
    if required():
        for name in failed_before:  # not retried (nothing changed), but an error where the kernels must exist
            _report(name, aot.read_stamp(aot.TARGETS[name], out)["failed"])
    stamps = [aot.read_stamp(aot.TARGETS[n], out) for n in names]
    return 1 if required() and any(not st or st.get("failed") for st in stamps) else 0


def _report(name: str, why: str) -> None:
    if required():
        print(f"rgbaz: error: the ahead-of-time kernels for {name} were not built ({why}) and {REQUIRE_ENV} "
              "is set", file=sys.stderr)
    else:
        print(f"rgbaz: warning: the ahead-of-time kernels for {name} were not built ({why}); commands will "
              "use another copy or numba's JIT", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
