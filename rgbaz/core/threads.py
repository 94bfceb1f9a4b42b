"""Thread pools: the I/O libraries' and the ahead-of-time kernels' bands.

OpenEXR's Python bindings start with a global thread count of 0 (decoding
and encoding on the calling thread only); OpenImageIO defaults to one
thread per core.  rgbaz sets both once, from ``--threads`` or the core
count, before the first file is touched.

:func:`configure_threads` may be called from any thread (a shot's reader
and writer threads call it before their reads and writes): it runs under a
lock, and it touches OpenImageIO only once its import has finished, never a
module another thread is still importing.
"""
from __future__ import annotations

import os
import sys
import threading

_lock = threading.RLock()
_configured: int | None = None
_oiio_configured: int | None = None


def default_threads() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def configure_threads(n: int | None = None) -> int:
    """Set the OpenEXR and OpenImageIO thread pools to ``n`` threads (0/None: as configured, else all cores).

    OpenImageIO's pool is set only once something has imported it (its
    import costs 50-70 ms, and a command on EXR files alone never needs it);
    the code that imports it calls this again afterwards.
    """
    global _configured, _oiio_configured
    with _lock:
        n = int(n) if n else (_configured or default_threads())
        if _configured != n:
            import OpenEXR

            OpenEXR.set_global_thread_count(n)
            _configured = n
        if "OpenImageIO" in sys.modules and _oiio_configured != n:
            # present in sys.modules is not imported: another thread may be running its import (then the
            # module is partially initialised, without ``attribute``).  The import statement waits for it.
            import OpenImageIO as oiio

            oiio.attribute("threads", n)
            oiio.attribute("exr_threads", n)
            _oiio_configured = n
        return n


def configured_threads() -> int:
    return _configured or default_threads()
