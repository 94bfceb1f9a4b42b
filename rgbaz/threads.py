"""Thread pools: the I/O libraries' and the ahead-of-time kernels' bands.

OpenEXR's Python bindings start with a global thread count of 0 (decoding
and encoding on the calling thread only); OpenImageIO defaults to one
thread per core.  rgbaz sets both once, from ``--threads`` or the core
count, before the first file is touched.
"""
from __future__ import annotations

import os

_configured: int | None = None


def default_threads() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def configure_threads(n: int | None = None) -> int:
    """Set the OpenEXR and OpenImageIO thread pools to ``n`` threads (0/None = all cores)."""
    global _configured
    n = int(n) if n else default_threads()
    if _configured == n:
        return n
    import OpenEXR
    import OpenImageIO as oiio

    OpenEXR.set_global_thread_count(n)
    oiio.attribute("threads", n)
    oiio.attribute("exr_threads", n)
    _configured = n
    return n


def configured_threads() -> int:
    return _configured or default_threads()
