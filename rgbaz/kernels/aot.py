"""Ahead-of-time compiled copies of the kernels a single command runs, so it need not load numba.

This module is the run time: which copy serves a call (the stamp check, the
per-call type check, the thread bands, :func:`kernels`); it never imports
numba.  The build is :mod:`rgbaz.kernels.aot_build`.

Why: a command that composites one frame spends 5-30 ms in its kernels but
about 0.4 s importing numba and loading its first cached kernel (numba
rebuilds its typing and target contexts before it can run anything from
its cache).  oiiotool starts in 20 ms.  So ``make setup`` compiles the
kernels of :data:`EXPORTS` once more, with numba's ahead-of-time compiler
(``numba.pycc``), into an ordinary extension module next to this file
(``_aot_kernels*.so``) that imports in under a millisecond.  They are the
same Python functions as the jitted ones, compiled with the same fastmath
flags (:mod:`rgbaz.kernels.jit`), numba's error model for ``prange``
bodies and the same CPU features, so they give the same bytes
(``tests/test_aot.py`` checks every kernel against the JIT).

How a kernel is chosen (:func:`kernels`): the compiled copy when it exists,
was built from the current kernel sources on a CPU with the same features,
its argument types match, ``RGBAZ_KERNELS`` is not ``jit``, and numba is
not already loaded (once it is, the rest of numba's start-up is a cached
dispatch per kernel, and its kernels have a thread pool).  Otherwise, and
for every kernel without a compiled copy, numba's dispatcher.  A compiled copy has no thread pool
(``prange`` is ``range`` there), so the caller splits its rows
(:data:`SLICE_ROWS`) or its row range (:data:`ROW_RANGE`) into about
eight bands per thread, which the threads take in turn with the GIL
released; rows are independent, so the bytes do not depend on the split.
Kernels marked :data:`WHOLE` run on one thread.

Build: ``python -m rgbaz.kernels.aot_build`` (``make aot``; ``make setup`` does it).
``RGBAZ_KERNELS=jit`` forces numba; ``=aot`` uses the compiled copies even
when numba is loaded and fails loudly when an exported kernel has no usable
copy for its arguments (tests and benchmarks use both).
"""
from __future__ import annotations

import hashlib
import importlib
import itertools
import json
import os
import sys
import threading
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
MODULE = "_aot_kernels"
STAMP = HERE / f"{MODULE}.json"

#: array dtypes of the argument specs of :data:`EXPORTS`
DTYPES = {"u8": "uint8", "u16": "uint16", "u32": "uint32", "u64": "uint64", "i32": "int32",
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
        "i64:2 f64:2 f64:2 f64:2 i64:2 f64:3 f64:2 i64 i64")),
    "comp2_rows": ("coverage", ROW_RANGE, (
        "u64:2 f32:2 u64:2 f32:2 bool i64 bool i64 u64:2 f32:2 f32:2 u8:2 f32:4 u8:2 u8:2 i32:2 i64:1 f64:3 i64 i64",
        "f32:3 f32:2 f32:3 f32:2 bool i64 bool i64 f32:3 f32:2 f32:2 u8:2 f32:4 u8:2 u8:2 i32:2 i64:1 f64:3 i64 i64")),
    "comp2_candidates": ("coverage", ROW_RANGE, (
        "u16:3 f32:2 u16:3 f32:2 f32:1 bool i32:2 i64:1 u16:3 bool f32:2 u8:2 i64 i64",
        "f32:3 f32:2 f32:3 f32:2 f32:1 bool i32:2 i64:1 f32:3 bool f32:2 u8:2 i64 i64")),
    "reciprocal_depth_rows": ("coverage", WHOLE, ("u16:3 f32:2 f32:1 f32:2 f64:2",
                                                  "f32:3 f32:2 f32:1 f32:2 f64:2")),
    "depth_extent_rows": ("coverage", WHOLE, ("f32:2 f64:2",)),
    "unpredict_blocks": ("deep", WHOLE, ("u8:1r i64:1 i64:1 u8:1 u8:1",)),
    "table_counts": ("deep", WHOLE, ("i32:1 i64:1 i64:1 i64:1 i64:1 i64:1 i64:1 i64:2 i64:1",)),
    "scatter_samples": ("deep", WHOLE, (
        "u8:1 i64:1 i64:1 i64:1 i64:1 i64:1 i64:1 i64:1 i64 i64:1 i64:1 i64:1 u16:2 u32:2",)),
    "tidy_count": ("deep", ROW_RANGE, ("i64:2 f32:1 f32:1 i64:1 i64 f64:1 i64:1 i32:1 i64:1 i64 i64",)),
    "tidy_fill": ("deep", ROW_RANGE, (
        "i64:2 f32:1 f32:1 f32:2 i64:1 i64 f64:1 i64:1 i32:1 i64:1 f32:1 f32:1 f64:2 u8:1 f64:2 i64 i64",)),
    "flatten_rows": ("deep", ROW_RANGE, ("i64:1 f32:1 f32:1 f32:2 i64 f64 i64 f32:2 f32:1 f64:2 i64 i64",)),
    "cull_count": ("deep", WHOLE, ("i64:1 f32:2 f64 i64 i64:1",)),
    "gather_samples": ("deep", WHOLE, ("i64:1 f32:1 f32:1 f32:2 i64:1 i64 f32:1 f32:1 f32:2",)),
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


def fingerprint() -> dict:
    """What the compiled module depends on: the kernel sources, Python, numpy, the compiler (numba
    and llvmlite) and the CPU (its flags, and numba's CPU overrides, which change code generation)."""
    h = hashlib.sha256()
    for p in sorted(HERE.glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    cpu = "|".join([_cpu_flags(), os.environ.get("NUMBA_CPU_NAME", ""),
                    os.environ.get("NUMBA_CPU_FEATURES", "")])
    return {"sources": h.hexdigest(), "python": sys.version.split()[0], "numpy": np.__version__,
            "compiler": _compiler_versions(), "cpu": hashlib.sha256(cpu.encode()).hexdigest()}


def library_file():
    """The compiled module's file, or None."""
    return next(iter(sorted(HERE.glob(f"{MODULE}.*.so")) + sorted(HERE.glob(f"{MODULE}.*.pyd"))), None)


def file_id(path: Path) -> list:
    """What identifies the module file the build wrote (name, size, modification time)."""
    st = path.stat()
    return [path.name, st.st_size, st.st_mtime_ns]


def read_stamp() -> dict:
    """The build stamp (``{}`` when missing or unreadable)."""
    try:
        stamp = json.loads(STAMP.read_text())
    except (OSError, ValueError):
        return {}
    return stamp if isinstance(stamp, dict) else {}


# --------------------------------------------------------------------------- choosing a kernel

_lock = threading.Lock()
_module = None      # the compiled module, False when unusable
_why = ""           # why it is unusable


def _load():
    global _module, _why
    with _lock:
        if _module is not None:
            return _module
        try:
            stamp = read_stamp()
            lib = library_file()
            if not stamp or lib is None:
                raise ImportError("not built (python -m rgbaz.kernels.aot_build; make aot does it)")
            if stamp.get("failed"):
                raise ImportError(f"the build failed: {stamp['failed']}")
            if stamp.get("fingerprint") != fingerprint():
                raise ImportError("built from other kernel sources, Python, numpy, numba or for "
                                  "another CPU (rebuild: make aot)")
            if stamp.get("library") != file_id(lib):
                raise ImportError(f"{lib.name} is not the file the build wrote (rebuild)")
            _module = importlib.import_module(f"rgbaz.kernels.{MODULE}")
        except (OSError, ImportError) as e:
            _module, _why = False, f"no compiled kernels: {e}"
        return _module


def _mode() -> str:
    mode = os.environ.get("RGBAZ_KERNELS", "auto") or "auto"
    if mode not in ("auto", "jit", "aot"):
        from ..errors import UsageError
        raise UsageError(f"RGBAZ_KERNELS={mode}: use auto, jit or aot")
    return mode


def status() -> str:
    """One line: whether the compiled kernels are in use, and why not."""
    mode = _mode()
    if mode == "jit":
        return "numba (RGBAZ_KERNELS=jit)"
    return "compiled ahead of time" if _load() else f"numba ({_why})"


def _threads() -> int:
    from ..threads import configured_threads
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
        self.split = WHOLE
        if name in EXPORTS and EXPORTS[name][0] == module:
            self.split = EXPORTS[name][1]
            self.compiled = [(symbol(name, k), _checker(s)) for k, s in enumerate(EXPORTS[name][2])]

    def jit(self):
        return getattr(importlib.import_module(f"rgbaz.kernels.{self.module}"), self.name)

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
                from ..errors import WorkError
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
