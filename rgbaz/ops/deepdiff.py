"""``rgbaz diff`` of deep images: sample by sample, samples matched in depth order.

Over the union of the two data windows, each pixel's samples are ordered
by (Z, ZBack) (stably: file order among equal depths; NaN Z last) and the
k-th sample of A is compared with the k-th of B.  A pixel where one image
has more samples than the other compares its extra samples with an *empty
sample* (colour and alpha 0, Z and ZBack +inf): a colour difference counts
in the channel's RMSE and max, and the depth is a non-finite mismatch, so
that a pixel with no samples and one with a sample always differ, in both
orders (OpenImageIO's deep-nosamples / deep-onesample regression pair), and
``--fail`` fails on it.

The result has the flat diff's structure (:func:`rgbaz.ops.metrics.diff_layers`):
per channel ``compared`` (sample pairs), ``rmse``, ``max_abs``, ``psnr``,
``differing`` (pixels where the channel differs in some sample, or the
sample counts differ), ``nonfinite_mismatch`` (sample pairs) and the
non-finite counts; ``differing_pixels`` over all channels.  It adds
``deep`` (sample totals, matched and unmatched samples, pixels whose sample
counts differ, ``differing_samples`` per channel) and ``flattened``: the
flat diff of the two flattened images (front Z).  A flat input (with Z)
joins as one sample per non-empty pixel, as in ``merge``.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import InputError, UsageError
from ..core.limits import check_union
from ..core.model import COLOUR, DeepLayer, Layer
from .deep import _as_deep, _padded_offsets, flatten
from .metrics import DiffLimits, abs_error, compare_channel, diff_files, diff_layers, judge

DEEP_DEPTH = ("Z", "ZBack")


def _values(d: DeepLayer, name: str) -> np.ndarray | None:
    if name in COLOUR:
        return d.rgba[:, COLOUR.index(name)]
    if name == "Z":
        return d.z
    if name == "ZBack":
        return d.zback if d.has_zback else None
    return d.extra.get(name)


def _order(d: DeepLayer, window) -> tuple[np.ndarray, np.ndarray]:
    """(offsets of ``d`` on ``window``, sample indices sorted per pixel by (Z, ZBack), file order in ties)."""
    off = np.empty(window.width * window.height + 1, np.int64)
    _padded_offsets(d, window, 0, off)
    n = d.total_samples
    pixel = np.repeat(np.arange(d.offsets.size - 1), np.diff(d.offsets))
    z = np.where(np.isnan(d.z), np.inf, d.z)
    zb = np.where(np.isnan(d.zback), np.inf, d.zback) if d.zback is not None else z
    order = np.lexsort((np.arange(n), zb, z, pixel)) if n else np.zeros(0, np.int64)
    return off, order


def _runs(starts: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pixel of each element, index of each element) of the runs ``starts[p] .. starts[p] + lengths[p]``."""
    pix = np.repeat(np.arange(lengths.size), lengths)
    first = np.cumsum(lengths) - lengths
    return pix, np.repeat(starts, lengths) + (np.arange(int(lengths.sum())) - np.repeat(first, lengths))


def diff_deep(a, b, channels=None, *, tolerance: float = 0.0, peak: float = 1.0,
              limits: DiffLimits | None = None) -> dict:
    """Compare two deep (or flat with Z) layers sample by sample (module docstring).  ``limits``
    judge it as the flat diff is (:func:`rgbaz.ops.metrics.judge`): a pixel is over ``fail``
    (``warn``) where a sample pair differs by more, or where the sample counts differ."""
    limits = limits if limits is not None else DiffLimits()
    if not tolerance >= 0:
        raise UsageError(f"--tolerance must be a number >= 0, got {tolerance}")
    if not peak > 0:
        raise UsageError(f"--peak must be > 0, got {peak}")
    da, db = _as_deep(a), _as_deep(b)
    window = check_union([da.data_window, db.data_window], [da.name, db.name], bytes_per_pixel=40)
    P = window.width * window.height
    chans = list(channels) if channels else list(COLOUR) + ["Z"] + (["ZBack"] if da.has_zback and db.has_zback else [])
    off_a, ord_a = _order(da, window)
    off_b, ord_b = _order(db, window)
    ca, cb = np.diff(off_a), np.diff(off_b)
    m = np.minimum(ca, cb)
    pix_m, ia = _runs(off_a[:-1], m)
    _, ib = _runs(off_b[:-1], m)
    pix_ua, ua = _runs(off_a[:-1] + m, ca - m)  # A's samples without a partner in B
    pix_ub, ub = _runs(off_b[:-1] + m, cb - m)
    pix = np.concatenate([pix_m, pix_ua, pix_ub])
    counts_differ = ca != cb
    per_channel, differing_samples = {}, {}
    any_diff = counts_differ.copy()
    over = {k: counts_differ.copy() for k in ("fail", "warn")}
    for c in chans:
        va, vb = _values(da, c), _values(db, c)
        for v, layer in ((va, da), (vb, db)):
            if v is None:
                raise InputError(f"has no channel '{c}' to compare", layer.name or None)
        empty = np.inf if c in DEEP_DEPTH else 0.0
        x = np.concatenate([va[ord_a[ia]], va[ord_a[ua]], np.full(ub.size, empty)]).astype(np.float64)
        y = np.concatenate([vb[ord_b[ib]], np.full(ua.size, empty), vb[ord_b[ub]]]).astype(np.float64)
        stats = compare_channel(x, y, tolerance=tolerance, peak=None if c in DEEP_DEPTH else peak)
        err = abs_error(x, y)
        d = err > tolerance
        for k, mask in over.items():
            o = err > getattr(limits, k)
            stats[f"over_{k}"] = int(np.count_nonzero(o))
            mask[pix[o]] = True
        px = np.zeros(P, bool)
        px[pix[d]] = True
        px |= counts_differ
        any_diff |= px
        differing_samples[c] = int(np.count_nonzero(d))
        stats["differing"] = int(np.count_nonzero(px))
        per_channel[c] = stats
    notes = []
    if da.display_window != db.display_window:
        notes.append("display windows differ")
    n_counts = int(np.count_nonzero(counts_differ))
    notes.append(f"deep: {da.total_samples} and {db.total_samples} samples, {int(m.sum())} matched in depth order, "
                 f"{n_counts} pixels with different sample counts")
    fa, fb = flatten(da), flatten(db)
    flat_chans = [c for c in chans if c in COLOUR or c == "Z"]
    flattened = diff_layers(fa, fb, flat_chans, tolerance=tolerance, peak=peak, limits=limits)
    notes.append("flattened: " + ", ".join(
        f"{k} rmse {v['rmse']:.6g} max {v['max_abs']:.6g}"
        + (f" ({v['nonfinite_mismatch']} finite in one only)" if v["nonfinite_mismatch"] else "")
        for k, v in flattened["channels"].items())
                 + f"; {flattened['differing_pixels']} pixels differ")
    report = {
        "a": da.name, "b": db.name,
        "window": window.as_list(),
        "a_data_window": da.data_window.as_list(), "b_data_window": db.data_window.as_list(),
        "pixels": P,
        "channels": per_channel,
        "differing_pixels": int(np.count_nonzero(any_diff)),
        "max_rmse": max((v["rmse"] for v in per_channel.values()), default=0.0),
        "tolerance": tolerance, "peak": peak,
        "notes": notes,
        "deep": {"a_samples": da.total_samples, "b_samples": db.total_samples, "matched": int(m.sum()),
                 "a_unmatched": int(ua.size), "b_unmatched": int(ub.size),
                 "count_differing_pixels": n_counts, "differing_samples": differing_samples},
        "flattened": flattened,
        "display_windows_differ": da.display_window != db.display_window,
        "limits": limits.as_dict(),
        "pixels_over_fail": int(np.count_nonzero(over["fail"])),
        "pixels_over_warn": int(np.count_nonzero(over["warn"])),
    }
    report["status"], report["reason"] = judge(report)
    return report


def diff_inputs(spec_a: str, spec_b: str, channels=None, *, mask: str | None = None, mask_channel: str = "A",
                tolerance: float = 0.0, peak: float = 1.0, zero_is_inf: bool = False,
                unpremultiplied: bool = False, limits: DiffLimits | None = None) -> dict:
    """What ``rgbaz diff`` compares: two flat images (:func:`rgbaz.ops.metrics.diff_files`), or, when
    either is deep, the two sample by sample (:func:`diff_deep`; ``--mask`` is for flat images)."""
    from ..io import read
    from ..io.deep import is_deep

    if not (is_deep(spec_a) or is_deep(spec_b)):
        return diff_files(spec_a, spec_b, channels, mask=mask, mask_channel=mask_channel, tolerance=tolerance,
                          peak=peak, zero_is_inf=zero_is_inf, unpremultiplied=unpremultiplied, limits=limits)
    if mask is not None:
        raise UsageError("--mask selects pixels of flat images; deep images are compared sample by sample")
    chans = [c.strip() for c in channels if c.strip()] if channels else None
    extra = tuple(c for c in chans or () if c not in COLOUR + DEEP_DEPTH)
    layers = []
    for spec in (spec_a, spec_b):
        layer = read(spec, zero_is_inf=zero_is_inf, unpremultiplied=unpremultiplied, extra=extra)
        if isinstance(layer, Layer) and layer.z is None:
            raise InputError("is flat and has no Z channel: it cannot be compared with a deep image", spec)
        layers.append(layer)
    result = diff_deep(layers[0], layers[1], chans, tolerance=tolerance, peak=peak, limits=limits)
    result["mask"] = None
    return result


__all__ = ["diff_deep", "diff_inputs"]
