"""rgbaz: a compositor for EXR layer stacks, as a command line (``rgbaz``) and a Python library.

The public API (docs/api.md; stable within a major version) is what this
package exports: the operations ``read``, ``write``, ``over``, ``zmin``,
``comp``, ``merge``, ``flatten``, ``holdout``, ``deepen``, ``recolor``,
``blur``, ``vector_blur``, ``shadow``, ``card``, ``cards``, ``diff``, ``info``
and ``run_shot`` (:mod:`rgbaz.api`),
the model types ``Layer``, ``DeepLayer`` and ``Window``
(:mod:`rgbaz.core.model`) and the error types (:mod:`rgbaz.core.errors`).

Every name is imported when first touched (module ``__getattr__``, the
pattern of scikit-image's ``lazy_loader``), so ``import rgbaz`` costs no
numpy, OpenEXR or numba, and ``rgbaz --help`` none either; an operation
imports its kernels when called.  The library never imports click; the
command line lives in ``rgbaz.cli``.

>>> import rgbaz
>>> w = rgbaz.Window(0, 0, 1, 0)
>>> (w.width, w.height)
(2, 1)
>>> issubclass(rgbaz.InputError, rgbaz.RgbazError)
True
"""
from __future__ import annotations

#: what ``typing.TYPE_CHECKING`` is, without importing typing (a few ms of every start-up); type checkers
#: treat a name TYPE_CHECKING as true
TYPE_CHECKING = False

__version__ = "0.1.0"

#: public name -> the module it lives in (imported on first use)
_EXPORTS = {
    **dict.fromkeys(("read", "write", "over", "zmin", "comp", "merge", "flatten", "blur", "vector_blur", "shadow",
                     "card", "cards", "diff", "info", "run_shot", "ShotResult", "LayerLike", "holdout", "deepen",
                     "recolor"), "rgbaz.api"),
    **dict.fromkeys(("Layer", "DeepLayer", "Window"), "rgbaz.core.model"),
    **dict.fromkeys(("RgbazError", "InputError", "UsageError", "WorkError", "RgbazWarning"), "rgbaz.core.errors"),
}

# a literal list, as type checkers and linters read it (tests/test_api.py checks it against _EXPORTS)
__all__ = [
    "__version__",
    "read", "write", "over", "zmin", "comp", "merge", "flatten", "blur", "vector_blur", "shadow", "card", "cards",
    "diff", "info", "run_shot", "ShotResult", "LayerLike", "holdout", "deepen", "recolor",
    "Layer", "DeepLayer", "Window",
    "RgbazError", "InputError", "UsageError", "WorkError", "RgbazWarning",
]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next look-up is an ordinary attribute
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:  # what type checkers and editors see; at run time the names come from __getattr__
    from .api import (LayerLike, ShotResult, blur, card, cards, comp, deepen, diff, flatten, holdout, info, merge,
                      over, read, recolor, run_shot, shadow, vector_blur, write, zmin)
    from .core.errors import InputError, RgbazError, RgbazWarning, UsageError, WorkError
    from .core.model import DeepLayer, Layer, Window
