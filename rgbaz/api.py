"""The public Python API: every operation of the command line as a function (docs/api.md).

``import rgbaz`` makes these names available lazily (:mod:`rgbaz` imports
this module only when one is first touched, and each function imports the
operation it runs only when called), so a script pays for what it uses.

Each operation takes layers (:class:`~rgbaz.core.model.Layer`,
:class:`~rgbaz.core.model.DeepLayer`) or file names (``str`` or
:class:`os.PathLike`, ``FILE[:NAME]`` as on the command line; read by
:func:`rgbaz.io.as_layer`), and returns layers; :func:`write` writes one
with the command line's metadata rules.  The functions are the library
calls the command line's stages make (:mod:`rgbaz.shot.commands`), with the
same reading options, so a script gets the command line's pixels and bytes.

Messages: what an operation would print as ``rgbaz: warning:`` or with
``-v`` is a record of the :mod:`logging` logger ``rgbaz`` (WARNING, INFO,
DEBUG; :mod:`rgbaz.core.messages`).  Errors are the command line's:
:class:`~rgbaz.core.errors.UsageError` (bad arguments),
:class:`~rgbaz.core.errors.InputError` (an input that cannot be used),
:class:`~rgbaz.core.errors.WorkError`, all :class:`~rgbaz.core.errors.RgbazError`.

>>> import numpy as np, rgbaz
>>> fg = rgbaz.Layer.from_arrays(np.array([[[0.5, 0, 0, 0.5]]], np.float32))
>>> bg = rgbaz.Layer.from_arrays(np.array([[[0, 0, 1.0, 1.0]]], np.float32))
>>> rgbaz.over([fg, bg]).rgba[0, 0].tolist()
[0.5, 0.0, 0.5, 1.0]
"""
from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

from .core.errors import UsageError

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (rgbaz/__init__.py)
if TYPE_CHECKING:
    import logging
    from typing import Any, TypeAlias

    import numpy as np

    from .core.model import DeepLayer, Layer
    from .ops.composite import Coverage
    from .ops.shadow import ShadowOptions
    from .shot.task import Outcome

#: what an operation takes where a layer goes: a layer, or the name of a file to read it from
LayerLike: TypeAlias = "Layer | DeepLayer | str | os.PathLike"
#: a file name
PathLike: TypeAlias = "str | os.PathLike"

__all__ = ["read", "write", "over", "zmin", "comp", "merge", "flatten", "blur", "vector_blur", "shadow", "card",
           "cards", "diff", "info", "run_shot", "ShotResult", "LayerLike"]


def _logger() -> logging.Logger:
    """The logger ``rgbaz`` (logging is imported when an operation first speaks, not when rgbaz is)."""
    from .core.messages import logger

    return logger()


def _warn(message: str) -> None:
    """The operations' ``warn`` callback: a WARNING record."""
    _logger().warning(message)


def _log(message: str, level: int = 1) -> None:
    """The operations' ``log`` callback: a ``-v`` (INFO) or ``-vv`` (DEBUG) record."""
    from .core.messages import log

    log(message, level)


def _read_options(zero_is_inf: bool, unpremultiplied: bool, channels: str | None = None) -> dict:
    """The command line's ``--zero-is-inf``/``--unpremultiplied`` (rgbaz.cli.options.Run.read_options), and
    for the compositing operations ``--channels`` (``all``, ``none`` or globs: docs/channels.md)."""
    opts = dict(zero_is_inf=zero_is_inf, unpremultiplied=unpremultiplied)
    if channels is not None:
        from .core.channels import ChannelRules
        opts["channels"] = ChannelRules.parse(channels)
    return opts


def _layers(inputs, what: str, **kw) -> list:
    from .io import as_layer

    if isinstance(inputs, (str, os.PathLike)) or not isinstance(inputs, Sequence):
        raise UsageError(f"{what} takes a list of layers or file names, got {type(inputs).__name__}")
    if not inputs:
        raise UsageError(f"{what} needs at least one input")
    return [as_layer(x, what=f"{what} input {k}", **kw) for k, x in enumerate(inputs)]


def _attach(layers: list, mattes: Mapping | None, offsets: Mapping | None, what: str) -> list:
    """``--matte K=FILE[:CHANNEL]`` and ``--offset K=X,Y`` as ``{K: matte}`` and ``{K: (X, Y)}``: the matte
    in the input's own pixels, then the move (as :func:`rgbaz.ops.composite.load_inputs`)."""
    if not mattes and not offsets:
        return layers
    from .core.model import DeepLayer
    from .io import as_spec
    from .ops.align import offset_layer
    from .ops.composite import apply_matte, read_matte

    out = list(layers)
    for k in sorted(set(mattes or ()) | set(offsets or ())):
        if not isinstance(k, int) or not 0 <= k < len(out):
            raise UsageError(f"{what}: no input {k!r} to attach a matte or offset to ({len(out)} inputs)")
        if isinstance(out[k], DeepLayer):
            raise UsageError(f"mattes and offsets apply to flat inputs; input {k} is deep")
        if mattes and k in mattes:
            out[k] = apply_matte(out[k], *read_matte(as_spec(mattes[k], "matte")))
        if offsets and k in offsets:
            try:
                dx, dy = (int(v) for v in offsets[k])
            except (TypeError, ValueError):
                raise UsageError(f"offset of input {k} must be (X, Y) integers, got {offsets[k]!r}") from None
            out[k] = offset_layer(out[k], dx, dy)
    return out


# --------------------------------------------------------------------------- reading and writing

def read(path: PathLike, *, zero_is_inf: bool = False, unpremultiplied: bool = False, require_z: bool = False,
         extra: tuple[str, ...] = ()) -> Layer | DeepLayer:
    """Read layer ``FILE[:NAME]`` (a part, a view or a channel prefix): a :class:`Layer`, or a
    :class:`DeepLayer` for a deep part (:func:`rgbaz.io.read`).

    The layer carries the file's header attributes (:attr:`Layer.attributes`),
    which :func:`write` puts on what is made of it.  ``extra`` names other
    channels to read into :attr:`Layer.extra` (flat parts).
    """
    from .io import as_spec
    from .io import read as read_any

    kw = _read_options(zero_is_inf, unpremultiplied)
    if require_z:
        kw["require_z"] = True
    if extra:
        kw["extra"] = tuple(extra)
    return read_any(as_spec(path, "read"), **kw)


def _attributes_of(source) -> dict | None:
    """``metadata_from``: a file's header attributes, a layer's, or a dict of them."""
    from .core.model import DeepLayer, Layer

    if source is None or isinstance(source, dict):
        return source
    if isinstance(source, (Layer, DeepLayer)):
        return source.attributes
    from .io import as_spec, read_attributes

    return read_attributes(as_spec(source, "metadata_from"))


def write(layer: Layer | DeepLayer, path: PathLike, *, compression: str | None = None,
          colour_type: str | None = None, no_clobber: bool = False,
          metadata_from: LayerLike | dict | None = None, command_line: str | None = None,
          tile: tuple[int, int] | None = None) -> None:
    """Write ``layer`` atomically (a checked temporary file renamed into place) as the command line does.

    Metadata follows the command line's rules (docs/metadata.md): the header
    carries the attributes the layer brought from its first input, less those
    that describe another file, plus ``Software``; ``metadata_from`` (a file
    name, a layer or a dict of attributes) replaces them, as
    ``--metadata-from``; ``command_line`` is recorded as ``rgbaz:commandLine``
    when given (a script writes none).  ``compression`` defaults to the
    command line's: ``zip`` flat, ``zips`` deep (``zip`` asked of a deep layer
    is ``zips``).  ``colour_type`` ``half``/``float`` is ``--half``/``--float``.
    A non-EXR name (``.tif``, ``.png``...) is written by OpenImageIO.
    """
    from .core.model import DeepLayer, Layer
    from .io import as_spec

    out = as_spec(path, "output")
    meta = dict(attributes_from=_attributes_of(metadata_from), command_line=command_line)
    if isinstance(layer, DeepLayer):
        from .io import write_deep

        comp = compression or "zips"
        write_deep(layer, out, "zips" if comp == "zip" else comp, colour_type=colour_type, no_clobber=no_clobber,
                   tile=tile, **meta)
    elif isinstance(layer, Layer):
        from .io import write_layer

        write_layer(layer, out, compression=compression or "zip", colour_type=colour_type, no_clobber=no_clobber,
                    tile=tile, **meta)
    else:
        raise UsageError(f"write takes a Layer or a DeepLayer, got {type(layer).__name__}")


# --------------------------------------------------------------------------- compositing

def over(layers: Sequence[LayerLike], *, mattes: Mapping[int, PathLike] | None = None,
         offsets: Mapping[int, tuple[int, int]] | None = None, zero_is_inf: bool = False,
         unpremultiplied: bool = False, channels: str = "all") -> Layer:
    """``layers[0] over layers[1] over ...`` (``rgbaz over``; :func:`rgbaz.ops.composite.over`).

    ``mattes`` (``{index: "FILE[:CHANNEL]"}``) and ``offsets`` (``{index: (x, y)}``)
    are ``--matte`` and ``--offset``.  ``channels`` (``--channels``; every compositing call has it):
    which channels of files beyond R G B A Z are carried, ``all``, ``none`` or globs (docs/channels.md).
    """
    from .ops.composite import over as run

    ls = _attach(_layers(layers, "over", deep=False, **_read_options(zero_is_inf, unpremultiplied, channels)),
                 mattes, offsets, "over")
    return run(ls, warn=_warn)


def zmin(layers: Sequence[LayerLike], *, mattes: Mapping[int, PathLike] | None = None,
         offsets: Mapping[int, tuple[int, int]] | None = None, zero_is_inf: bool = False,
         unpremultiplied: bool = False, channels: str = "all") -> Layer:
    """Per pixel the nearest input (``rgbaz zmin``; :func:`rgbaz.ops.composite.zmin`); every input needs Z."""
    from .ops.composite import zmin as run

    ls = _attach(_layers(layers, "zmin", deep=False, require_z=True,
                         **_read_options(zero_is_inf, unpremultiplied, channels)), mattes, offsets, "zmin")
    return run(ls, warn=_warn)


def comp(layers: Sequence[LayerLike], *, method: str = "auto", z_filter: str = "closest",
         with_coverage: bool = False, mattes: Mapping[int, PathLike] | None = None,
         offsets: Mapping[int, tuple[int, int]] | None = None, zero_is_inf: bool = False,
         unpremultiplied: bool = False, channels: str = "all") -> Layer | tuple[Layer, Coverage]:
    """Duff's depth composite (``rgbaz comp``; :func:`rgbaz.ops.composite.comp`).

    Any deep input: the inputs are deep-merged and flattened instead
    (:func:`rgbaz.ops.deep.merge_flatten`), as the command line does.
    ``with_coverage`` returns ``(layer, coverage)`` (``--debug-coverage``; flat inputs only).
    """
    from .core.model import DeepLayer
    from .ops.composite import comp as run

    ls = _attach(_layers(layers, "comp", require_z=True, **_read_options(zero_is_inf, unpremultiplied, channels)),
                 mattes, offsets, "comp")
    if any(isinstance(layer, DeepLayer) for layer in ls):
        if with_coverage:
            raise UsageError("with_coverage needs flat inputs (deep inputs are merged, not covered)")
        from .ops.deep import merge_flatten

        _log("comp: deep input(s): deep merge and flatten")
        return merge_flatten(ls)
    return run(ls, method=method, z_filter=z_filter, with_coverage=with_coverage, log=_log, warn=_warn)


# --------------------------------------------------------------------------- deep

def merge(layers: Sequence[LayerLike], *, cull: float | None = None, zero_is_inf: bool = False,
          unpremultiplied: bool = False, channels: str = "all") -> DeepLayer:
    """Deep merge of deep and flat layers (``rgbaz merge``; :func:`rgbaz.ops.deep.merge`): every pixel's
    samples together, tidied; a flat input (which needs Z) joins as one sample per pixel."""
    from .core.errors import InputError
    from .core.model import Layer
    from .ops.deep import merge_logged

    ls = _layers(layers, "merge", **_read_options(zero_is_inf, unpremultiplied, channels))
    for k, layer in enumerate(ls):
        if isinstance(layer, Layer) and layer.z is None:  # the command line's message (ops.deep.read_inputs)
            raise InputError("has no Z channel, which a deep merge needs", layer.name or f"merge input {k}")
    return merge_logged(ls, cull=cull, log=_log)


def flatten(layer: LayerLike, *, z_rule: str = "front", cull: float | None = None, zero_is_inf: bool = False,
            unpremultiplied: bool = False, channels: str = "all") -> Layer:
    """Flatten a deep layer front to back (``rgbaz flatten``; :func:`rgbaz.ops.deep.flatten`); ``z_rule`` is
    ``front``, ``alpha-weighted`` or ``opaque``.  A flat layer passes through tidy unchanged."""
    from .core.model import DeepLayer, Layer
    from .ops import deep as ops

    ro = _read_options(zero_is_inf, unpremultiplied, channels)
    if isinstance(layer, (str, os.PathLike)):
        from .io import as_spec

        return ops.flatten_file(as_spec(layer, "flatten input"), z_rule=z_rule, cull=cull, read_options=ro,
                                log=_log)
    from .io import as_layer

    layer = as_layer(layer, what="flatten input")  # a layer as it is; anything else a UsageError
    if isinstance(layer, Layer) and layer.z is None:
        raise UsageError("flatten input has no Z, which a deep layer needs")
    return ops.flatten(layer if isinstance(layer, DeepLayer) else ops.from_flat(layer), z_rule=z_rule, cull=cull)


def holdout(layer: LayerLike, holdouts: Sequence[LayerLike], *, frontier: bool = False, flat: bool = False,
            zero_is_inf: bool = False, unpremultiplied: bool = False):
    """Hold a deep layer out by others (``rgbaz holdout``; :mod:`rgbaz.ops.deepops`): each sample multiplied
    by the holdouts' transmittance in front of it (``frontier``: oiiotool's ``--deepholdout`` rule).
    A ``DeepLayer``, or the flattened ``Layer`` with ``flat``."""
    from .ops.deepops import holdout_layers

    ls = _layers([layer, *holdouts], "holdout", **_read_options(zero_is_inf, unpremultiplied))
    if len(ls) < 2:
        raise UsageError("holdout needs at least one holdout")
    return holdout_layers(ls[0], ls[1:], frontier=frontier, flat=flat, log=_log)


def deepen(layer: LayerLike, *, z: float = 1.0, thickness: float | None = None, zero_is_inf: bool = False,
           unpremultiplied: bool = False) -> DeepLayer:
    """A flat layer as a deep one, one sample per pixel, by oiiotool's ``--deepen`` rule (``rgbaz deepen``)."""
    from .ops import deepops

    if isinstance(layer, (str, os.PathLike)):
        from .io import as_spec

        return deepops.deepen_file(as_spec(layer, "deepen input"), z=z, thickness=thickness,
                                   read_options=_read_options(zero_is_inf, unpremultiplied), log=_log)
    from .io import as_layer

    return deepops.deepen(as_layer(layer, deep=False, what="deepen input"), z=z, thickness=thickness)


def recolor(deep: LayerLike, flat: LayerLike, *, target_alpha: bool = False, zero_is_inf: bool = False,
            unpremultiplied: bool = False) -> DeepLayer:
    """Deep opacity with a flat layer's colour (``rgbaz recolor``, Nuke's DeepRecolor): flattening the result
    gives the flat colour back (and its alpha with ``target_alpha``)."""
    from .io import as_layer
    from .ops.deepops import recolor as op

    ro = _read_options(zero_is_inf, unpremultiplied)
    return op(as_layer(deep, what="recolor DEEP", **ro), as_layer(flat, deep=False, what="recolor FLAT", **ro),
              target_alpha=target_alpha)


# --------------------------------------------------------------------------- motion blur

def _shutter(shape: str, shutter_angle, shutter_offset: str, open, close):
    from .ops.blur import make_shutter

    return make_shutter(shape, angle=shutter_angle, offset=shutter_offset, open=open, close=close)


def _blurred(result) -> Layer:
    """A :class:`~rgbaz.ops.blur.BlurResult`'s layer, what it says logged as the command line prints it."""
    for w in result.warnings:
        _warn(w)
    for n in result.notes:
        _logger().info(n)
    for n in result.details:
        _log(n)
    return result.layer


def blur(subframes: Sequence[PathLike], *, times: str | Sequence[float] | None = None, shape: str = "box",
         shutter_angle: float | None = None, shutter_offset: str = "centre", open: float | None = None,
         close: float | None = None, static: PathLike | None = None, static_op: str = "auto",
         strobe_check: bool = True, zero_is_inf: bool = False, unpremultiplied: bool = False) -> Layer:
    """Sub-frame accumulation (``rgbaz blur``; :func:`rgbaz.ops.blur.blur_subframes`): the files of one
    frame's sub-frames, in time order, weighted by the shutter.

    The sub-frames are file names: they are read one at a time, so a frame of
    many sub-frames never holds them all.  ``times`` is ``--times`` (a list of
    ``len(subframes)`` times, or the text ``"A:B"``).
    """
    import numpy as np

    from .io import as_spec
    from .ops.blur import blur_subframes, parse_times

    if isinstance(subframes, (str, os.PathLike)):
        raise UsageError("blur takes a list of sub-frame file names")
    specs = [as_spec(s, f"blur sub-frame {k}") for k, s in enumerate(subframes)]
    t = None
    if times is not None:
        t = parse_times(times, len(specs)) if isinstance(times, str) else np.asarray(times, np.float64)
        if t.shape != (len(specs),):
            raise UsageError(f"times: {t.size} times for {len(specs)} sub-frames")
    result = blur_subframes(specs, shutter=_shutter(shape, shutter_angle, shutter_offset, open, close), times=t,
                            static=as_spec(static, "static") if static is not None else None, static_op=static_op,
                            read_options=_read_options(zero_is_inf, unpremultiplied), analyse=strobe_check)
    return _blurred(result)


def vector_blur(layer: LayerLike, vectors: str = "motion", *, u: np.ndarray | None = None,
                v: np.ndarray | None = None, samples: int = 16, shape: str = "box",
                shutter_angle: float | None = None, shutter_offset: str = "centre", open: float | None = None,
                close: float | None = None, vector_scale: float = 1.0, y_up: bool = False,
                direction: str = "forward", static: LayerLike | None = None, static_op: str = "auto",
                fill_holes: bool = True, zero_is_inf: bool = False, unpremultiplied: bool = False) -> Layer:
    """Motion blur along per-pixel vectors (``rgbaz blur --vectors``).

    From a file: the channels ``VECTORS.u``/``VECTORS.v`` of it, scaled by
    ``vector_scale``, ``y_up`` and ``direction`` as on the command line
    (:func:`rgbaz.ops.blur.blur_vectors`).  From a layer: ``u`` and ``v``
    ``(H, W)`` arrays in pixels per frame, v down the rows
    (:func:`rgbaz.ops.blur.vector_blur`).
    """
    from .core.model import Layer
    from .io import as_layer, as_spec
    from .ops import blur as ops

    shutter = _shutter(shape, shutter_angle, shutter_offset, open, close)
    ro = _read_options(zero_is_inf, unpremultiplied)
    if isinstance(layer, (str, os.PathLike)):
        if u is not None or v is not None:
            raise UsageError("u and v are for a layer; a file's vectors are its VECTORS.u/.v channels")
        if static is not None and not isinstance(static, (str, os.PathLike)):
            raise UsageError("static: a file name, when the layer is one")
        return _blurred(ops.blur_vectors(as_spec(layer), vectors, shutter=shutter, samples=samples,
                                         vector_scale=vector_scale, y_up=y_up, direction=direction,
                                         static=as_spec(static, "static") if static is not None else None,
                                         static_op=static_op, read_options=ro, fill_holes=fill_holes))
    flat = as_layer(layer, deep=False, what="vector_blur input")
    if u is None or v is None:
        raise UsageError("vector_blur of a layer needs its motion as u and v arrays (pixels per frame)")
    import numpy as np

    u, v = (np.ascontiguousarray(a, np.float32) for a in (u, v))
    if u.shape != flat.shape or v.shape != flat.shape:
        raise UsageError(f"u and v must be {flat.shape} arrays like the layer's pixels, got {u.shape} and {v.shape}")
    st = as_layer(static, deep=False, what="static", **ro) if static is not None else None
    assert isinstance(flat, Layer)
    out, _info = ops.vector_blur(flat, u, v, shutter=shutter, samples=samples, static=st, static_op=static_op,
                                 fill_holes=fill_holes)
    return out


# --------------------------------------------------------------------------- shadow

def shadow(casters: Sequence[LayerLike], options: ShadowOptions | None = None, *,
           light_view: LayerLike | None = None, receiver: LayerLike | None = None, onto: LayerLike | None = None,
           zero_is_inf: bool = False, unpremultiplied: bool = False, **settings: Any) -> Layer:
    """A drop-shadow layer of ``casters`` (``rgbaz shadow``; :func:`rgbaz.ops.shadow.drop_shadow`), or with
    ``onto`` the casters over their shadow over that ground.

    The settings are :class:`rgbaz.ops.shadow.ShadowOptions`' fields, given as
    ``options`` or as keywords (``light_dir=(0, -1, 0)``, ``method="blob"``...).
    """
    from .io import as_layer, as_spec
    from .ops.shadow import drop_shadow, read_light_view
    from .shot.requests import make_shadow_options

    options = make_shadow_options(options, **settings)
    ro = _read_options(zero_is_inf, unpremultiplied)
    cs = _layers(casters, "shadow", deep=False, require_z=True, **ro)
    lv = None
    if light_view is not None:
        lv = (read_light_view(as_spec(light_view, "light_view"), **ro) if isinstance(light_view, (str, os.PathLike))
              else as_layer(light_view, deep=False, what="light_view"))
    recv = as_layer(receiver, deep=False, require_z=True, what="receiver", **ro) if receiver is not None else None
    ground = as_layer(onto, deep=False, what="onto", **ro) if onto is not None else None
    return drop_shadow(cs, options, light_view=lv, receiver=recv, onto=ground, warn=_warn)


# --------------------------------------------------------------------------- cards

def _render(specs: list, like: PathLike, time: float, deep: bool, quality: str, camera_fov, camera_matrix):
    from .io import as_spec
    from .io.reference import read_reference
    from .io.texture import TextureCache
    from .ops.cards import Quality, render_cards

    ref = read_reference(as_spec(like, "like"), fov=camera_fov,
                         matrix=tuple(camera_matrix) if camera_matrix is not None else None)
    return render_cards(specs, ref, float(time), deep=deep, textures=TextureCache(_warn),
                        quality=Quality.named(quality), log=_log, warn=_warn)


def card(image: PathLike | None = None, *, like: PathLike, at: Sequence[float] | None = None, time: float = 0.0,
         deep: bool = False, quality: str = "normal", camera_fov: float | None = None,
         camera_matrix: Sequence[float] | None = None, **spec: Any) -> Layer | DeepLayer:
    """A layer of one textured card in the world of the reference layer ``like`` (``rgbaz card``).

    ``spec`` takes the other fields of :class:`rgbaz.ops.cardspec.CardSpec`
    (``size=(3, None)``, ``anchor="bottom"``, ``facing="cylindrical"``,
    ``loop="fire.####.png"``...).  ``deep`` gives a :class:`DeepLayer`.
    """
    from .io import as_spec
    from .ops.cardspec import CardSpec

    fields = dict(spec)
    if image is not None:
        fields["image"] = as_spec(image, "image")
    if at is not None:
        fields["at"] = tuple(float(c) for c in at)
    fields.setdefault("label", fields.get("image") or fields.get("loop") or "card")
    try:
        s = CardSpec(**fields)
    except TypeError as e:
        raise UsageError(f"card: {e}") from None
    s.validate()
    return _render([s], like, time, deep, quality, camera_fov, camera_matrix)


def cards(card_list: PathLike | Sequence[Any], *, like: PathLike, time: float = 0.0, deep: bool = False,
          quality: str = "normal", camera_fov: float | None = None,
          camera_matrix: Sequence[float] | None = None) -> Layer | DeepLayer:
    """Many cards in one layer (``rgbaz cards``): a card list file (JSON, docs/cards.md), or a list of
    :class:`~rgbaz.ops.cardspec.CardSpec` or of dicts with the card list's keys (relative file names
    relative to the working folder)."""
    from .io import as_spec
    from .ops.cardspec import CardSpec, read_card_list, spec_from_entry

    if isinstance(card_list, (str, os.PathLike)):
        specs = read_card_list(as_spec(card_list, "card list"))
    else:
        specs = []
        for k, entry in enumerate(card_list):
            if isinstance(entry, CardSpec):
                entry.validate()
                specs.append(entry)
            else:
                specs.append(spec_from_entry(entry, os.getcwd(), f"card {k}"))
    return _render(specs, like, time, deep, quality, camera_fov, camera_matrix)


# --------------------------------------------------------------------------- diff, info

def diff(a: LayerLike, b: LayerLike, *, channels: Sequence[str] | None = None, mask: LayerLike | None = None,
         mask_channel: str = "A", tolerance: float = 0.0, peak: float = 1.0, zero_is_inf: bool = False,
         unpremultiplied: bool = False, limits: Any = None) -> dict:
    """Compare two flat images channel by channel (``rgbaz diff``): the dict ``rgbaz diff --json`` prints
    (:func:`rgbaz.ops.metrics.diff_files`; per channel RMSE, PSNR, max error; differing pixels; notes),
    with its ``status`` (PASS, WARNING, FAILURE) and ``reason`` by ``limits`` (a
    :class:`rgbaz.ops.metrics.DiffLimits` or its keywords as a dict; default idiff's).

    Files are read as the command line reads them; layers are compared as
    they are (:func:`rgbaz.ops.metrics.diff_layers`).
    """
    from .ops import metrics
    from .ops.deepdiff import diff_deep, diff_inputs

    names = (a, b) + ((mask,) if mask is not None else ())
    if all(isinstance(x, (str, os.PathLike)) for x in names):
        from .io import as_spec

        return diff_inputs(as_spec(a), as_spec(b), list(channels) if channels else None,
                           mask=as_spec(mask, "mask") if mask is not None else None, mask_channel=mask_channel,
                           tolerance=tolerance, peak=peak, zero_is_inf=zero_is_inf,
                           unpremultiplied=unpremultiplied, limits=_limits(limits))
    from .core.model import ALPHA_RGB, COLOUR, DEPTH, DeepLayer
    from .io import as_layer

    if isinstance(a, DeepLayer) or isinstance(b, DeepLayer):  # sample by sample (rgbaz.ops.deepdiff)
        return diff_deep(as_layer(a, what="diff A"), as_layer(b, what="diff B"), list(channels) if channels else None,
                         tolerance=tolerance, peak=peak, limits=_limits(limits))
    extra = tuple(c for c in channels or () if c not in COLOUR + DEPTH + ALPHA_RGB)
    ro = dict(_read_options(zero_is_inf, unpremultiplied), extra=extra)
    la, lb = (as_layer(x, deep=False, what=w, **ro) for x, w in ((a, "diff A"), (b, "diff B")))
    m = mw = None
    if mask is not None:
        ml = as_layer(mask, deep=False, what="mask", extra=(mask_channel,), colour=False)
        m = ml.extra.get(mask_channel, metrics.layer_channel(ml, mask_channel))
        if m is None:
            raise UsageError(f"mask has no channel '{mask_channel}'")
        mw = ml.data_window
    result = metrics.diff_layers(la, lb, list(channels) if channels else None, mask=m, mask_window=mw,
                                 tolerance=tolerance, peak=peak, limits=_limits(limits))
    result["mask"] = mask if isinstance(mask, str) else None
    return result


def _limits(limits: Any):
    """diff's limits from a :class:`rgbaz.ops.metrics.DiffLimits`, a dict of its keywords or None (idiff's)."""
    from .shot.requests import diff_limits

    return diff_limits(limits)


def info(path: PathLike, *, stats: bool = True, all_channels: bool = False) -> dict:
    """What ``rgbaz info --json`` prints of a file: parts, windows, channels, attributes, camera and (with
    ``stats``) per-channel statistics (:func:`rgbaz.apps.info.describe`)."""
    from .apps.info import describe
    from .io import as_spec

    return describe(as_spec(path, "info"), stats=stats, all_channels=all_channels)


# --------------------------------------------------------------------------- shots

#: the commands :func:`run_shot` runs (every command that reads or writes images, as the command line runs them)
SHOT_COMMANDS = ("over", "zmin", "comp", "merge", "flatten", "holdout", "deepen", "recolor", "blur", "shadow",
                 "diff", "card", "cards")


class ShotResult:
    """What :func:`run_shot` returns: the exit status the command line would exit with (0: every frame
    done or skipped, 1: a frame failed, 2: a frame's input was missing; see :mod:`rgbaz.shot.report`)
    and one :class:`~rgbaz.shot.task.Outcome` per frame (``frame``, ``status``, ``output``, ``error``,
    ``warnings``, ``stdout``, ``seconds``).

    >>> ShotResult(2, [])
    ShotResult(status=2, outcomes=[])
    """

    # a plain class, not a dataclass: touching rgbaz.run_shot then costs no dataclasses/inspect import
    __slots__ = ("status", "outcomes", "plan")

    def __init__(self, status: int, outcomes: list[Outcome] | None = None, plan: dict | None = None):
        self.status = status
        self.outcomes = list(outcomes or [])
        self.plan = plan  # dry_run: what the run would read and write (rgbaz.shot.dry_run)

    def __repr__(self) -> str:
        return f"ShotResult(status={self.status}, outcomes={self.outcomes!r})"

    @property
    def ok(self) -> bool:
        return self.status == 0


def _shot_line(line: str) -> None:
    """A shot's stderr line (per-frame progress, warnings, errors, the summary) as a logging record."""
    logger = _logger()
    for prefix, emit in (("rgbaz: warning: ", logger.warning), ("rgbaz: error: ", logger.error)):
        if line.startswith(prefix):
            emit(line[len(prefix):])
            return
    logger.info(line.removeprefix("rgbaz: "))


#: the hooks a front end (the command line, ``rgbaz batch``) may give :func:`run_shot` in place of logging
FRONT_END_HOOKS = ("quiet", "verbose", "debug", "bar", "warn", "log", "echo", "err", "out")


def run_shot(command: str, inputs: Sequence[PathLike] = (), output: PathLike | None = None, *,
             frames: str | None = None, missing: str = "error", skip_existing: bool = False,
             no_clobber: bool = False, parallel: int = 0, scheduler: Any = None, threads: int = 0,
             json_log: PathLike | None = None, compression: str | None = None, compression_level: int | None = None,
             colour_type: str | None = None, display: str | None = None, view: str | None = None,
             metadata_from: int | None = None, command_line: str | None = None, zero_is_inf: bool = False,
             unpremultiplied: bool = False, dry_run: bool = False, front_end: Mapping[str, Any] | None = None,
             **options: Any) -> ShotResult:
    """Run a command as the command line runs it, on one frame or over frame sequences: ``#``/``@``/``%04d``
    patterns in the inputs and the output, ``frames`` (``"1001-1100"``, ``"1-50x2"``; default: the frames
    on disk), ``missing`` (``error``, ``skip``, ``black``, ``hold``), ``skip_existing``, ``parallel``
    worker processes or a Dask ``scheduler`` (:func:`rgbaz.shot.run_shot`).  The command line calls this
    function for every command that reads or writes images.

    ``command`` is one of :data:`SHOT_COMMANDS`.  The shared keywords are the command line's shared options
    (``compression``, ``colour_type`` ``half``/``float``, ``display``/``view``, ``metadata_from``,
    ``zero_is_inf``, ``unpremultiplied``...); ``options`` are the command's own, named as its options
    are named (:func:`rgbaz.shot.requests.options_of`; ``mattes``/``offsets`` as in :func:`over`,
    ``method``, ``cull``, ``channels``...).  A diff's report of each frame is the outcome's ``stdout``
    (JSON unless ``as_json=False``); a frame whose verdict is FAILURE, by ``limits`` (a
    :class:`rgbaz.ops.metrics.DiffLimits` or its keywords) and ``fail``/``warn``..., is a failed frame.
    Each frame's warnings and progress are records of the logger ``rgbaz``; the result holds every
    frame's outcome and the exit status.  ``dry_run``: nothing is written; the result's ``plan`` says
    what would be read and written.  ``front_end``: callbacks that replace the logging ones
    (:data:`FRONT_END_HOOKS`; the command line's console).

    A command without a frame pattern is one frame and raises its error as the operation would.

    >>> run_shot("zmin", ["a.####.exr", "b.####.exr"], "c.####.exr", cull=0.5)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rgbaz.core.errors.UsageError: zmin takes no option 'cull' (its options: mattes, offsets, ...)
    """
    from .shot import ShotSettings
    from .shot import dry_run as plan_only
    from .shot import run_shot as run
    from .shot.requests import build_request

    if command not in SHOT_COMMANDS:
        raise UsageError(f"run_shot runs {', '.join(SHOT_COMMANDS)} (not {command!r})")
    if command == "diff":
        options.setdefault("as_json", True)  # a script reads the report as data
    req = build_request(command, inputs, output, frames=frames, missing=missing, skip_existing=skip_existing,
                        no_clobber=no_clobber, compression=compression, compression_level=compression_level,
                        colour_type=colour_type, display=display, view=view, metadata_from=metadata_from,
                        command_line=command_line, zero_is_inf=zero_is_inf, unpremultiplied=unpremultiplied,
                        **options)
    hooks = dict(warn=_warn, log=_log, echo=lambda text: None, err=_shot_line, out=lambda text: None)
    for name, hook in (front_end or {}).items():
        if name not in FRONT_END_HOOKS:
            raise UsageError(f"front_end takes {', '.join(FRONT_END_HOOKS)}, not {name!r}")
        hooks[name] = hook
    if threads:
        from .core.threads import configure_threads

        configure_threads(threads)
    outcomes: list = []
    settings = ShotSettings(parallel=parallel, scheduler=scheduler,
                            json_log=_path_or_none(json_log, "json_log"), outcomes=outcomes, **hooks)
    if dry_run:
        plan = plan_only(req, settings)
        return ShotResult(plan["status"], plan=plan)
    return ShotResult(run(req, settings), outcomes)


def _path_or_none(path: PathLike | None, what: str) -> str | None:
    """A path as the ``str`` rgbaz reads (``None`` stays None)."""
    if path is None:
        return None
    from .io import as_spec

    return as_spec(path, what)


def dry_run_lines(plan: dict) -> list[str]:
    """The lines ``-n``/``--dry-run`` prints of a dry run's plan (:attr:`ShotResult.plan`), one per frame
    and file, then the summary (:func:`rgbaz.shot.dry_run_lines`)."""
    from .shot import dry_run_lines as lines

    return lines(plan)
