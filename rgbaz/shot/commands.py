"""Each command as three stages of one frame: read, compute, write.

``STAGES[name]`` is ``(read, compute, write)``:

* ``read(task, cache) -> payload`` decodes the frame's inputs (static
  inputs come from ``cache``: read once per process, reused by every
  frame);
* ``compute(task, payload, msgs) -> result`` runs the library operation;
* ``write(task, result, msgs)`` writes the output atomically (or prints,
  for ``diff``).

A plain single-frame command runs the same three stages in turn, so a shot
of frames gives the bytes the single-frame command gives, by construction.
Commands that stream their inputs (``blur`` reads one sub-frame at a time,
``flatten`` and ``diff`` read inside the library call) do their reading in
``compute``; the pipeline then overlaps only their writing.
"""
from __future__ import annotations

import json
import os
import threading

import numpy as np

from ..core.errors import InputError, RgbazError, UsageError, WorkError

# --------------------------------------------------------------------------- static inputs


class StaticCache:
    """Layers of the inputs that are the same file on every frame, read once per process.

    Keyed by what was read and how, and by the file's size and modification
    time, so a long-lived (Dask) worker never reuses a layer of a file that
    has changed since.
    """

    def __init__(self):
        self._items: dict = {}
        self._lock = threading.Lock()
        self.reads = 0
        self.hits = 0

    def get(self, key, path: str, load):
        try:
            st = os.stat(path)
            key = (key, st.st_size, st.st_mtime_ns)
        except OSError:
            return load()  # the loader reports the missing file
        with self._lock:
            if key in self._items:
                self.hits += 1
                return self._items[key]
        value = load()
        with self._lock:
            self._items[key] = value
            self.reads += 1
        return value

    def clear(self):
        with self._lock:
            self._items.clear()


def _path_of(spec: str) -> str:
    from ..io import split_spec
    return split_spec(spec)[0]


def empty_like(spec: str, name: str, need_z: bool = False):
    """An empty flat layer shaped like ``spec``'s display window and channel types: what a missing
    input frame is with ``--missing black`` (as oiiotool's ``--missingfile black``)."""
    from ..io import choose_part, open_input, spec_channel_types, spec_windows, split_spec
    from ..core.model import Layer, Window

    path, part = split_spec(spec)
    inp = open_input(path)
    try:
        choice = choose_part(inp, path, part)
        names = list(choice.spec.channelnames)
        types = spec_channel_types(choice.spec)
        _, disp = spec_windows(choice.spec)
    finally:
        inp.close()
    pre = choice.prefix
    colour = [types[names.index(pre + c)] for c in "RGBA" if pre + c in names]
    half = bool(colour) and all(t == "half" for t in colour) and not choice.spec.deep
    dtype = np.float16 if half else np.float32
    has_z = need_z or (pre + "Z") in names or choice.spec.deep
    ctypes = {c: ("half" if half else "float") for c in "RGBA"}
    if has_z:
        ctypes["Z"] = "float"
    return Layer(rgba=np.zeros((0, 0, 4), dtype), z=np.zeros((0, 0), np.float32) if has_z else None,
                 data_window=Window(disp.x0, disp.y0, disp.x0 - 1, disp.y0 - 1), display_window=disp,
                 channel_types=ctypes, name=name)


def _layer(task, cache, spec: str, key, load, need_z=False):
    if spec in task.black:
        try:
            return empty_like(task.black[spec], spec, need_z)
        except RgbazError as e:  # the missing frame is this frame's problem; its stand-in's is the detail
            raise InputError(f"no such file; --missing black takes the empty layer's window from "
                             f"{task.black[spec]}, which cannot be read: {e}", _path_of(spec)) from None
    if spec in task.static:
        return cache.get(key, _path_of(spec), load)
    return load()


# --------------------------------------------------------------------------- over, zmin, comp

def _attachments(task):
    """This frame's mattes (input index -> FILE[:CHANNEL]) and offsets (input index -> (dx, dy)): the
    CLI's :class:`rgbaz.ops.composite.Attachment`, already checked against the inputs."""
    return ({a.index: a.value for a in task.files.get("mattes") or ()},
            {a.index: a.value for a in task.options.get("offsets") or ()})


def _read_layers(task, cache, need_z: bool, allow_deep: bool):
    """The inputs with their mattes and sprite offsets, each input read on its own so that a static
    one (with a static matte) is read once for the whole shot."""
    from ..ops.composite import load_input

    ro = dict(task.options.get("read_options") or {})
    matte_of, offset_of = _attachments(task)
    layers = []
    for k, spec in enumerate(task.inputs):
        matte, offset = matte_of.get(k), offset_of.get(k)

        def load(spec=spec, matte=matte, offset=offset, k=k):
            return load_input(spec, matte=matte, offset=offset, need_z=need_z, allow_deep=allow_deep,
                              read_options=ro, index=k)

        key = ("layer", spec, matte, offset, need_z, allow_deep, tuple(sorted(ro.items())))
        if spec in task.static and matte is not None and matte not in task.static:
            layers.append(load())
        else:
            layers.append(_layer(task, cache, spec, key, load, need_z))
    return layers


def read_over(task, cache):
    return _read_layers(task, cache, need_z=False, allow_deep=False)


def read_zmin(task, cache):
    return _read_layers(task, cache, need_z=True, allow_deep=False)


def read_comp(task, cache):
    return _read_layers(task, cache, need_z=True, allow_deep=True)


def compute_over(task, layers, msgs):
    from ..ops.composite import over
    return over(layers, warn=msgs.warn)


def compute_zmin(task, layers, msgs):
    from ..ops.composite import zmin
    return zmin(layers, warn=msgs.warn)


def compute_comp(task, layers, msgs):
    from ..core.model import DeepLayer
    from ..ops.composite import comp

    o = task.options
    with_coverage = bool(task.files.get("debug_coverage"))
    if any(isinstance(layer, DeepLayer) for layer in layers):
        if with_coverage:
            raise UsageError("--debug-coverage needs flat inputs (deep inputs are merged, not covered)")
        from ..ops.deep import merge_flatten
        msgs.log("comp: deep input(s): deep merge and flatten")
        return merge_flatten(layers), None
    out = comp(layers, method=o.get("method", "auto"), z_filter=o.get("z_filter", "closest"),
               with_coverage=with_coverage, log=msgs.log, warn=msgs.warn)
    return out if with_coverage else (out, None)


def check_metadata_from(index: int | None, n_inputs: int) -> None:
    """``--metadata-from INDEX`` names one of ``n_inputs`` inputs, or UsageError before the work: the
    CLI checks it once where the inputs are known, blur per frame (only a frame knows its sub-frames)."""
    if index is not None and index >= n_inputs:
        raise UsageError(f"--metadata-from {index}: no such input ({n_inputs} input{'s' if n_inputs != 1 else ''}, "
                         "counted from 0)")


def _metadata_index(task) -> int | None:
    """``--metadata-from``'s index (checked before the work, :func:`check_metadata_from`)."""
    return (task.options.get("metadata") or {}).get("metadata_from")


def metadata_keywords(task, spec_of=None) -> dict:
    """The writers' metadata keywords for this frame (:mod:`rgbaz.io.metadata`): ``attributes_from``,
    the attributes of this frame's input ``--metadata-from`` (None: each output keeps its layer's own,
    the first input's) and the rgbaz command line.  ``spec_of`` maps an input to the file to read (a view's)."""
    from ..io import read_attributes

    index = _metadata_index(task)
    source = None
    if index is not None:
        spec = task.inputs[index]
        spec = task.black.get(spec, spec)  # a missing frame (--missing black): the template's header
        source = read_attributes(spec_of(spec) if spec_of else spec)
    return dict(attributes_from=source, command_line=(task.options.get("metadata") or {}).get("command_line"))


def write_flat(task, layer, msgs):
    from ..io import write_layer
    write_layer(layer, task.output, **task.options.get("write_options", {}), **metadata_keywords(task))


def write_comp(task, result, msgs):
    from ..io import write_layer

    layer, coverage = result
    if coverage is not None:
        wo = task.options.get("write_options", {})
        command_line = (task.options.get("metadata") or {}).get("command_line")
        write_layer(coverage.as_layer(), task.files["debug_coverage"], compression=wo.get("compression", "zip"),
                    no_clobber=wo.get("no_clobber", False), command_line=command_line)
    write_flat(task, layer, msgs)


# --------------------------------------------------------------------------- merge, flatten

def read_merge(task, cache):
    from ..ops.deep import read_inputs

    if _merge_parts(task):
        return None  # each view reads its own inputs (ops.deep.merge_views)

    ro = dict(task.options.get("read_options") or {})
    key_ro = tuple(sorted(ro.items()))
    return [_layer(task, cache, spec, ("deep-or-flat", spec, key_ro),
                   lambda spec=spec: read_inputs([spec], ro)[0], need_z=True) for spec in task.inputs]


def _merge_parts(task) -> bool:
    return bool(task.options.get("views") or task.options.get("with_flat"))


def compute_merge(task, layers, msgs):
    from ..ops.deep import merge_logged, merge_views

    if _merge_parts(task):
        return merge_views(task.inputs, task.options.get("views"), with_flat=task.options.get("with_flat", False),
                           cull=task.options.get("cull"), read_options=task.options.get("read_options"),
                           log=msgs.log)

    return merge_logged(layers, cull=task.options.get("cull"), log=msgs.log)


def write_merge(task, result, msgs):
    from ..io import write_deep, write_parts

    from ..io import view_spec

    wo = task.options.get("write_options", {})
    compression, tile = wo.get("compression", "zips"), task.options.get("tile")
    if isinstance(result, tuple):
        layers, names, views = result
        first_view = next((v for v in views if v), None)
        meta = metadata_keywords(task, (lambda s: view_spec(s, first_view)) if first_view else None)
        write_parts(layers, task.output, names=names, views=views, compression=compression,
                    deep_compression=compression, colour_type=wo.get("colour_type"),
                    no_clobber=wo.get("no_clobber", False), tile=tile, **meta)
        return
    write_deep(result, task.output, compression, colour_type=wo.get("colour_type"),
               no_clobber=wo.get("no_clobber", False), tile=tile, **metadata_keywords(task))


def read_nothing(task, cache):
    return None


def compute_flatten(task, _, msgs):
    from ..ops.deep import flatten_file

    o = task.options
    return flatten_file(task.inputs[0], z_rule=o.get("z_rule", "front"), cull=o.get("cull"),
                        read_options=o.get("read_options"), log=msgs.log)


# --------------------------------------------------------------------------- holdout, deepen, recolor

def read_holdout(task, cache):
    from ..ops.deep import read_inputs

    ro = dict(task.options.get("read_options") or {})
    key_ro = tuple(sorted(ro.items()))
    return [_layer(task, cache, spec, ("deep-or-flat", spec, key_ro),
                   lambda spec=spec: read_inputs([spec], ro)[0], need_z=True) for spec in task.inputs]


def compute_holdout(task, layers, msgs):
    from ..ops.deepops import holdout_layers

    o = task.options
    return holdout_layers(layers[0], layers[1:], frontier=o.get("frontier", False), flat=o.get("flatten", False),
                          log=msgs.log)


def compute_deepen(task, _, msgs):
    from ..ops.deepops import deepen_file

    o = task.options
    return deepen_file(task.inputs[0], z=o.get("z", 1.0), thickness=o.get("thickness"),
                       read_options=o.get("read_options"), log=msgs.log)


def compute_recolor(task, _, msgs):
    from ..ops.deepops import recolor_files

    o = task.options
    return recolor_files(task.inputs[0], task.inputs[1], target_alpha=o.get("target_alpha", False),
                         read_options=o.get("read_options"), log=msgs.log, warn=msgs.warn)


def write_deep_or_flat(task, result, msgs):
    """A deep result as a deep EXR (merge's writer options), a flat one (``holdout --flatten``) as every
    flat command writes it."""
    from ..core.model import DeepLayer
    from ..io import write_deep

    if not isinstance(result, DeepLayer):
        return write_flat(task, result, msgs)
    wo = task.options.get("write_options", {})
    write_deep(result, task.output, wo.get("compression", "zips"), colour_type=wo.get("colour_type"),
               no_clobber=wo.get("no_clobber", False), **metadata_keywords(task))


# --------------------------------------------------------------------------- blur

def compute_blur(task, _, msgs):
    from ..ops.blur import Shutter, blur_subframes, blur_vectors, parse_times

    o = task.options
    specs = list(task.inputs)
    check_metadata_from(_metadata_index(task), len(specs))  # before the work (the sub-frames are known only here)
    shutter = o.get("shutter") or Shutter()  # the CLI's make_shutter (default: 360 degrees, centred, box)
    static = task.files.get("static")
    ro = o.get("read_options")
    if o.get("vectors"):
        if len(specs) != 1:
            raise UsageError(f"--vectors blurs one frame; got {len(specs)} inputs")
        if o.get("times"):
            raise UsageError("--times is for sub-frame accumulation, not --vectors")
        result = blur_vectors(specs[0], o["vectors"], shutter=shutter, samples=o.get("samples", 16),
                              vector_scale=o.get("vector_scale", 1.0), y_up=o.get("vector_y_up", False),
                              direction=o.get("vector_direction", "forward"),
                              static=static, static_op=o.get("static_op", "auto"), read_options=ro,
                              fill_holes=not o.get("no_fill", False), progress=o.get("progress"))
    else:
        t = parse_times(o["times"], len(specs)) if o.get("times") else None
        result = blur_subframes(specs, shutter=shutter, times=t, static=static, static_op=o.get("static_op", "auto"),
                                read_options=ro, analyse=not o.get("no_strobe_check", False),
                                progress=o.get("progress"))
    for w in result.warnings:
        msgs.warn(w)
    for n in result.notes:
        msgs.log(n, 0)
    for n in result.details:
        msgs.log(n)
    info = result.info
    msgs.log(f"{info['mode']}: window {info['window']}, shutter [{info['shutter']['open']:g}, "
             f"{info['shutter']['close']:g}] {info['shutter']['shape']}"
             + (f", static-op {info['static_op']}" if info.get("static_op") else ""), 2)
    return result


def write_blur(task, result, msgs):
    from ..io import AtomicTarget

    write_flat(task, result.layer, msgs)
    report = task.files.get("report")
    if task.options.get("as_json") or report:
        doc = json.dumps(dict(analysis=result.analysis, info=result.info), indent=2, allow_nan=False)
        if report:
            target = AtomicTarget(report)
            with open(target.tmp, "w") as fh:
                fh.write(doc + "\n")
            target.commit()
        if task.options.get("as_json"):
            msgs.echo(doc)


# --------------------------------------------------------------------------- shadow

def read_shadow(task, cache):
    from ..io import read_layer
    from ..ops.shadow import read_light_view

    ro = dict(task.options.get("read_options") or {})
    # the receiver and the light view only shape the shadow: their other channels are not read
    bare = {k: v for k, v in ro.items() if k != "channels"}
    key_ro = tuple(sorted(bare.items()))

    def flat(spec, require_z, opts):
        return _layer(task, cache, spec, ("flat", spec, require_z, tuple(sorted(opts.items()))),
                      lambda: read_layer(spec, require_z=require_z, **opts), need_z=require_z)

    f = task.files
    casters = [flat(c, True, ro) for c in task.inputs]
    lv = (cache.get(("light-view", f["light_view"], key_ro), _path_of(f["light_view"]),
                    lambda: read_light_view(f["light_view"], **bare))
          if f.get("light_view") in task.static else
          read_light_view(f["light_view"], **bare) if f.get("light_view") else None)
    recv = flat(f["receiver"], True, ro if f["receiver"] == f.get("onto") else bare) if f.get("receiver") else None
    ground = flat(f["onto"], False, ro) if f.get("onto") else None
    return casters, lv, recv, ground


def compute_shadow(task, payload, msgs):
    from ..ops.shadow import drop_shadow

    casters, lv, recv, ground = payload
    opts = task.options["shadow_options"]
    result = drop_shadow(casters, opts, light_view=lv, receiver=recv, onto=ground, warn=msgs.warn,
                         progress=task.options.get("progress"))
    msgs.log(f"shadow: method {opts.method}, window {result.data_window.as_list()}")
    return result


# --------------------------------------------------------------------------- diff

def compute_diff(task, _, msgs):
    from ..ops.deepdiff import diff_inputs  # flat images: metrics.diff_files; deep: sample by sample
    from ..ops.metrics import DiffLimits

    o = task.options
    a, b = task.inputs
    # the limits travel as a dict (a task is pickled for worker processes and Dask)
    return diff_inputs(a, b, o.get("channels"), mask=task.files.get("mask"), mask_channel=o.get("mask_channel", "A"),
                       tolerance=o.get("tolerance", 0.0), peak=o.get("peak", 1.0),
                       limits=DiffLimits(**(o.get("limits") or {})), **(o.get("read_options") or {}))


def write_diff(task, result, msgs):
    """The report (text, or JSON with ``status``/``failed``), then the verdict: a FAILURE fails the frame
    (exit 1, :data:`rgbaz.ops.metrics.FAILURE`), a WARNING is the frame's warning, a PASS says nothing."""
    from ..ops.metrics import FAILURE, WARNING, format_text, json_ready

    if task.options.get("as_json"):
        out = json_ready(result)
        out["failed"] = result["status"] == FAILURE
        if task.frame is not None:
            out = dict(frame=task.frame, **out)
        # a shot prints one JSON document per line, a plain run the indented document it always did
        msgs.echo(json.dumps(out, indent=None if task.frame is not None else 2, allow_nan=False))
    else:
        text = format_text(result)
        msgs.echo(text if task.frame is None else f"frame {task.frame}: {task.inputs[0]} vs {task.inputs[1]}\n{text}")
    if result["status"] == FAILURE:
        raise WorkError(f"FAILURE: {result['reason']}", task.inputs[1])
    if result["status"] == WARNING:
        msgs.warn(f"{task.inputs[1]}: WARNING: {result['reason']}")


# --------------------------------------------------------------------------- card, cards

def read_card(task, cache):
    """The reference's header and this frame's textures, each read once per process (the cache): a
    forest shares a few images, a shot one reference or one per frame.  What reading a texture says
    (no alpha) travels with the frame that read it."""
    from ..io.reference import read_reference
    from ..io.texture import TextureCache, read_texture

    o = task.options
    like, fov, matrix = task.files["like"], o.get("camera_fov"), o.get("camera_matrix")
    ref = cache.get(("card-reference", like, fov, matrix), _path_of(like),
                    lambda: read_reference(like, fov=fov, matrix=matrix))
    said: list = []
    textures = TextureCache()
    files = [task.files["textures"][k] for k in o["sprites"]]
    for spec, path in zip(o["specs"], files, strict=True):
        tex = cache.get(("card-texture", path, spec.colorspace), path,
                        lambda path=path, cs=spec.colorspace: read_texture(path, cs, said.append))
        textures.put(path, spec.colorspace, tex)
    return ref, textures, files, said


def compute_card(task, payload, msgs):
    from ..ops.cards import render_cards

    ref, textures, files, said = payload
    for w in said:
        msgs.warn(w)
    o = task.options
    specs, deep = o["specs"], o.get("deep", False)
    layer = render_cards(specs, ref, o["time"], deep=deep, textures=textures, quality=o.get("quality"),
                         log=msgs.log, warn=msgs.warn, files=files)
    n = layer.total_samples if deep else int(np.count_nonzero(np.isfinite(layer.z))) if layer.z.size else 0
    msgs.log(f"{task.output}: time {o['time']:g}, {len(specs)} card{'s' if len(specs) != 1 else ''}, "
             f"window {layer.data_window.as_list()}, {n} {'samples' if deep else 'pixels'}")
    return layer


def write_card(task, layer, msgs):
    """Flat: the writer of every flat command (colour half unless --float); deep: a deep EXR, ``zips``
    where the flat default ``zip`` was asked for (OpenEXR writes only none, rle and zips deep)."""
    if not task.options.get("deep"):
        return write_flat(task, layer, msgs)
    from ..io import write_deep

    wo = task.options.get("write_options", {})
    compression = wo.get("compression", "zip")
    write_deep(layer, task.output, "zips" if compression == "zip" else compression,
               colour_type=wo.get("colour_type"), no_clobber=wo.get("no_clobber", False),
               **metadata_keywords(task))


STAGES = {
    "over": (read_over, compute_over, write_flat),
    "zmin": (read_zmin, compute_zmin, write_flat),
    "comp": (read_comp, compute_comp, write_comp),
    "merge": (read_merge, compute_merge, write_merge),
    "flatten": (read_nothing, compute_flatten, write_flat),
    "blur": (read_nothing, compute_blur, write_blur),
    "shadow": (read_shadow, compute_shadow, write_flat),
    "diff": (read_nothing, compute_diff, write_diff),
    "card": (read_card, compute_card, write_card),
    "cards": (read_card, compute_card, write_card),
    "holdout": (read_holdout, compute_holdout, write_deep_or_flat),
    "deepen": (read_nothing, compute_deepen, write_deep_or_flat),
    "recolor": (read_nothing, compute_recolor, write_deep_or_flat),
}

#: commands whose positional inputs may stand in as empty layers (--missing black)
BLACK_OK = ("over", "zmin", "comp", "merge", "shadow", "holdout")


#: the modules each command's stages import when they first run (see :func:`prepare`)
STAGE_MODULES = {
    "over": ("rgbaz.ops.composite",),
    "zmin": ("rgbaz.ops.composite",),
    "comp": ("rgbaz.ops.composite", "rgbaz.ops.deep", "rgbaz.io.deep"),
    "merge": ("rgbaz.ops.deep", "rgbaz.io.deep"),
    "flatten": ("rgbaz.ops.deep",),
    "blur": ("rgbaz.ops.blur", "rgbaz.ops.align", "rgbaz.ops.strobe"),
    "shadow": ("rgbaz.ops.shadow", "rgbaz.ops.composite"),
    "diff": ("rgbaz.ops.metrics", "rgbaz.ops.deepdiff"),
    "card": ("rgbaz.io.reference", "rgbaz.io.texture", "rgbaz.ops.cards"),
    "cards": ("rgbaz.io.reference", "rgbaz.io.texture", "rgbaz.ops.cards"),
    "holdout": ("rgbaz.ops.deep", "rgbaz.ops.deepops", "rgbaz.io.deep"),
    "deepen": ("rgbaz.ops.deepops", "rgbaz.io.deep"),
    "recolor": ("rgbaz.ops.deepops", "rgbaz.io.deep"),
}
#: what every read and write imports on the way: the bindings, the readers and writers, the kernels' loader
_IO_MODULES = ("OpenEXR", "rgbaz.io", "rgbaz.kernels.aot")


def prepare(commands) -> None:
    """Import, on this thread, every module the stages of ``commands`` import on first use, and set the
    libraries' thread pools: called before a pipeline's reader and writer threads start, so that no
    thread meets a module another thread is still importing (or a pool not yet set).

    OpenImageIO is the exception: a read falls back to it only for a damaged chunk or a part the direct
    read does not serve, and its import costs 50-90 ms that most shots never need.  A thread that needs it
    imports it (Python's import lock makes any other thread importing it wait for the whole module) and
    then calls :func:`rgbaz.core.threads.configure_threads`, which sets its pool only after the import is done.
    """
    import importlib

    from ..core.threads import configure_threads

    for name in _IO_MODULES + tuple(m for c in sorted(set(commands)) for m in STAGE_MODULES.get(c, ())):
        importlib.import_module(name)
    configure_threads()


def stages(command: str):
    try:
        return STAGES[command]
    except KeyError:
        raise UsageError(f"'{command}' does not run frames") from None


__all__ = ["STAGES", "StaticCache", "prepare", "stages", "empty_like", "InputError"]
