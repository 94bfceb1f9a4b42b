"""How big an input or a result may be before rgbaz refuses it, checked before anything is allocated.

A header costs a few bytes to write and can declare any window: a
376-byte file can claim a data window at (20000, 20000), a 3 MB file can
decode to 16000 x 16000 pixels, and two small layers 2e9 pixels apart
have a union window no machine can hold.  So every reader checks a part's
data window (and a deep part's sample count) against :func:`max_pixels`
before it decodes, and every operation checks the window it is about to
allocate (the union of its inputs' data windows, after ``--offset``)
before it allocates it.  Above the limit the run stops with an
:class:`~rgbaz.core.errors.InputError` (exit 2) that names the file, the
window, its size and the memory it would take.

The limit is :data:`DEFAULT_MAX_PIXELS` (2^27 = 134,217,728 pixels, e.g.
16384 x 8192: four 8K UHD frames), which at the 20-40 bytes a pixel
that a composite holds (colour and depth of the inputs and of the result)
is 3-5 GB, what a render node can be expected to have free.  A larger
limit comes from ``--max-pixels N`` (every command) or the environment
variable ``RGBAZ_MAX_PIXELS``; 0 means no limit.  Deep parts count
samples against the same number.

Windows far apart are not special-cased: the output of ``over`` covers the
union of its inputs' data windows (that is what it writes), so a one-pixel
layer at (20000, 20000) over a 64 x 64 layer asks for a 20001 x 20001
result and is refused quickly, naming the layer that makes the union large.

Also here: :data:`MAX_THREADS`, the bound of ``--threads``.

>>> from rgbaz.core.model import Window
>>> check_window(Window(0, 0, 63, 63), "small.exr")
>>> try:
...     check_window(Window(0, 0, 99999, 99999), "huge.exr", bytes_per_pixel=12, limit=1 << 27)
... except InputError as e:
...     print(e.path, "|", e.message.replace(", above", "|"))  # doctest: +NORMALIZE_WHITESPACE
huge.exr | data window (0,0)-(99999,99999) is 100000 x 100000 = 1e+10 pixels (about 120 GB)|
  the limit of 134217728 pixels (raise it with --max-pixels N or RGBAZ_MAX_PIXELS)
"""
from __future__ import annotations

import os
from typing import TYPE_CHECKING

from .errors import InputError, UsageError

if TYPE_CHECKING:  # the CLI's options import this module: no numpy at start-up
    from .model import Window

DEFAULT_MAX_PIXELS = 1 << 27
ENV = "RGBAZ_MAX_PIXELS"
#: ``--threads`` above this is refused: more threads than any machine has cores only costs memory
MAX_THREADS = 1024

_override: int | None = None


def set_max_pixels(n: int | None) -> None:
    """Set the limit for this process (``--max-pixels``); None goes back to the environment/default."""
    global _override
    if n is not None and n < 0:
        raise UsageError(f"--max-pixels must be >= 0 (0 = no limit), not {n}")
    _override = n


def max_pixels() -> int:
    """The limit in effect: ``--max-pixels``, else ``RGBAZ_MAX_PIXELS``, else the default (0 = none)."""
    if _override is not None:
        return _override
    text = os.environ.get(ENV, "").strip()
    if not text:
        return DEFAULT_MAX_PIXELS
    try:
        n = int(float(text)) if "e" in text.lower() else int(text)
    except ValueError:
        raise UsageError(f"{ENV}={text!r} is not a whole number of pixels") from None
    if n < 0:
        raise UsageError(f"{ENV} must be >= 0 (0 = no limit), not {n}")
    return n


def _bytes(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} bytes"


def _window(w: Window) -> str:
    return f"({w.x0},{w.y0})-({w.x1},{w.y1})"


def _count(n: int) -> str:
    return str(n) if n < 10**9 else f"{n:.3g}"


def check_window(window: Window, path: str | None, *, what: str = "data window", bytes_per_pixel: int = 0,
                 limit: int | None = None, hint: str = "") -> None:
    """Refuse ``window`` (InputError naming ``path``) when it has more pixels than the limit."""
    limit = max_pixels() if limit is None else limit
    n = window.width * window.height
    if not limit or n <= limit:
        return
    size = f" (about {_bytes(n * bytes_per_pixel)})" if bytes_per_pixel else ""
    raise InputError(f"{what} {_window(window)} is {window.width} x {window.height} = {_count(n)} pixels"
                     f"{size}, above the limit of {limit} pixels{hint} (raise it with --max-pixels N "
                     f"or {ENV})", path)


def check_samples(total: int, window: Window, path: str | None, *, bytes_per_sample: int = 0,
                  what: str = "deep part") -> None:
    """Refuse a deep part (or the deep result ``what``) with more samples than the limit."""
    limit = max_pixels()
    if not limit or total <= limit:
        return
    size = f" (about {_bytes(total * bytes_per_sample)})" if bytes_per_sample else ""
    raise InputError(f"{what} {_window(window)} holds {_count(total)} samples{size}, above the limit of "
                     f"{limit} (raise it with --max-pixels N or {ENV})", path)


def check_union(windows, names, *, bytes_per_pixel: int = 0, what: str = "the union of the inputs' data windows"):
    """Refuse the union of ``windows`` when it is above the limit, naming the input that makes it
    large: the one whose removal shrinks the union most (``names[i]`` belongs to ``windows[i]``)."""
    from .model import union_window

    windows = list(windows)
    union = union_window(windows)
    limit = max_pixels()
    if not limit or union.width * union.height <= limit:
        return union
    named = [(w, n) for w, n in zip(windows, names, strict=True) if n and not w.is_empty]
    path, hint = None, ""
    if len(named) == 2:
        (wa, a), (wb, b) = named
        path, hint = a, f"; {a}'s window {_window(wa)} and {b}'s {_window(wb)} are far apart"
    elif len(named) > 2:
        # the input whose removal shrinks the union most (the smaller window when that ties)
        def without(i):
            rest = union_window(w for j, (w, _) in enumerate(named) if j != i)
            return rest.width * rest.height, named[i][0].width * named[i][0].height

        k = min(range(len(named)), key=without)
        if without(k)[0] <= limit:
            path, hint = named[k][1], f"; {named[k][1]}'s window {_window(named[k][0])} is far from the others'"
    elif len(named) == 1:
        path = named[0][1]
    check_window(union, path, what=what, bytes_per_pixel=bytes_per_pixel, limit=limit, hint=hint)
    return union
