"""Ahead-of-time compiled copies of the kernels a single command runs, so it need not load numba.

This module is the run time: which copy serves a call (the stamp check, the
choice of CPU target, the per-call type check, the thread bands,
:func:`kernels`, the notice when numba has to compile); it never imports
numba.  The build is :mod:`rgbaz.kernels.aot_build`.

Why: a command that composites one frame spends 5-30 ms in its kernels but
about 0.4 s importing numba and loading its first cached kernel (numba
rebuilds its typing and target contexts before it can run anything from
its cache), and 5-15 s compiling them when its cache is empty (a fresh farm
node, a new install).  oiiotool starts in 20 ms.  So the build compiles the
kernels of :data:`EXPORTS` once more, with numba's ahead-of-time compiler
(``numba.pycc``), into ordinary extension modules next to this file
(``_aot_kernels_<target>*.so``) that import in under a millisecond.  They
are the same Python functions as the jitted ones, compiled with the same
fastmath flags (:mod:`rgbaz.kernels.jit`) and numba's error model for
``prange`` bodies, so on the CPU they are compiled for they give the same
bytes as the JIT there (``tests/test_aot.py`` checks every kernel).

Targets (:data:`TARGETS`): ``host`` is compiled for the build machine's
exact CPU and runs only on a CPU with the same flags; the portable levels
(``x86-64-v2`` ...) run on any CPU that has their features, so one install
(a wheel, a shared network folder) serves a farm of mixed CPUs.  Run time
takes the first usable copy in :data:`TARGETS` order (``RGBAZ_AOT_TARGET``
names one).  A copy is usable when it was built from the current kernel
sources for this Python (major.minor) and numpy (major) and this CPU has
what it was compiled for (:func:`unusable`).

How a kernel is chosen (:func:`kernels`): the compiled copy when one is
usable, its argument types match, ``RGBAZ_KERNELS`` is not ``jit``, and numba is
not already loaded (once it is, the rest of numba's start-up is a cached
dispatch per kernel, and its kernels have a thread pool).  Otherwise, and
for every kernel without a compiled copy, numba's dispatcher; when numba
is about to compile rather than load from its cache, one line on stderr
says so (:data:`notify`).  A compiled copy has no thread pool
(``prange`` is ``range`` there), so the caller splits its rows
(:data:`SLICE_ROWS`) or its row range (:data:`ROW_RANGE`) into about
eight bands per thread, which the threads take in turn with the GIL
released; rows are independent, so the bytes do not depend on the split.
Kernels marked :data:`WHOLE` run on one thread.

Build: ``python -m rgbaz.kernels.aot_build`` (``make aot``; ``make setup``
and a wheel build do it).  ``RGBAZ_KERNELS=jit`` forces numba; ``=aot`` uses
the compiled copies even when numba is loaded and fails loudly when an
exported kernel has no usable copy for its arguments (tests and benchmarks
use both).
"""
from __future__ import annotations

import hashlib
import importlib
import itertools
import json
import os
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
#: the compiled modules are ``_aot_kernels_<target>`` (:class:`Target`), each with a ``.json`` stamp
MODULE = "_aot_kernels"

#: array dtypes of the argument specs of :data:`EXPORTS`
DTYPES = {"i8": "int8", "u8": "uint8", "u16": "uint16", "u32": "uint32", "u64": "uint64", "i32": "int32",
          "i64": "int64", "f32": "float32", "f64": "float64"}

#: how a compiled copy is split over threads: not at all, by slicing the arrays that have one row
#: per image row (per-pixel kernels), or by its last two arguments, a row range (``row0, row1``)
WHOLE, SLICE_ROWS, ROW_RANGE = "whole", "slice rows", "row range"

#: kernel -> (module under rgbaz.kernels, how it is split, argument specs, one per compiled
#: signature).  ``T:N`` is a writeable C-contiguous N-d array of dtype T (``T:Nr``: may be read-only);
#: ``i64``, ``f64``, ``bool`` scalars.
EXPORTS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "over2_half_rows": ("flat", SLICE_ROWS, ("u64:2 f32:2 u64:2 f32:2 u64:2 f32:2 bool",)),
    "over2_float_rows": ("flat", SLICE_ROWS, ("f32:3 f32:2 f32:3 f32:2 f32:3 f32:2 bool",)),
    "zmin2_half_rows": ("flat", SLICE_ROWS, ("u64:2 f32:2 u64:2 f32:2 u64:2 f32:2",)),
    "zmin2_float_rows": ("flat", SLICE_ROWS, ("f32:3 f32:2 f32:3 f32:2 f32:3 f32:2",)),
    "over_rows": ("flat", ROW_RANGE, ("u16:4 f32:3 u8:1 i64:2 f32:1 u16:3 f32:2 bool i64 i64",
                                      "f32:4 f32:3 u8:1 i64:2 f32:1 f32:3 f32:2 bool i64 i64")),
    "zmin_rows": ("flat", ROW_RANGE, ("u16:4 f32:3 i64:2 u16:3 f32:2 i64 i64",
                                      "f32:4 f32:3 i64:2 f32:3 f32:2 i64 i64")),
    "comp_rows": ("coverage", ROW_RANGE, (
        "u16:4 f32:3 f32:3 i64:2 f32:1 bool i64 i64 u16:3 f32:2 bool f32:2 u8:2 "
        "i64:2 f64:2 f64:2 f64:2 i64:2 f64:3 f64:2 i64 i64",
        "f32:4 f32:3 f32:3 i64:2 f32:1 bool i64 i64 f32:3 f32:2 bool f32:2 u8:2 "
        "i64:2 f64:2 f64:2 f64:2 i64:2 f64:3 f64:2 i64 i64",
        # float64 out: comp's per-layer weights for the carried channels (rgbaz.ops.carry)
        "f32:4 f32:3 f32:3 i64:2 f32:1 bool i64 i64 f64:3 f32:2 bool f32:2 u8:2 "
        "i64:2 f64:2 f64:2 f64:2 i64:2 f64:3 f64:2 i64 i64")),
    "comp2_rows": ("coverage", ROW_RANGE, (
        "u64:2 f32:2 u64:2 f32:2 bool i64 bool i64 u64:2 f32:2 f32:2 u8:2 f32:4 u8:2 u8:2 i32:2 i64:1 f64:3 i64 i64",
        "f32:3 f32:2 f32:3 f32:2 bool i64 bool i64 f32:3 f32:2 f32:2 u8:2 f32:4 u8:2 u8:2 i32:2 i64:1 f64:3 i64 i64",
        # float64 out: comp's per-layer weights for the carried channels (rgbaz.ops.carry)
        "f32:3 f32:2 f32:3 f32:2 bool i64 bool i64 f64:3 f32:2 f32:2 u8:2 f32:4 u8:2 u8:2 i32:2 i64:1 f64:3 i64 i64")),
    "comp2_candidates": ("coverage", ROW_RANGE, (
        "u16:3 f32:2 u16:3 f32:2 f32:1 bool i32:2 i64:1 u16:3 bool f32:2 u8:2 i64 i64",
        "f32:3 f32:2 f32:3 f32:2 f32:1 bool i32:2 i64:1 f32:3 bool f32:2 u8:2 i64 i64",
        "f32:3 f32:2 f32:3 f32:2 f32:1 bool i32:2 i64:1 f64:3 bool f32:2 u8:2 i64 i64")),
    "reciprocal_depth_rows": ("coverage", WHOLE, ("u16:3 f32:2 f32:1 f32:2 f64:2",
                                                  "f32:3 f32:2 f32:1 f32:2 f64:2")),
    "depth_extent_rows": ("coverage", WHOLE, ("f32:2 f64:2",)),
    "unpredict_blocks": ("deep", WHOLE, ("u8:1r i64:1 i64:1 u8:1 u8:1",)),
    "table_counts": ("deep", WHOLE, ("i32:1 i64:1 i64:1 i64:1 i64:1 i64:1 i64:1 i64:2 i64:1",)),
    "scatter_samples": ("deep", WHOLE, (
        "u8:1 i64:1 i64:1 i64:1 i64:1 i64:1 i64:1 i64:1 i64 i64:1 i64:1 i64:1 u16:2 u32:2",)),
    "tidy_count": ("deep", ROW_RANGE, ("i64:2 f32:1 f32:1 i64:1 i64 f64:1 i64:1 i32:1 i64:1 i64 i64",)),
    "tidy_fill": ("deep", ROW_RANGE, (
        "i64:2 f32:1 f32:1 f32:2 i64:1 i64 f64:1 i64:1 i32:1 i64:1 f32:1 f32:1 f64:2 u8:1 f64:2 u8:1 i64 i64",)),
    "flatten_rows": ("deep", ROW_RANGE, ("i64:1 f32:1 f32:1 f32:2 i64 f64 i64 f32:2 f32:1 f64:2 i64 i64",)),
    "cull_count": ("deep", WHOLE, ("i64:1 f32:2 f64 i64 i64:1",)),
    "gather_samples": ("deep", WHOLE, ("i64:1 f32:1 f32:1 f32:2 i64:1 i64 f32:1 f32:1 f32:2",)),
    # holdout, frontier holdout and recolor (rgbaz.ops.deepops)
    "holdout_count": ("deepops", ROW_RANGE, ("i64:1r f32:2r i64 i64 i64:1 i64 i64",)),
    "holdout_rows": ("deepops", ROW_RANGE, ("i64:1r f32:1r f32:1r f32:2r i64 i64 i64:1r f32:1 f32:1 f32:2 i64 i64",)),
    "opaque_z_rows": ("deepops", ROW_RANGE, ("i64:1r f32:1r f32:2r i64 f32:1 i64 i64",)),
    "frontier_count": ("deepops", ROW_RANGE, ("i64:1r f32:1r f32:1r f32:1r i64 i64:1 i64 i64",)),
    "frontier_fill": ("deepops", ROW_RANGE, (
        "i64:1r f32:1r f32:1r f32:2r f32:1r i64 i64:1r f32:1 f32:1 f32:2 i64 i64",)),
    "recolor_rows": ("deepops", ROW_RANGE, ("i64:1r f32:2r f32:2r bool i64 i64 f32:2 i64 i64",)),
    # the channels beyond the beauty, two inputs on the output window (rgbaz.ops.carry)
    "over2_colour_rows": ("carry", SLICE_ROWS, ("f32:2r f32:2r f32:2r f32:2",)),
    "over2_data_rows": ("carry", SLICE_ROWS, tuple(f"{t}:2r f32:2r {t}:2r f32:2r {t}:1r {t}:2"
                                                   for t in ("f32", "u32"))),
    "nearest2_rows": ("carry", SLICE_ROWS, ("u8:2r f32:2r u8:2r f32:2r i8:2",)),
    "pick2_rows": ("carry", SLICE_ROWS, tuple(f"i8:2r {t}:2r {t}:2r {t}:1r {t}:2" for t in ("f32", "u32"))),
    "weighted2_rows": ("carry", SLICE_ROWS, ("f64:2r f32:2r f64:2r f32:2r bool f32:2",)),
    # the texture atlas is float64 up to 8 Mi texels, float32 above (rgbaz.ops.cards.Atlas)
    "render_rows": ("card", ROW_RANGE, tuple(
        f"f64:2 i64:2 {atlas}:2 f32:2 i64 i64 i64 i64 i64 i64 f64 f64 f64 i64 f64:3 i64:2 i64:2 f64:4 "
        "f32:3 f32:2 i64:1 i64:1 f32:2 f32:1 i64 i64" for atlas in ("f64", "f32"))),
}

#: calls served by the compiled copies and by numba (tests read these)
counts = {"aot": 0, "jit": 0}


def symbol(name: str, k: int) -> str:
    """The compiled module's name for signature ``k`` of kernel ``name``."""
    return f"{name}__{k}"


def _checker(spec: str):
    """A function telling whether a call's arguments are exactly the types of ``spec``.

    The compiled wrappers trust their declared types (a float32 array passed
    as uint32 would be reinterpreted, a read-only one written), so every
    call is checked.  Arrays must be writeable unless their spec ends in
    ``r`` (an input that may be a read-only buffer).
    """
    want = []
    for tok in spec.split():
        if ":" in tok:
            t, nd = tok.split(":")
            want.append((np.dtype(DTYPES[t]), int(nd.rstrip("r")), nd.endswith("r")))
        else:
            want.append(tok)

    def ok(args) -> bool:
        if len(args) != len(want):
            return False
        for a, w in zip(args, want, strict=True):
            if isinstance(w, tuple):
                if (type(a) is not np.ndarray or a.dtype != w[0] or a.ndim != w[1]
                        or not a.flags.c_contiguous or not a.flags.aligned
                        or not (w[2] or a.flags.writeable)):
                    return False
            elif w == "bool":
                if not isinstance(a, (bool, np.bool_)):
                    return False
            elif w == "i64":
                if isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.integer)):
                    return False
            elif not isinstance(a, (float, int, np.floating, np.integer)):
                return False
        return True
    return ok


# --------------------------------------------------------------------------- targets

@dataclass(frozen=True)
class Target:
    """One compiled copy: the CPU it is compiled for and what a CPU must have to run it.

    ``host`` is the build machine's own CPU (all its features; only a CPU
    with exactly the same flags runs it).  The others are portable levels
    (LLVM's CPU names): any CPU whose ``/proc/cpuinfo`` flags include
    :attr:`requires` runs them.
    """

    name: str
    #: the LLVM CPU name given to pycc
    cpu: str
    #: the /proc/cpuinfo flags a CPU must have to run this copy (unused for host: exact match)
    requires: frozenset = frozenset()

    @property
    def module(self) -> str:
        return f"{MODULE}_{self.name.replace('-', '_')}"

    @property
    def portable(self) -> bool:
        return self.name != "host"

    def stamp(self, where: Path | None = None) -> Path:
        return (where or HERE) / f"{self.module}.json"

    def library_file(self, where: Path | None = None) -> Path | None:
        """The compiled module's file in ``where`` (default: next to the kernels), or None."""
        d = where or HERE
        return next(iter(sorted(d.glob(f"{self.module}.*.so")) + sorted(d.glob(f"{self.module}.*.pyd"))), None)


_V2 = frozenset({"cx16", "lahf_lm", "popcnt", "pni", "sse4_1", "sse4_2", "ssse3"})
_V3 = _V2 | {"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"}

#: every copy a build can make on this kind of machine, best first: run time takes the first usable one
TARGETS: dict[str, Target] = {t.name: t for t in (
    [Target("host", "host"), Target("x86-64-v3", "x86-64-v3", _V3), Target("x86-64-v2", "x86-64-v2", _V2),
     Target("x86-64", "x86-64")] if os.uname().machine in ("x86_64", "AMD64")
    else [Target("host", "host"), Target("generic", "generic")])}

#: what ``make setup`` compiles (``RGBAZ_AOT_TARGETS`` or ``--targets`` choose others), in parallel processes:
#: the build machine's own CPU, and x86-64-v3 (AVX2, FMA, F16C: Intel 2013+, AMD 2015+) for the other nodes.
#: Measured on an AVX-512 machine (docs/install.md): x86-64-v3 gave the JIT's bytes and ran most kernels
#: within noise of the host copy, but the two-layer half-float over/zmin 1.6-2x slower; x86-64-v2 ran the
#: half-float kernels 2-11x slower (no F16C: every half converted in software), so it is not built.
DEFAULT_TARGETS = ("host", "x86-64-v3") if "x86-64-v3" in TARGETS else ("host",)

#: environment variable naming the one copy to use (tests, benchmarks); unset: the best usable one
TARGET_ENV = "RGBAZ_AOT_TARGET"


# --------------------------------------------------------------------------- fingerprint

def _cpu_flags() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def _compiler_versions() -> str:
    """numba's and llvmlite's version files, read without importing either (importing numba is
    what this module avoids; importlib.metadata costs about 45 ms)."""
    import importlib.util

    parts = []
    for name in ("numba", "llvmlite"):
        try:
            spec = importlib.util.find_spec(name)
            parts.append(Path(spec.origin).with_name("_version.py").read_text())
        except (AttributeError, OSError, ValueError, ImportError, TypeError):
            parts.append(f"{name}: not found")
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


#: the modules compiled into the copies besides those of :data:`EXPORTS`: what they import and the build
COMPILED_WITH = ("codes", "half", "jit", "aot_build")


def compiled_sources() -> list[Path]:
    """The source files whose text the compiled copies depend on (editing another one, such as this
    module or the JIT-only kernels, does not make them stale)."""
    return [HERE / f"{m}.py" for m in sorted({m for m, _, _ in EXPORTS.values()} | set(COMPILED_WITH))]


def fingerprint() -> dict:
    """What every compiled copy depends on: the kernel sources and the table of exports, Python, numpy and
    the compiler (numba and llvmlite).  The CPU is checked per copy (:func:`cpu_fingerprint`,
    :attr:`Target.requires`)."""
    h = hashlib.sha256(json.dumps(EXPORTS, sort_keys=True).encode())
    for p in compiled_sources():
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return {"sources": h.hexdigest(), "python": sys.version.split()[0], "numpy": np.__version__,
            "compiler": _compiler_versions()}


def cpu_fingerprint() -> str:
    """This CPU for the host copy: its flags and numba's CPU overrides (which change code generation)."""
    cpu = "|".join([_cpu_flags(), os.environ.get("NUMBA_CPU_NAME", ""), os.environ.get("NUMBA_CPU_FEATURES", "")])
    return hashlib.sha256(cpu.encode()).hexdigest()


def file_id(path: Path) -> list:
    """What identifies the module file the build wrote (name, size, SHA-256: an installed wheel does not
    keep modification times)."""
    return [path.name, path.stat().st_size, hashlib.sha256(path.read_bytes()).hexdigest()]


def read_stamp(target: Target, where: Path | None = None) -> dict:
    """The build stamp of ``target`` (``{}`` when missing or unreadable)."""
    try:
        stamp = json.loads(target.stamp(where).read_text())
    except (OSError, ValueError):
        return {}
    return stamp if isinstance(stamp, dict) else {}


def _major(version, parts: int) -> str:
    return ".".join(str(version).split(".")[:parts])


def unusable(target: Target, stamp: dict, lib: Path | None, fp: dict | None = None) -> str:
    """Why this CPU and environment cannot run ``target``'s copy ("" when it can).

    The compiled module needs the same kernel sources, Python (major.minor:
    the extension ABI), numpy (major: its C ABI) and a CPU that has what it
    was compiled for.  Another numba release does not stop it (the module does
    not load numba); ``make aot`` rebuilds on one so the copies keep matching the JIT.
    """
    if not stamp or lib is None:
        return "not built"
    if stamp.get("failed"):
        return f"the build failed: {stamp['failed']}"
    built, now = stamp.get("fingerprint"), fp if fp is not None else fingerprint()
    if not isinstance(built, dict) or not isinstance(now, dict) or built.get("sources") != now.get("sources"):
        return "built from other kernel sources (rebuild: make aot)"
    if _major(built.get("python"), 2) != _major(now.get("python"), 2):
        return f"built for Python {built.get('python')}"
    if _major(built.get("numpy"), 1) != _major(now.get("numpy"), 1):
        return f"built for numpy {built.get('numpy')}"
    if target.portable:
        missing = sorted(set(stamp.get("requires", ["?"])) - set(_cpu_flags().split()))
        if missing:
            return f"this CPU lacks {', '.join(missing)}"
    elif stamp.get("cpu") != cpu_fingerprint():
        return "built on another CPU"
    if stamp.get("library") != file_id(lib):
        return f"{lib.name} is not the file the build wrote (rebuild)"
    return ""


# --------------------------------------------------------------------------- choosing a kernel

_lock = threading.Lock()
_module = None      # the compiled module in use, False when none is usable
_target: Target | None = None
_why = ""           # why the copies not in use are not (or why none is)


def _load():
    global _module, _why, _target
    with _lock:
        if _module is not None:
            return _module
        wanted = os.environ.get(TARGET_ENV, "")
        if wanted and wanted not in TARGETS:
            from ..core.errors import UsageError
            raise UsageError(f"{TARGET_ENV}={wanted}: use one of {', '.join(TARGETS)}")
        reasons = []
        fp = fingerprint()
        for t in TARGETS.values():
            if wanted and t.name != wanted:
                continue
            stamp, lib = read_stamp(t), t.library_file()
            if not stamp and lib is None and not wanted:
                continue
            why = unusable(t, stamp, lib, fp)
            if not why:
                try:
                    _module, _target = importlib.import_module(f"rgbaz.kernels.{t.module}"), t
                    break
                except ImportError as e:
                    why = f"cannot be loaded: {e}"
            reasons.append(f"{t.name}: {why}")
        else:
            _module = False
        if not reasons and not _module:
            reasons.append("not built (python -m rgbaz.kernels.aot_build; make aot does it)")
        _why = "; ".join(reasons)
        return _module


def _mode() -> str:
    mode = os.environ.get("RGBAZ_KERNELS", "auto") or "auto"
    if mode not in ("auto", "jit", "aot"):
        from ..core.errors import UsageError
        raise UsageError(f"RGBAZ_KERNELS={mode}: use auto, jit or aot")
    return mode


#: the modules whose kernels :func:`kernels` serves (half.py holds helpers inlined into them)
KERNEL_MODULES = ("flat", "coverage", "carry", "deep", "blur", "shadow", "card")


def jit_only_modules() -> list[str]:
    """The kernel modules none of whose kernels has a compiled copy (numba compiles or loads them)."""
    compiled = {m for m, _, _ in EXPORTS.values()}
    return [m for m in KERNEL_MODULES if m not in compiled]


def status() -> str:
    """One line: which kernels commands run (the compiled copy and for which CPU, or numba, and why)."""
    mode = _mode()
    if mode == "jit":
        return "numba (RGBAZ_KERNELS=jit)"
    if not _load():
        return f"numba (no compiled kernels: {_why})"
    others = f"; not used: {_why}" if _why else ""
    return (f"compiled ahead of time ({_target.name} copy, {len(EXPORTS)} kernels of "
            f"{', '.join(sorted({m for m, _, _ in EXPORTS.values()}))}{others}); numba for the "
            f"{', '.join(jit_only_modules())} kernels")


# --------------------------------------------------------------------------- when numba has to compile

#: seconds numba took to compile each kernel module with an empty cache on the development machine
#: (2 cores, see docs/install.md); the one-line notice quotes them
COMPILE_SECONDS = {"flat": 6, "coverage": 14, "deep": 6, "blur": 5, "shadow": 6}


def _note(msg: str) -> None:
    print(f"rgbaz: {msg}", file=sys.stderr, flush=True)


#: where the one-line "numba is compiling" notice goes (``None``: nowhere; the command line's -q sets that)
notify = _note
_compiling_said = False


def _cache_state(dispatcher):
    """(True when numba's cache holds this kernel for this CPU, the cache's folder); (True, "") when
    it cannot be told (then nothing is said)."""
    try:
        cache = dispatcher._cache
        index = cache._cache_file._load_index()
        magic = dispatcher.targetctx.codegen().magic_tuple()
        return any(key[1] == magic for key in index), cache._cache_path
    except Exception:  # noqa: BLE001 - numba's private cache API: when it changes, say nothing
        return True, ""


def _say_compiling(kernel: _Kernel, dispatcher) -> None:
    """Once per process, when numba will compile (not load) a kernel: say so, how long, and why."""
    global _compiling_said
    if _compiling_said or notify is None or dispatcher.overloads:
        return
    cached, where = _cache_state(dispatcher)
    if cached:
        return
    _compiling_said = True
    if _mode() == "jit":
        why = "RGBAZ_KERNELS=jit"
    elif not kernel.compiled:
        why = "no compiled copy of these kernels"
    elif _module:
        why = ("numba was already loaded" if "numba" in sys.modules and _mode() != "aot"
               else "the compiled copy has no signature for these arguments")
    else:
        why = f"no compiled copy: {_why}"
    secs = COMPILE_SECONDS.get(kernel.module, 10)
    notify(f"numba is compiling the {kernel.module} kernels ({why}): about {secs} s, once; later runs load "
           f"them from numba's cache in {where} (NUMBA_CACHE_DIR moves it; docs/install.md)")


def _threads() -> int:
    from ..core.threads import configured_threads
    return configured_threads()


def _split(fn, args, how: str):
    """Run ``fn`` over row bands of ``args`` in threads (the compiled copies release the GIL).

    ``SLICE_ROWS``: the arrays whose first axis is the image height (that of
    the first argument) are sliced, 1-row placeholders and scalars passed
    whole.  ``ROW_RANGE``: the last two arguments ``row0, row1`` are split.
    The threads take bands from a shared counter (about 8 per thread), so
    rows of uneven cost (deep pixels) still balance.
    """
    if how == SLICE_ROWS:  # per-pixel work: a thread only pays for itself from about 32K pixels
        h = args[0].shape[0]
        r0, r1 = 0, h
        n = min(_threads(), h, max(1, h * (args[0].shape[1] if args[0].ndim > 1 else 1) >> 15))
    else:  # rows, chunks of rows or deep rows: enough work per iteration to share out
        r0, r1 = int(args[-2]), int(args[-1])
        h = r1 - r0
        n = min(_threads(), h)
    if n <= 1:
        fn(*args)
        return
    nb = min(h, 8 * n)
    edges = [r0 + h * i // nb for i in range(nb + 1)]
    take = itertools.count()  # next() on it is atomic under the GIL
    errors = []

    def band(a, b):
        if how == SLICE_ROWS:
            fn(*[x[a:b] if isinstance(x, np.ndarray) and x.ndim >= 2 and x.shape[0] == h else x
                 for x in args])
        else:
            fn(*args[:-2], a, b)

    def run():
        try:
            for i in take:
                if i >= nb or errors:
                    return
                band(edges[i], edges[i + 1])
        except BaseException as e:  # re-raised on the calling thread
            errors.append(e)

    workers = [threading.Thread(target=run) for _ in range(n - 1)]
    for t in workers:
        t.start()
    run()
    for t in workers:
        t.join()
    if errors:
        raise errors[0]


class _Kernel:
    """One kernel: its compiled copies (tried in order) and, lazily, numba's dispatcher."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name
        self.compiled = []
        self.said = False   # whether the compile notice was considered for this kernel
        self.split = WHOLE
        if name in EXPORTS and EXPORTS[name][0] == module:
            self.split = EXPORTS[name][1]
            self.compiled = [(symbol(name, k), _checker(s)) for k, s in enumerate(EXPORTS[name][2])]

    def jit(self):
        fn = getattr(importlib.import_module(f"rgbaz.kernels.{self.module}"), self.name)
        if not self.said:
            self.said = True
            _say_compiling(self, fn)
        return fn

    def __call__(self, *args):
        mode = _mode()
        if mode != "jit" and (mode == "aot" or "numba" not in sys.modules):
            mod = _load() if self.compiled else False
            if mod:
                for symbol, ok in self.compiled:
                    if ok(args):
                        counts["aot"] += 1
                        fn = getattr(mod, symbol)
                        return fn(*args) if self.split == WHOLE else _split(fn, args, self.split)
            if mode == "aot" and self.compiled:
                from ..core.errors import WorkError
                raise WorkError(f"kernel {self.name}: no compiled copy for these arguments "
                                f"({status()})")
        counts["jit"] += 1
        return self.jit()(*args)


class _Kernels:
    def __init__(self, module: str):
        self._module = module
        self._cache = {}

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        k = self._cache.get(name)
        if k is None:
            k = self._cache[name] = _Kernel(self._module, name)
        return k


_sets: dict[str, _Kernels] = {}


def kernels(module: str) -> _Kernels:
    """The kernels of ``rgbaz.kernels.<module>``, each the compiled copy or numba's (see above).

    >>> flat = kernels("flat")
    >>> flat.over2_half_rows  # doctest: +ELLIPSIS
    <rgbaz.kernels.aot._Kernel object at ...>
    """
    s = _sets.get(module)
    if s is None:
        s = _sets[module] = _Kernels(module)
    return s
