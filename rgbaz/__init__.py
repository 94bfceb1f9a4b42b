"""rgbaz: a compositor for EXR layer stacks.

The library never imports click; the command line lives in ``rgbaz.cli``.
Heavy modules (numba kernels) are imported only by the operations that
need them.
"""
__version__ = "0.1.0"
