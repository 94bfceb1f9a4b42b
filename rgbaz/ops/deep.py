"""Deep merge, tidy and flatten (OpenEXR "Interpreting OpenEXR Deep Pixels").

Definitions (Kainz & Hillman, "Interpreting OpenEXR Deep Pixels"; Hillman,
"The Theory of OpenEXR Deep Samples"):

* a sample with ``ZBack > Z`` is a *volume* covering ``Z <= z < ZBack``,
  otherwise a *point* at ``Z`` (a file without ZBack holds points);
* **splitting** a volume at depth z gives the front fraction
  ``x = (z - Z) / (ZBack - Z)`` an alpha ``1 - (1 - a)**x`` (computed as
  ``-expm1(x log1p(-a))``) and colour scaled by the same ratio as alpha;
  ``a = 1`` stays opaque with its colour, ``a < FLT_MIN`` scales linearly;
* **merging** two coincident samples (same Z and ZBack) gives alpha
  ``a1 + a2 - a1 a2`` and colour ``(c1 v1 + c2 v2) w`` with
  ``u = -log1p(-a)``, ``v = u / a``, ``w = a_m / (u1 + u2)`` (the colour of
  an opaque sample wins; two opaque samples average);
* **tidy**: split partially overlapping samples at each other's
  boundaries, merge coincident ones, sort by (Z, ZBack); point and volume
  samples are never merged with each other;
* **merge** of images: concatenate the pixels' samples, then tidy;
* **flatten**: tidy, then composite front to back with ``over``.

Ties: coincident samples are merged in input order (earlier input first,
then file order), so results never depend on thread timing.

Flattened Z (``z_rule``; the OpenEXR document lists these choices):

* ``front`` (default): the Z of the front-most non-empty sample (alpha or
  colour non-zero) — the nearest depth anything is seen at, which is what
  rgbaz assumes of a flat Z everywhere else (a *closest*-filtered Z);
* ``alpha-weighted``: depth flattened like a colour channel and divided by
  the flattened alpha, ``sum(w_i z_i) / sum(w_i)`` with ``w_i = (1 - A_i) a_i``
  and volumes at their mid-depth;
* ``opaque``: the depth where accumulated alpha reaches 1 (an opaque
  sample's front; the back of a sample that only gets there by rounding),
  +inf if it never does.

Empty pixels get Z = +inf with every rule.

>>> import numpy as np
>>> from rgbaz.core.model import Layer, Window
>>> w = Window(0, 0, 0, 0)
>>> fog = Layer(np.array([[[0.25, 0.25, 0.25, 0.5]]], np.float32), np.array([[1.0]], np.float32), w, w)
>>> out = merge_flatten([fog])
>>> out.rgba[0, 0].tolist(), float(out.z[0, 0])
([0.25, 0.25, 0.25, 0.5], 1.0)
"""
from __future__ import annotations

import numpy as np

from ..core.errors import InputError, UsageError
from ..io import read
from ..kernels.aot import kernels
from ..core.limits import check_union
from .carry import data_from_front, no_value
from ..core.channels import DATA_KIND
from ..core.model import COLOUR, DeepLayer, Layer, Window

Z_RULES = ("front", "alpha-weighted", "opaque")


# --------------------------------------------------------------------------- conversions

def from_flat(layer: Layer) -> DeepLayer:
    """A flat layer as a deep one: every non-empty pixel (alpha or rgb non-zero) is one
    point sample at its Z; empty pixels have no samples.

    A flat layer needs Z to take part in a deep merge (InputError otherwise).
    A NaN Z is treated as +inf (behind everything).
    """
    if layer.z is None:
        raise InputError("has no Z channel, which a deep merge needs", layer.name or None)
    h, w = layer.shape
    rgba = np.asarray(layer.rgba).reshape(h * w, 4)
    keep = np.any(rgba != 0, axis=1)
    counts = keep.astype(np.int64)
    offsets = np.zeros(h * w + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    z = np.asarray(layer.z, np.float32).reshape(h * w)[keep]
    z = np.where(np.isnan(z), np.float32(np.inf), z).astype(np.float32)
    extra = {k: np.asarray(v, np.float32).reshape(h * w)[keep] for k, v in (layer.extra or {}).items()}
    return DeepLayer(offsets=offsets, rgba=rgba[keep].astype(np.float32), z=z, zback=z.copy(),
                     data_window=layer.data_window, display_window=layer.display_window,
                     has_zback=False, extra=extra, channel_types=dict(layer.channel_types),
                     attributes=dict(layer.attributes or {}), name=layer.name, tidy=False,
                     kinds=dict(layer.kinds))


def _as_deep(x) -> DeepLayer:
    if isinstance(x, DeepLayer):
        return x
    if isinstance(x, Layer):
        return from_flat(x)
    raise TypeError(f"expected a Layer or DeepLayer, not {type(x).__name__}")


def _sanitised_depths(d: DeepLayer) -> tuple[np.ndarray, np.ndarray]:
    """Z with NaN -> +inf; ZBack with NaN or ZBack < Z -> Z (a point sample)."""
    z = np.asarray(d.z, np.float32)
    zb = np.asarray(d.zback if d.zback is not None else d.z, np.float32)
    if np.isnan(z).any():
        z = np.where(np.isnan(z), np.float32(np.inf), z)
    bad = ~(zb >= z)  # also catches NaN
    if bad.any():
        zb = np.where(bad, z, zb)
    return np.ascontiguousarray(z), np.ascontiguousarray(zb)


def _padded_offsets(d: DeepLayer, window: Window, base: int, out: np.ndarray) -> None:
    """Offsets of ``d`` on the grid of ``window`` plus ``base``, into ``out`` (H * W + 1,).

    Row-major order inside a data window is row-major order inside any window
    containing it, so only the offsets change, never the sample arrays.
    """
    if d.data_window == window:
        np.add(d.offsets, base, out=out)
        return
    H, W = window.shape
    counts = np.zeros((H, W), np.int64)
    inter = d.data_window.intersect(window)
    if not inter.is_empty:
        counts[inter.slices_in(window)] = np.diff(d.offsets).reshape(d.shape)[inter.slices_in(d.data_window)]
    out[0] = 0
    np.cumsum(counts.ravel(), out=out[1:])
    if base:
        out += base


def _merged_types(layers) -> dict:
    types = {}
    for c in COLOUR:
        kinds = [layer.channel_types.get(c, "half") for layer in layers]
        types[c] = "half" if all(k == "half" for k in kinds) else "float"
    types["Z"] = "float"
    if any(getattr(layer, "has_zback", False) for layer in layers):
        types["ZBack"] = "float"
    return types


class _Stack:
    """K deep inputs on one grid: offsets (K, P + 1) into stacked sample arrays."""

    def __init__(self, layers: list[DeepLayer]):
        if not layers:
            raise UsageError("nothing to merge: no inputs")
        self.layers = layers
        # the offsets of every input over the union, and the flattened or tidied result
        self.window = check_union([layer.data_window for layer in layers], [layer.name for layer in layers],
                                  bytes_per_pixel=8 * len(layers) + 40)
        self.display = layers[0].display_window
        self.extra_names = []
        for layer in layers:
            for k in layer.extra:
                if k not in self.extra_names:
                    self.extra_names.append(k)
        ncol = 4 + len(self.extra_names)
        # the data columns (normals, IDs, motion...), which tidying never blends (docs/channels.md)
        kinds = _kinds(layers) if self.extra_names else {}
        self.data = np.array([0] * 4 + [kinds.get(n) == DATA_KIND for n in self.extra_names], np.uint8)
        bases = np.cumsum([0] + [layer.total_samples for layer in layers])
        self.offsets = np.empty((len(layers), self.window.width * self.window.height + 1), np.int64)
        for k, (layer, b) in enumerate(zip(layers, bases, strict=False)):
            _padded_offsets(layer, self.window, int(b), self.offsets[k])
        if len(layers) == 1 and not self.extra_names:
            self.z, self.zb = _sanitised_depths(layers[0])
            self.col = np.ascontiguousarray(layers[0].rgba, np.float32)
        else:
            zs, zbs = zip(*(_sanitised_depths(layer) for layer in layers), strict=True)
            self.z = np.concatenate(zs)
            self.zb = np.concatenate(zbs)
            self.col = np.zeros((int(bases[-1]), ncol), np.float32)
            for layer, b in zip(layers, bases, strict=False):
                n = layer.total_samples
                self.col[b:b + n, :4] = layer.rgba
                for j, name in enumerate(self.extra_names):
                    if name in layer.extra:
                        self.col[b:b + n, 4 + j] = layer.extra[name]
                    elif self.data[4 + j]:
                        self.col[b:b + n, 4 + j] = np.nan  # no value: tidying takes another sample's
        self.width = self.window.width
        self.pixels = self.window.width * self.window.height


def _result(stack: _Stack, offsets, z, zb, col, tidy: bool) -> DeepLayer:
    layers = stack.layers
    extra = {name: np.ascontiguousarray(col[:, 4 + j]) for j, name in enumerate(stack.extra_names)}
    rgba = col if col.shape[1] == 4 else np.ascontiguousarray(col[:, :4])
    return DeepLayer(offsets=offsets, rgba=rgba, z=z, zback=zb, data_window=stack.window,
                     display_window=stack.display, has_zback=any(layer.has_zback for layer in layers),
                     extra=extra, channel_types=_merged_types(layers),
                     attributes=dict(layers[0].attributes or {}),
                     name=layers[0].name if len(layers) == 1 else "merge", tidy=tidy)


# --------------------------------------------------------------------------- tidy / merge

def _tidy_stack(stack: _Stack) -> tuple:
    kd = kernels("deep")

    P = stack.pixels
    # samples of pixel p over all inputs start at comb[p]: every row of offsets is a running
    # count from its input's base, so their sum minus the bases is the combined running count
    # (fresh memory is costly in a short-lived process: no temporaries, no zero fills)
    comb = stack.offsets.sum(axis=0)
    comb -= comb[0]
    N = int(comb[-1])
    bnd = np.empty(2 * N, np.float64)
    slots = np.empty(4 * N, np.int32)
    nbnd = np.empty(P, np.int64)
    out_off = np.empty(P + 1, np.int64)
    out_off[0] = 0
    rows = P // stack.width if stack.width else 0
    kd.tidy_count(stack.offsets, stack.z, stack.zb, comb, stack.width, bnd, nbnd, slots, out_off[1:], 0, rows)
    np.cumsum(out_off, out=out_off)
    M = int(out_off[-1])
    ncol = stack.col.shape[1]
    out_z = np.empty(M, np.float32)
    out_zb = np.empty(M, np.float32)
    # slots accumulate in float64 and are rounded once: several merges into one slot must not
    # round in between (0.25 merged with 1 - 2**-24 rounds to exactly opaque in float32)
    out_col = np.empty((M, ncol), np.float64)
    filled = np.zeros(M, np.uint8)
    piece_rows = np.empty((max(stack.window.height, 1), ncol), np.float64)
    kd.tidy_fill(stack.offsets, stack.z, stack.zb, stack.col, comb, stack.width, bnd, nbnd, slots,
                 out_off, out_z, out_zb, out_col, filled, piece_rows, stack.data, 0, rows)
    out_col = out_col.astype(np.float32)
    for j in np.flatnonzero(stack.data):
        # a slot that no input with the channel reached (NaN also stands for an input's own NaN there)
        c = out_col[:, j]
        c[np.isnan(c)] = no_value(stack.extra_names[j - 4], stack.layers)
    return out_off, out_z, out_zb, out_col


def _cull(offsets, z, zb, col, width: int, threshold: float):
    kd = kernels("deep")

    P = offsets.size - 1
    counts = np.zeros(P, np.int64)
    kd.cull_count(offsets, col, float(threshold), width, counts)
    out_off = np.zeros(P + 1, np.int64)
    np.cumsum(counts, out=out_off[1:])
    M = int(out_off[-1])
    oz, ozb = np.empty(M, np.float32), np.empty(M, np.float32)
    ocol = np.empty((M, col.shape[1]), np.float32)
    kd.gather_samples(offsets, z, zb, col, out_off, width, oz, ozb, ocol)
    return out_off, oz, ozb, ocol


def _check_cull(cull):
    if cull is not None and not (0.0 < float(cull) <= 1.0):
        raise UsageError(f"--cull must be in (0, 1], not {cull}")


def tidy(deep: DeepLayer) -> DeepLayer:
    """Make every pixel tidy: split partial overlaps, merge coincident samples, sort by (Z, ZBack).

    >>> import numpy as np
    >>> from rgbaz.core.model import DeepLayer, Window
    >>> w = Window(0, 0, 0, 0)
    >>> d = DeepLayer(np.array([0, 2]), np.array([[0, 0, 0, .5], [1, 0, 0, 1]], np.float32),
    ...               np.array([2, 1], np.float32), np.array([2, 1], np.float32), w, w)
    >>> tidy(d).z.tolist()
    [1.0, 2.0]
    """
    stack = _Stack([deep])
    return _result(stack, *_tidy_stack(stack), tidy=True)


def merge(inputs, cull: float | None = None) -> DeepLayer:
    """Deep merge of deep and flat layers: concatenate every pixel's samples, then tidy.

    Flat layers join as one point sample per non-empty pixel.  The output
    covers the union of the data windows (display window of the first
    input).  Channels missing from an input are 0 (colour, extras); a
    missing ZBack is Z.  With ``cull`` (e.g. 0.999), samples behind the one
    at which accumulated alpha reaches ``cull`` are dropped.
    """
    _check_cull(cull)
    stack = _Stack([_as_deep(x) for x in inputs])
    off, z, zb, col = _tidy_stack(stack)
    if cull is not None:
        off, z, zb, col = _cull(off, z, zb, col, stack.width, cull)
    return _result(stack, off, z, zb, col, tidy=True)


# --------------------------------------------------------------------------- flatten

def _z_rule_code(z_rule: str) -> int:
    if z_rule not in Z_RULES:
        raise UsageError(f"unknown Z rule '{z_rule}' (choose from {', '.join(Z_RULES)})")
    return Z_RULES.index(z_rule)


def _flatten_tidy(deep: DeepLayer, col: np.ndarray, extra_names, z_rule: str, cull: float | None) -> Layer:
    kd = kernels("deep")

    code = _z_rule_code(z_rule)
    h, w = deep.shape
    P = h * w
    z, zb = _sanitised_depths(deep)
    out_col = np.empty((P, col.shape[1]), np.float32)  # the kernel writes every pixel
    out_z = np.empty(P, np.float32)
    acc = np.empty((max(h, 1), col.shape[1]), np.float64)
    kd.flatten_rows(deep.offsets, z, zb, col, code, 1.0 if cull is None else float(cull), w, out_col,
                    out_z, acc, 0, h if w else 0)
    types = {c: deep.channel_types.get(c, "float") for c in COLOUR}
    dtype = np.float16 if all(t == "half" for t in types.values()) else np.float32
    if dtype == np.float16:
        lost = beyond_half(out_col[:, :4])
        if lost:
            from ..core.messages import warn

            warn(f"flatten: {', '.join(COLOUR[k] for k in lost)} exceed the half range "
                 "(65504) in the result; written as float instead of inf")
            dtype = np.float32
            types = dict.fromkeys(COLOUR, "float")
    rgba = out_col[:, :4].reshape(h, w, 4).astype(dtype)
    zz = out_z.reshape(h, w)  # empty pixels already have Z = +inf
    extra = {name: out_col[:, 4 + j].reshape(h, w).copy() for j, name in enumerate(extra_names)}
    types["Z"] = "float"
    return Layer(rgba=rgba, z=zz, data_window=deep.data_window, display_window=deep.display_window,
                 extra=extra, channel_types=types, attributes=dict(deep.attributes or {}), name=deep.name)


HALF_MAX = 65504.0


def beyond_half(col: np.ndarray) -> list[int]:
    """Columns of a float ``(N, K)`` array holding finite values that half cannot (|x| > 65504).

    >>> beyond_half(np.array([[1.0, 7e4, np.inf, np.nan]], np.float32))
    [1]
    """
    if not col.size:
        return []
    hi, lo = np.fmax.reduce(col, axis=0), np.fmin.reduce(col, axis=0)  # NaN ignored
    out = []
    for k in np.flatnonzero((hi > HALF_MAX) | (lo < -HALF_MAX)).tolist():
        c = col[:, k]
        if np.any(np.isfinite(c) & (np.abs(c) > HALF_MAX)):
            out.append(k)
    return out


def flatten(deep: DeepLayer, z_rule: str = "front", cull: float | None = None) -> Layer:
    """Flatten a deep layer: tidy it (unless it is known to be tidy), then front-to-back ``over``.

    rgb = sum (1 - A_i) c_i, A = sum (1 - A_i) a_i with A_i the alpha
    accumulated in front of sample i; Z by ``z_rule`` (module docstring).
    Colour is half when the deep colour was half.
    """
    _z_rule_code(z_rule)
    _check_cull(cull)
    if not deep.tidy:
        deep = tidy(deep)
    names = list(deep.extra)
    col = deep.rgba if not names else np.concatenate(
        [deep.rgba] + [np.asarray(deep.extra[n], np.float32)[:, None] for n in names], axis=1)
    out = _flatten_tidy(deep, np.ascontiguousarray(col, np.float32), names, z_rule, cull)
    return data_from_front(out, names, _kinds([deep]), [deep.offsets], deep.z, deep.rgba[:, 3], deep.extra)


def merge_flatten(inputs, *, z_rule: str = "front", cull: float | None = None) -> Layer:
    """Merge deep and flat layers and flatten the result (what ``rgbaz comp`` does with deep inputs).

    Equivalent to ``flatten(merge(inputs), z_rule)``; with ``cull`` the
    compositing stops once accumulated alpha reaches it.
    """
    _z_rule_code(z_rule)
    _check_cull(cull)
    stack = _Stack([_as_deep(x) for x in inputs])
    front = (list(stack.offsets), stack.z.copy(), stack.col[:, 3].copy(),
             {n: stack.col[:, 4 + j].copy() for j, n in enumerate(stack.extra_names)}) if stack.extra_names else None
    off, z, zb, col = _tidy_stack(stack)
    merged = _result(stack, off, z, zb, col, tidy=True)
    out = _flatten_tidy(merged, col, stack.extra_names, z_rule, cull)
    if front is None:
        return out
    # a data channel comes from the front-most sample of the inputs that have it: one pass per set of
    # inputs (the samples of the others do not count)
    kinds = _kinds(stack.layers)
    groups: dict = {}
    for n in stack.extra_names:
        groups.setdefault(tuple(n in layer.extra for layer in stack.layers), []).append(n)
    offsets, z, alpha, values = front
    for have, names in groups.items():
        a = alpha
        if not all(have) and any(kinds.get(n) == DATA_KIND for n in names):
            a = alpha.copy()
            for k, h in enumerate(have):
                if not h:
                    a[offsets[k][0]:offsets[k][-1]] = 0
        out = data_from_front(out, names, kinds, offsets, z, a, values)
    return out


def _kinds(layers) -> dict:
    """The kinds of the inputs' extra channels (the first input that has one says), for flatten."""
    from .carry import kind_of

    names = {n for layer in layers for n in layer.extra}
    return {n: kind_of(n, layers) for n in names}


# --------------------------------------------------------------------------- file-level (the CLI's one call)

def read_inputs(specs, read_options=None) -> list:
    """Read ``FILE[:NAME]`` specs as deep or flat layers (flat ones need Z)."""
    opts = dict(read_options or {})
    layers = []
    for spec in specs:
        layer = read(spec, **opts)
        if isinstance(layer, Layer) and layer.z is None:
            raise InputError("has no Z channel, which a deep merge needs", spec)
        layers.append(layer)
    return layers


def merge_files(specs, *, cull: float | None = None, read_options=None, log=None) -> DeepLayer:
    """Read and deep-merge files (what ``rgbaz merge`` runs)."""
    _check_cull(cull)
    return merge_logged(read_inputs(specs, read_options), cull=cull, log=log)


def merge_logged(layers, *, cull: float | None = None, log=None) -> DeepLayer:
    """:func:`merge`, saying (``log``, the ``-v`` lines) how many samples went in and came out."""
    if log:
        n = sum(layer.total_samples if isinstance(layer, DeepLayer) else 0 for layer in layers)
        log(f"merge: {len(layers)} input(s), {n} deep samples")
    out = merge(layers, cull=cull)
    if log:
        log(f"merge: {out.total_samples} tidy samples over {out.data_window.width}x{out.data_window.height}")
    return out


def merge_views(specs, views=None, *, with_flat: bool = False, cull: float | None = None, read_options=None,
                log=None) -> tuple[list, list[str], list]:
    """The parts of ``rgbaz merge --views V1,V2 [--with-flat]``: ``(layers, part names, part views)``.

    Each view's inputs (:func:`rgbaz.io.view_spec`: ``%V``/``%v`` in a name,
    else ``FILE:VIEW`` when the file holds that view, else the file shared by
    every view) are merged apart into a part ``deep.V``; ``with_flat`` adds
    the flattened image (front Z) as a part ``flat.V`` beside each one.
    Without views there is one part, ``deep`` (and ``flat``).
    """
    from ..io import view_spec

    view_list = list(views or [])
    if len(set(view_list)) != len(view_list):
        raise UsageError(f"--views repeats a view: {','.join(view_list)}")
    layers, names, part_views = [], [], []
    for view in view_list or [None]:
        view_specs = [view_spec(s, view) for s in specs] if view else list(specs)
        if view and log:
            log(f"merge: view {view}: {' '.join(view_specs)}")
        deep = merge_files(view_specs, cull=cull, read_options=read_options, log=log)
        suffix = f".{view}" if view else ""
        layers.append(deep)
        names.append("deep" + suffix)
        part_views.append(view)
        if with_flat:
            layers.append(flatten(deep))
            names.append("flat" + suffix)
            part_views.append(view)
    return layers, names, part_views


def flatten_file(spec: str, *, z_rule: str = "front", cull: float | None = None, read_options=None,
                 log=None) -> Layer:
    """Read and flatten one file (what ``rgbaz flatten`` runs); a flat input passes through tidy unchanged."""
    _z_rule_code(z_rule)
    _check_cull(cull)
    (layer,) = read_inputs([spec], read_options)
    deep = _as_deep(layer)
    if log:
        log(f"flatten: {deep.total_samples} samples, {'tidy' if deep.tidy else 'tidying first'}, Z rule {z_rule}")
    return flatten(deep, z_rule=z_rule, cull=cull)
