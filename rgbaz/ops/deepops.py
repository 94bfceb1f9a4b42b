"""Deep holdout, frontier holdout, deepen and recolor (docs/deep.md, "Deep operations").

**Holdout** (Nuke's DeepHoldout), ``holdout(A, [B...])``: A and the
holdouts are tidied together (:func:`rgbaz.ops.deep.merge`'s splits and
merges), and each piece i of A gets the share of the merged pixel that is
A's: at transmittance ``T_i`` (everything, A and B, in front of it) it
contributes ``T_i s_i`` colour and ``T_i σ_i`` alpha, where ``s_i``/``σ_i``
are A's part of the merged slot by OpenEXR's merge rule (the whole piece
when nothing coincides with it; ``c_A v_A w`` and ``a_m u_A / Σu`` when
samples of B coincide, ``u = -log(1 - a)``).  A sample is thus multiplied
by B's transmittance in front of it.  So that flattening the deep output
gives exactly these contributions, output sample i has alpha ``T_i σ_i /
P_i`` and colour ``T_i s_i / P_i`` with ``P_i = 1 - Σ_{j<i} T_j σ_j`` (the
part of the pixel A's earlier output samples leave uncovered; ``P_i >=
T_i``, so alphas stay <= 1).  Hence

    flatten(holdout(A, B)) + flatten(holdout(B, A)) = flatten(merge(A, B)).

**Frontier** (``oiiotool --deepholdout``): B's opaque depth per pixel is
the back of its first sample (stored order) with alpha >= 1 (+inf if none);
A keeps its samples up to the first that starts behind it, a sample
straddling it keeps its front part (the volumetric split).

**Deepen** (``oiiotool --deepen``): a flat pixel becomes one sample when a
colour channel is non-zero or (the image having Z) ``0 != Z < 1e30``;
its Z is the image's, or ``z`` where it has none; ``thickness`` gives
``ZBack = Z + thickness``.

**Recolor** (Nuke's DeepRecolor), ``recolor(D, F)``: tidy sample i of D
with transmittance ``T_i`` in front has the share ``w_i = T_i a_i / A`` of
the flattened alpha ``A`` (``1/n`` each when ``A = 0``).  It gets colour
``F_rgb w_i / P_i`` and alpha ``g w_i / P_i`` with ``g = A`` (alphas
unchanged, ``P_i = T_i``: colour ``F_rgb a_i / A``) or, with
``target_alpha``, ``g = F_a`` (``P_i = 1 - g Σ_{j<i} w_j``).  Flattening
the result gives ``F_rgb`` and alpha ``g``.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..core.errors import InputError, UsageError
from ..core.model import COLOUR, DeepLayer, Layer, pad_array
from ..kernels.aot import kernels
from .deep import _as_deep, _padded_offsets, _sanitised_depths, _Stack, _tidy_stack, flatten, read_inputs, tidy


def _rows(stack_or_window) -> tuple[int, int]:
    w = stack_or_window.width
    return w, (stack_or_window.height if w else 0)


def _columns(d: DeepLayer) -> tuple[list, np.ndarray]:
    names = list(d.extra)
    col = d.rgba if not names else np.concatenate(
        [d.rgba] + [np.asarray(d.extra[n], np.float32)[:, None] for n in names], axis=1)
    return names, np.ascontiguousarray(col, np.float32)


def _with_columns(template: DeepLayer, offsets, z, zb, col, names, window, tidy_: bool) -> DeepLayer:
    extra = {n: np.ascontiguousarray(col[:, 4 + j]) for j, n in enumerate(names)}
    return dataclasses.replace(template, offsets=offsets, rgba=np.ascontiguousarray(col[:, :4]), z=z, zback=zb,
                               data_window=window, extra=extra, tidy=tidy_)


# --------------------------------------------------------------------------- holdout

def _holdouts(holdouts) -> list[DeepLayer]:
    out = [_as_deep(b) for b in holdouts]
    if not out:
        raise UsageError("holdout needs at least one holdout image after the held-out one")
    return out


def holdout(a, holdouts, *, flat: bool = False):
    """Deep ``a`` held out by the deep or flat (with Z) layers ``holdouts`` (module docstring).

    Returns a tidy :class:`DeepLayer` covering the union of the windows (A
    split at the holdouts' sample boundaries), or with ``flat`` its
    flattened :class:`Layer`.
    """
    kd = kernels("deepops")

    a = _as_deep(a)
    bs = _holdouts(holdouts)
    names = list(a.extra)
    ncol = 4 + len(names)
    share, present = ncol, ncol + 1
    # A's columns, then A's alpha as a colour (its share of a merged alpha) and a presence marker;
    # the holdouts' colour is zeroed so that each merged slot holds A's part of it only
    a_in = dataclasses.replace(a, extra={**{n: a.extra[n] for n in names}, "\0share": a.rgba[:, 3],
                                         "\0present": np.ones(a.total_samples, np.float32)})
    b_in = []
    for b in bs:
        rgba = np.zeros_like(np.asarray(b.rgba, np.float32))
        rgba[:, 3] = b.rgba[:, 3]
        b_in.append(dataclasses.replace(b, rgba=rgba, extra={}))
    stack = _Stack([a_in] + b_in)
    m_off, m_z, m_zb, m_col = _tidy_stack(stack)
    width, rows = _rows(stack.window)
    P = stack.pixels
    counts = np.empty(P, np.int64)
    kd.holdout_count(m_off, m_col, present, width, counts, 0, rows)
    off = np.zeros(P + 1, np.int64)
    np.cumsum(counts, out=off[1:])
    M = int(off[-1])
    oz, ozb = np.empty(M, np.float32), np.empty(M, np.float32)
    ocol = np.empty((M, ncol), np.float32)
    kd.holdout_rows(m_off, m_z, m_zb, m_col, share, width, off, oz, ozb, ocol, 0, rows)
    template = dataclasses.replace(a, display_window=a.display_window, name=a.name or "holdout")
    out = _with_columns(template, off, oz, ozb, ocol, names, stack.window, True)
    out = dataclasses.replace(out, has_zback=a.has_zback or any(b.has_zback for b in bs))
    return flatten(out) if flat else out


def _opaque_z(b: DeepLayer, window) -> np.ndarray:
    """B's opaque depth per pixel of ``window`` (+inf where B never becomes opaque or is absent)."""
    kd = kernels("deepops")

    _, zb = _sanitised_depths(b)
    col = np.ascontiguousarray(b.rgba, np.float32)
    h, w = b.shape
    t = np.empty(h * w, np.float32)
    kd.opaque_z_rows(b.offsets, zb, col, w, t, 0, h if w else 0)
    return pad_array(t.reshape(h, w), b.data_window, window, np.inf)


def holdout_frontier(a, holdouts, *, flat: bool = False):
    """oiiotool's ``--deepholdout`` rule (module docstring); several holdouts: the nearest frontier."""
    kd = kernels("deepops")
    from ..core.limits import check_union

    a = _as_deep(a)
    bs = _holdouts(holdouts)
    window = check_union([a.data_window] + [b.data_window for b in bs], [a.name] + [b.name for b in bs],
                         bytes_per_pixel=16)
    thresh = np.full(window.shape, np.inf, np.float32)
    for b in bs:
        np.minimum(thresh, _opaque_z(b, window), out=thresh)
    src_off = np.empty(window.width * window.height + 1, np.int64)
    _padded_offsets(a, window, 0, src_off)
    z, zb = _sanitised_depths(a)
    names, col = _columns(a)
    width, rows = _rows(window)
    t = np.ascontiguousarray(thresh.reshape(-1))
    counts = np.empty(window.width * window.height, np.int64)
    kd.frontier_count(src_off, z, zb, t, width, counts, 0, rows)
    off = np.zeros(counts.size + 1, np.int64)
    np.cumsum(counts, out=off[1:])
    M = int(off[-1])
    oz, ozb = np.empty(M, np.float32), np.empty(M, np.float32)
    ocol = np.empty((M, col.shape[1]), np.float32)
    kd.frontier_fill(src_off, z, zb, col, t, width, off, oz, ozb, ocol, 0, rows)
    out = _with_columns(a, off, oz, ozb, ocol, names, window, False)
    return flatten(out) if flat else out


def holdout_files(spec_a: str, specs_b, *, frontier: bool = False, flat: bool = False, read_options=None,
                  log=None):
    """Read and hold out (what ``rgbaz holdout`` runs)."""
    layers = read_inputs([spec_a, *specs_b], read_options)
    return holdout_layers(layers[0], layers[1:], frontier=frontier, flat=flat, log=log)


def holdout_layers(a, bs, *, frontier: bool = False, flat: bool = False, log=None):
    """:func:`holdout` or :func:`holdout_frontier` of read layers, saying (``log``) what went in and out."""
    a = _as_deep(a)  # a flat layer with Z holds one point sample per non-empty pixel (as in merge)
    out = (holdout_frontier if frontier else holdout)(a, bs, flat=flat)
    if log:
        n = out.total_samples if isinstance(out, DeepLayer) else None
        log(f"holdout{' (frontier)' if frontier else ''}: {a.total_samples} samples held out by {len(bs)} "
            f"layer(s)" + (f", {n} samples out" if n is not None else ", flattened"))
    return out


# --------------------------------------------------------------------------- deepen

def deepen(layer: Layer, *, z: float = 1.0, thickness: float | None = None, raw_z: np.ndarray | None = None
           ) -> DeepLayer:
    """A flat layer as a deep one by oiiotool's ``--deepen`` rule (module docstring).

    ``raw_z`` is the stored Z (the reader gives Z = +inf at empty pixels,
    which oiiotool's rule must not see); default ``layer.z``.
    """
    if thickness is not None and not (thickness >= 0):
        raise UsageError(f"--thickness must be >= 0, not {thickness}")
    h, w = layer.shape
    rgba = np.asarray(layer.rgba, np.float32).reshape(h * w, 4)
    keep = np.any(rgba != 0, axis=1)  # NaN != 0: a NaN pixel gets a sample, as in oiiotool
    for v in (layer.extra or {}).values():
        keep |= np.asarray(v, np.float32).reshape(h * w) != 0
    zsrc = raw_z if raw_z is not None else layer.z
    if zsrc is not None:
        zf = np.asarray(zsrc, np.float32).reshape(h * w)
        keep |= (zf != 0) & (zf < 1e30)
        if layer.zback is not None:
            zbf = np.asarray(layer.zback, np.float32).reshape(h * w)
            keep |= (zbf != 0) & (zbf < 1e30)
        zs = zf[keep]
    else:
        zs = np.full(int(keep.sum()), z, np.float32)
    offsets = np.zeros(h * w + 1, np.int64)
    np.cumsum(keep, out=offsets[1:])
    zs = np.ascontiguousarray(zs, np.float32)
    if thickness is not None:
        zb = (zs + np.float32(thickness)).astype(np.float32)
    elif layer.zback is not None and zsrc is not None:
        zb = np.asarray(layer.zback, np.float32).reshape(h * w)[keep]
    else:
        zb = zs.copy()
    extra = {k: np.asarray(v, np.float32).reshape(h * w)[keep] for k, v in (layer.extra or {}).items()}
    types = {c: layer.channel_types.get(c, "float") for c in COLOUR}
    types["Z"] = "float"
    has_zback = thickness is not None or layer.zback is not None
    if has_zback:
        types["ZBack"] = "float"
    return DeepLayer(offsets=offsets, rgba=np.ascontiguousarray(rgba[keep]), z=zs, zback=np.ascontiguousarray(zb),
                     data_window=layer.data_window, display_window=layer.display_window, has_zback=has_zback,
                     extra=extra, channel_types=types, attributes=dict(layer.attributes or {}),
                     name=layer.name, tidy=False)


def deepen_file(spec: str, *, z: float = 1.0, thickness: float | None = None, read_options=None, log=None
                ) -> DeepLayer:
    """Read a flat image and deepen it (what ``rgbaz deepen`` runs)."""
    from ..io import read_layer

    ro = dict(read_options or {})
    layer = read_layer(spec, **ro)
    raw_z = None
    if layer.z is not None and np.isinf(layer.z).any():
        # empty pixels read as Z = +inf; the rule looks at the stored Z there
        raw_z = read_layer(spec, colour=False, **{k: v for k, v in ro.items() if k != "unpremultiplied"}).z
    out = deepen(layer, z=z, thickness=thickness, raw_z=raw_z)
    if log:
        log(f"deepen: {out.total_samples} samples over {out.data_window.width}x{out.data_window.height}"
            + ("" if layer.z is not None else f" at Z = {z:g} (no Z channel)"))
    return out


# --------------------------------------------------------------------------- recolor

def recolor(deep: DeepLayer, flat: Layer, *, target_alpha: bool = False) -> DeepLayer:
    """Deep opacity, flat colour (module docstring): a tidy deep layer whose flattened RGB is ``flat``'s
    (and whose flattened alpha is ``flat``'s with ``target_alpha``) wherever ``deep`` has samples."""
    kd = kernels("deepops")

    if not isinstance(deep, DeepLayer):
        raise InputError("is flat; recolor takes a deep image first, then the flat colour", getattr(deep, "name", None))
    if isinstance(flat, DeepLayer):
        raise InputError("is deep; recolor's second input is the flat colour (flatten it first)", flat.name or None)
    d = deep if deep.tidy else tidy(deep)
    names, col = _columns(d)
    h, w = d.shape
    f = pad_array(np.asarray(flat.rgba, np.float32), flat.data_window, d.data_window, 0.0)
    f = np.ascontiguousarray(f.reshape(h * w, 4), np.float32)
    out = col.copy()
    kd.recolor_rows(d.offsets, col, f, bool(target_alpha), 3, w, out, 0, h if w else 0)
    types = dict(d.channel_types)
    for c in COLOUR:
        if flat.channel_types.get(c, "half") == "float":
            types[c] = "float"
    res = _with_columns(d, d.offsets, d.z, d.zback, out, names, d.data_window, True)
    return dataclasses.replace(res, channel_types=types)


def lost_colour(deep: DeepLayer, flat: Layer) -> int:
    """Pixels where ``flat`` has colour but ``deep`` no sample to carry it (recolor cannot keep it)."""
    h, w = deep.shape
    f = pad_array(np.asarray(flat.rgba, np.float32), flat.data_window, deep.data_window, 0.0)
    empty = np.diff(deep.offsets).reshape(h, w) == 0
    return int(np.count_nonzero(np.any(f != 0, axis=-1) & empty))


def recolor_files(spec_deep: str, spec_flat: str, *, target_alpha: bool = False, read_options=None, log=None,
                  warn=None) -> DeepLayer:
    """Read and recolor (what ``rgbaz recolor`` runs)."""
    from ..io import read, read_layer

    ro = dict(read_options or {})
    deep = read(spec_deep, **ro)
    flat = read_layer(spec_flat, **ro)
    out = recolor(deep, flat, target_alpha=target_alpha)
    lost = lost_colour(out, flat)
    if lost and warn:
        warn(f"recolor: {lost} pixel(s) of {spec_flat} have colour where {spec_deep} has no sample; "
             "their colour is lost")
    if log:
        log(f"recolor: {out.total_samples} samples{', alpha targeted' if target_alpha else ''}")
    return out


__all__ = ["holdout", "holdout_frontier", "holdout_files", "holdout_layers", "deepen", "deepen_file", "recolor",
           "recolor_files"]
