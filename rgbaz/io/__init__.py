"""EXR input and output: what the operations and the command line read and write with.

* :func:`read` reads any layer ``FILE[:NAME]``, flat (a :class:`~rgbaz.core.model.Layer`)
  or deep (a :class:`~rgbaz.core.model.DeepLayer`); :func:`read_layer` only flat,
  :func:`read_deep` only deep.
* :func:`write_layer`, :func:`write_parts` (several flat and deep parts in
  one file) and :func:`write_deep` write atomically (:mod:`rgbaz.io.atomic`),
  carrying the header attributes (:mod:`rgbaz.io.metadata`); the file layout
  is put together by :mod:`~rgbaz.io.exrwrite`.  A non-EXR name is written
  by OpenImageIO in that format (:mod:`rgbaz.io.image`).

Inside the package, modules depend one way: :mod:`~rgbaz.io.exr` (flat,
through OpenImageIO and the OpenEXR bindings) uses :mod:`~rgbaz.io.deep`
(deep, from the file's chunks), and both use :mod:`~rgbaz.io.paths`,
:mod:`~rgbaz.io.atomic`, :mod:`~rgbaz.io.channels` and the header parser
:mod:`~rgbaz.io.exrheader`.
"""
from ..core.formats import COMPRESSIONS, DEEP_READ_COMPRESSIONS, DEEP_WRITE_COMPRESSIONS
from .atomic import AtomicTarget, atomic_write
from .channels import ChannelPlan, plan_channels
from .exr import (PartChoice, as_layer, choose_part, layer_channels, open_input, read, read_attributes,
                  read_channels, read_layer, spec_channel_types, spec_windows, write_layer, write_parts,
                  write_preview)
from .image import check_output, is_exr_path, is_preview_path, write_image
from .paths import as_spec, local_path, split_spec, view_spec
from .validate import check_file

__all__ = [
    "AtomicTarget", "COMPRESSIONS", "ChannelPlan", "DEEP_READ_COMPRESSIONS", "DEEP_WRITE_COMPRESSIONS", "as_layer",
    "as_spec",
    "PartChoice", "atomic_write", "check_file", "check_output", "choose_part", "is_exr_path",
    "is_preview_path", "layer_channels", "local_path", "open_input", "plan_channels", "read",
    "read_attributes", "read_channels", "read_deep", "read_deep_counts", "read_layer", "spec_channel_types",
    "spec_windows", "split_spec", "view_spec", "write_deep", "write_image", "write_layer", "write_parts",
    "write_preview",
]

#: the deep reader and writer, imported when first used: a command on flat files never needs them
#: (part of every command's start-up otherwise)
_DEEP = ("read_deep", "read_deep_counts", "write_deep")


def __getattr__(name: str):
    if name in _DEEP:
        from . import deep

        return getattr(deep, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

