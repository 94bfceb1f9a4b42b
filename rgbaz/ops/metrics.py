"""Image differences: what ``rgbaz diff`` measures, and what every accuracy claim is measured with.

For two flat images A and B and each selected channel, over the compared
pixels P (the union of the two data windows, or the pixels where a mask's
alpha > 0.5):

* ``rmse = sqrt(sum_P (a - b)^2 / n)`` and ``max_abs = max_P |a - b|``, in
  float64 (half inputs are converted exactly);
* ``psnr = 20 log10(peak / rmse)`` dB (``peak`` 1.0 by default; None when
  rmse is 0, and for the depth channels Z/ZBack where it means nothing);
* ``differing``: pixels where ``|a - b| > tolerance`` (default 0: any
  difference), plus the non-finite mismatches below;
* NaN, +inf and -inf counts of each input.

Non-finite values: a pixel where both values are NaN, or both the same
infinity, is *equal* (error 0, counted in n).  A pixel where only one is
finite, or the two are different non-finite values, is a **non-finite
mismatch**: it is counted in ``differing`` and in ``nonfinite_mismatch``
but left out of rmse/max_abs (its error is infinite); it is a pixel over any
``--fail``/``--warn`` limit, and ``--fail-rmse`` treats it as a failure.

Verdict (:class:`DiffLimits`, :func:`judge`): PASS, WARNING or FAILURE as
``idiff`` decides it, by default a FAILURE when any pixel differs by more than
1e-6 in any channel.

Windows: pixels outside an image's data window are empty (rgba 0, Z = +inf,
other channels 0), as everywhere in rgbaz, and ``read_layer`` gives Z = +inf
at empty pixels inside the window too (alpha 0 and rgb 0).  So Z at a pixel
empty in both images compares equal (both +inf); Z at a pixel empty in only
one is a non-finite mismatch (coverage differs).  Use ``--channels R,G,B,A``
to compare colour only.

Deep inputs are compared sample by sample by :mod:`rgbaz.ops.deepdiff`
(``rgbaz diff`` dispatches there), with a result of the same structure.

>>> a = np.array([[0.0, 1.0]]); b = np.array([[0.0, 0.5]])
>>> d = compare_channel(a, b)
>>> round(d["rmse"], 6), d["max_abs"], d["differing"]
(0.353553, 0.5, 1)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError, UsageError
from ..io import read_layer
from ..core.limits import check_union
from ..core.model import ALPHA_RGB, COLOUR, DEPTH, Layer, Window, pad_array


# --------------------------------------------------------------------------- one channel

def compare_channel(a: np.ndarray, b: np.ndarray, selected: np.ndarray | None = None, *,
                    tolerance: float = 0.0, peak: float | None = 1.0) -> dict:
    """Difference statistics of two same-shaped arrays (see the module docstring).

    ``selected`` is a boolean array of the same shape (None = all pixels).
    Returns a dict with ``compared, rmse, max_abs, psnr, differing,
    nonfinite_mismatch`` and the non-finite counts of each input
    (``a_nan, a_posinf, a_neginf, b_...``).  ``peak=None`` gives no PSNR.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: {a.shape} and {b.shape}")
    if selected is not None:
        a, b = a[selected], b[selected]
    a, b = a.ravel(), b.ravel()
    fa, fb = np.isfinite(a), np.isfinite(b)
    both_finite = fa & fb
    same_nonfinite = ~fa & ~fb & ((a == b) | (np.isnan(a) & np.isnan(b)))
    mismatch = ~both_finite & ~same_nonfinite
    err = np.abs(a[both_finite] - b[both_finite])
    n = int(np.count_nonzero(both_finite) + np.count_nonzero(same_nonfinite))
    rmse = math.sqrt(float(np.dot(err, err)) / n) if n else 0.0
    out = {
        "compared": n,
        "rmse": rmse,
        "max_abs": float(err.max()) if err.size else 0.0,
        "psnr": (20.0 * math.log10(peak / rmse)) if (peak and rmse > 0) else None,
        "differing": int(np.count_nonzero(err > tolerance) + np.count_nonzero(mismatch)),
        "nonfinite_mismatch": int(np.count_nonzero(mismatch)),
    }
    for label, v in (("a", a), ("b", b)):
        out[f"{label}_nan"] = int(np.count_nonzero(np.isnan(v)))
        out[f"{label}_posinf"] = int(np.count_nonzero(v == np.inf))
        out[f"{label}_neginf"] = int(np.count_nonzero(v == -np.inf))
    return out


def abs_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-pixel ``|a - b|`` by the rules of :func:`compare_channel`: 0 where both are NaN or the same
    infinity, +inf at a non-finite mismatch (only one finite, or two different non-finite values)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    fa, fb = np.isfinite(a), np.isfinite(b)
    same_nonfinite = ~fa & ~fb & ((a == b) | (np.isnan(a) & np.isnan(b)))
    with np.errstate(invalid="ignore"):
        err = np.abs(a - b)
    return np.where(fa & fb, err, np.where(same_nonfinite, 0.0, np.inf))


def differing_mask(a: np.ndarray, b: np.ndarray, tolerance: float = 0.0) -> np.ndarray:
    """Per-pixel True where ``a`` and ``b`` differ by the rules of :func:`compare_channel`."""
    return abs_error(a, b) > tolerance


# --------------------------------------------------------------------------- limits: PASS, WARNING, FAILURE

PASS, WARNING, FAILURE = "PASS", "WARNING", "FAILURE"


@dataclass(frozen=True)
class DiffLimits:
    """When a difference is a FAILURE or a WARNING, as ``idiff`` decides it (and its defaults).

    A pixel is *over* ``fail`` (``warn``) when any compared channel differs by more than that absolute
    amount (a non-finite mismatch is an infinite difference).  The result is a FAILURE when more than
    ``fail_percent`` % of the compared pixels are over ``fail``, or one difference exceeds
    ``hard_fail``, or (``fail_rmse``, the RMSE limit that ``--fail`` was before) a channel's RMSE
    exceeds ``fail_rmse`` or a channel has a non-finite mismatch, or the display windows differ;
    else a WARNING by the same rules with ``warn``, ``warn_percent`` and ``hard_warn``; else a PASS.

    >>> DiffLimits().fail, DiffLimits().hard_fail
    (1e-06, inf)
    """

    fail: float = 1e-6
    warn: float = 1e-6
    fail_percent: float = 0.0
    warn_percent: float = 0.0
    hard_fail: float = math.inf
    hard_warn: float = math.inf
    fail_rmse: float | None = None

    def __post_init__(self):
        for name in ("fail", "warn", "hard_fail", "hard_warn", "fail_rmse"):
            v = getattr(self, name)
            if v is not None and not v >= 0:  # NaN too: no difference would ever exceed it
                raise UsageError(f"--{name.replace('_', '-')} must be a number >= 0, got {v}")
        for name in ("fail_percent", "warn_percent"):
            v = getattr(self, name)
            if not 0 <= v <= 100:
                raise UsageError(f"--{name.replace('_', '-')} must be a percentage 0..100, got {v}")

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def judge(report: dict) -> tuple[str, str | None]:
    """``(status, reason)`` of a diff report: PASS, WARNING or FAILURE by its ``limits`` (the
    :meth:`DiffLimits.as_dict` it was measured with) and its counts: ``pixels``, ``pixels_over_fail``,
    ``pixels_over_warn``, ``display_windows_differ`` and per channel ``max_abs``, ``rmse``,
    ``nonfinite_mismatch``.  A pure function of the report, so any diff that fills these keys (flat,
    deep) is judged by the same rules; ``reason`` is None for a PASS.

    >>> r = dict(limits=DiffLimits(fail=0.1).as_dict(), pixels=4, pixels_over_fail=1, pixels_over_warn=3,
    ...          display_windows_differ=False, channels={"R": dict(max_abs=0.5, rmse=0.2, nonfinite_mismatch=0)})
    >>> judge(r)
    ('FAILURE', '1 of 4 pixels (25%) differ by more than --fail 0.1 (largest difference 0.5, channel R)')
    >>> judge(dict(r, limits=DiffLimits(fail=0.1, fail_percent=50).as_dict()))[0]
    'WARNING'
    """
    lim, n, chans = report["limits"], report["pixels"], report["channels"]
    largest = max(chans.items(), key=lambda kv: _largest(kv[1]), default=(None, {}))
    top = _largest(largest[1]) if largest[0] is not None else 0.0
    where = f" (largest difference {top:.6g}, channel {largest[0]})" if largest[0] is not None else ""
    if report.get("display_windows_differ"):
        return FAILURE, "display windows differ"
    for status, key in ((FAILURE, "fail"), (WARNING, "warn")):
        over = report[f"pixels_over_{key}"]
        if over > lim[f"{key}_percent"] / 100.0 * n:
            return status, (f"{over} of {n} pixels ({100.0 * over / n:.3g}%) differ by more than "
                            f"--{key} {lim[key]:g}" + (f" (allowed: {lim[f'{key}_percent']:g}%)"
                                                        if lim[f"{key}_percent"] else "") + where)
        if top > lim[f"hard_{key}"]:
            return status, (f"a difference of {top:.6g} (channel {largest[0]}) exceeds "
                            f"--hard-{key} {lim[f'hard_{key}']:g}")
        if key == "fail" and lim.get("fail_rmse") is not None:
            for name, c in chans.items():
                if c["nonfinite_mismatch"]:
                    return FAILURE, (f"channel {name}: {c['nonfinite_mismatch']} pixels finite in one image "
                                     "only (infinite error)")
                if c["rmse"] > lim["fail_rmse"]:
                    return FAILURE, f"channel {name}: RMSE {c['rmse']:.6g} exceeds --fail-rmse {lim['fail_rmse']:g}"
    return PASS, None


def _largest(c: dict) -> float:
    return math.inf if c.get("nonfinite_mismatch") else c.get("max_abs", 0.0)


# --------------------------------------------------------------------------- layers

def layer_channel(layer: Layer, name: str) -> np.ndarray | None:
    """Channel ``name`` of a flat layer as an ``(H, W)`` array (None if the layer has no such channel)."""
    if name in COLOUR:
        return layer.rgba[..., COLOUR.index(name)]
    if name == "Z":
        return layer.z
    if name == "ZBack":
        return layer.zback
    if name in ALPHA_RGB:
        return None if layer.alpha_rgb is None else layer.alpha_rgb[..., ALPHA_RGB.index(name)]
    return layer.extra.get(name)


def default_channels(a: Layer, b: Layer) -> list[str]:
    """R, G, B, A, then Z and ZBack when both images have them."""
    out = list(COLOUR)
    for c in DEPTH:
        if layer_channel(a, c) is not None and layer_channel(b, c) is not None:
            out.append(c)
    return out


def diff_layers(a: Layer, b: Layer, channels=None, *, mask: np.ndarray | None = None,
                mask_window: Window | None = None, tolerance: float = 0.0, peak: float = 1.0,
                limits: DiffLimits | None = None) -> dict:
    """Compare two flat layers channel by channel over the union of their data windows.

    ``limits`` (default: idiff's, :class:`DiffLimits`) are the thresholds whose counts the report
    carries (``pixels_over_fail``/``_warn``, per channel ``over_fail``/``over_warn``), its ``status``
    and ``reason`` being :func:`judge`'s.  ``mask`` (with ``mask_window``, the window its array covers) restricts
    the comparison to the pixels where it is > 0.5; mask pixels outside its
    window are 0 (not compared).  Returns a JSON-ready dict (see
    :func:`diff_files`).
    """
    if not tolerance >= 0:  # also NaN, which no difference would ever exceed
        raise UsageError(f"--tolerance must be a number >= 0, got {tolerance}")
    if not peak > 0:
        raise UsageError(f"--peak must be > 0, got {peak}")
    limits = limits if limits is not None else DiffLimits()
    chans = list(channels) if channels else default_channels(a, b)
    window = check_union([a.data_window, b.data_window], [a.name, b.name], bytes_per_pixel=32)
    selected = None
    if mask is not None:
        window = check_union([window, mask_window], [None, "--mask"], bytes_per_pixel=33)
        selected = pad_array(mask, mask_window, window, 0) > 0.5
    notes = []
    if a.display_window != b.display_window:
        notes.append("display windows differ")
    if not channels:
        for c in DEPTH:
            if (layer_channel(a, c) is None) != (layer_channel(b, c) is None):
                notes.append(f"{c} only in {'A' if layer_channel(a, c) is not None else 'B'}: not compared")
    per_channel = {}
    any_diff = np.zeros(window.shape, dtype=bool)
    over = {k: np.zeros(window.shape, dtype=bool) for k in ("fail", "warn")}
    for c in chans:
        arrays = []
        for layer in (a, b):
            arr = layer_channel(layer, c)
            if arr is None:
                raise InputError(f"has no channel '{c}' to compare", layer.name)
            fill = np.inf if c in DEPTH else 0.0
            arrays.append(np.asarray(pad_array(arr, layer.data_window, window, fill), np.float64))
        per_channel[c] = compare_channel(arrays[0], arrays[1], selected, tolerance=tolerance,
                                         peak=None if c in DEPTH else peak)
        err = abs_error(arrays[0], arrays[1])
        if selected is not None:
            err = np.where(selected, err, 0.0)
        any_diff |= err > tolerance
        for k, m in over.items():
            o = err > getattr(limits, k)
            per_channel[c][f"over_{k}"] = int(np.count_nonzero(o))
            m |= o
    pixels = int(window.width * window.height if selected is None else np.count_nonzero(selected))
    report = {
        "a": a.name, "b": b.name,
        "window": window.as_list(),
        "a_data_window": a.data_window.as_list(), "b_data_window": b.data_window.as_list(),
        "pixels": pixels,
        "channels": per_channel,
        "differing_pixels": int(np.count_nonzero(any_diff)),
        "max_rmse": max((v["rmse"] for v in per_channel.values()), default=0.0),
        "tolerance": tolerance, "peak": peak,
        "notes": notes,
        "display_windows_differ": a.display_window != b.display_window,
        "limits": limits.as_dict(),
        "pixels_over_fail": int(np.count_nonzero(over["fail"])),
        "pixels_over_warn": int(np.count_nonzero(over["warn"])),
    }
    report["status"], report["reason"] = judge(report)
    return report


def diff_files(spec_a: str, spec_b: str, channels=None, *, mask: str | None = None,
               mask_channel: str = "A", tolerance: float = 0.0, peak: float = 1.0,
               zero_is_inf: bool = False, unpremultiplied: bool = False,
               limits: DiffLimits | None = None) -> dict:
    """Read two flat images (``FILE[:NAME]``) and compare them; see the module docstring.

    ``channels`` are canonical names (``R G B A Z ZBack AR AG AB``) or other
    channel names of the files (read as extra channels).  ``mask`` is an
    image whose ``mask_channel`` (default A) > 0.5 selects the pixels compared.
    The result adds ``mask`` (the mask's name or None) to :func:`diff_layers`'.
    """
    canonical = set(COLOUR + DEPTH + ALPHA_RGB)
    chans = None
    if channels:
        chans = []
        for c in channels:
            c = c.strip()
            if not c:
                continue
            if c in chans:
                raise UsageError(f"channel '{c}' given twice in --channels")
            chans.append(c)
        if not chans:
            raise UsageError("--channels is empty")
    extra = tuple(c for c in chans or () if c not in canonical)
    opts = dict(zero_is_inf=zero_is_inf, unpremultiplied=unpremultiplied, extra=extra)
    a = read_layer(spec_a, **opts)
    b = read_layer(spec_b, **opts)
    mask_arr = mask_window = None
    if mask is not None:
        m = read_layer(mask, extra=(mask_channel,), colour=False)
        mask_arr, mask_window = m.extra[mask_channel], m.data_window
    result = diff_layers(a, b, chans, mask=mask_arr, mask_window=mask_window,
                         tolerance=tolerance, peak=peak, limits=limits)
    result["mask"] = mask
    return result


def json_ready(result: dict) -> dict:
    """``result`` with every non-finite float replaced by None (strict JSON)."""
    def fix(v):
        if isinstance(v, dict):
            return {k: fix(x) for k, x in v.items()}
        if isinstance(v, list):
            return [fix(x) for x in v]
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v
    return fix(result)


def format_text(result: dict) -> str:
    """A table of the per-channel results, for people."""
    w = result["window"]
    lines = [f"A: {result['a']}", f"B: {result['b']}"]
    where = f"window ({w[0]},{w[1]})-({w[2]},{w[3]})"
    if result.get("mask"):
        where += f", mask {result['mask']}"
    lines.append(f"{where}: {result['pixels']} pixels compared")
    lines.append(f"{'channel':<10} {'rmse':>12} {'max_abs':>12} {'psnr':>9} {'differing':>10} "
                 f"{'nonfinite':>10} {'A nan/inf':>10} {'B nan/inf':>10}")
    for name, c in result["channels"].items():
        psnr = "-" if c["psnr"] is None else f"{c['psnr']:.2f}"
        na = f"{c['a_nan']}/{c['a_posinf'] + c['a_neginf']}"
        nb = f"{c['b_nan']}/{c['b_posinf'] + c['b_neginf']}"
        lines.append(f"{name:<10} {c['rmse']:>12.6g} {c['max_abs']:>12.6g} {psnr:>9} {c['differing']:>10} "
                     f"{c['nonfinite_mismatch']:>10} {na:>10} {nb:>10}")
    lines.append(f"pixels differing in any channel: {result['differing_pixels']}")
    for n in result["notes"]:
        lines.append(f"note: {n}")
    if "status" in result:  # idiff's last lines: the counts over the limits, then the verdict
        lim, n = result["limits"], max(result["pixels"], 1)
        for k in ("warn", "fail"):
            over = result[f"pixels_over_{k}"]
            lines.append(f"pixels over --{k} {lim[k]:g}: {over} ({100.0 * over / n:.3g}%)")
        lines.append(result["status"] + (f": {result['reason']}" if result["reason"] else ""))
    return "\n".join(lines)
