"""Slow, obviously-correct references for deep tidy / merge / flatten.

Written straight from "Interpreting OpenEXR Deep Pixels" (openexr.com):
samples are Python tuples, arithmetic is float64, and tidying follows the
document's three steps literally (split partial overlaps one split at a
time until there are none; merge perfectly overlapping pairs; sort).  The
kernels in rgbaz.kernels.deep do the same with boundaries and slots.
"""
from __future__ import annotations

import math

import numpy as np

FLT_MIN = 1.1754943508222875e-38
DBL_MAX = 1.7976931348623157e308


def clamp01(a):
    return min(max(a, 0.0), 1.0)


def split_volume(a, c, zf, zb, z):
    """OpenEXR splitVolumeSample: (af, cf, ab, cb) of the parts in front of / behind z."""
    a = clamp01(a)
    if a == 1.0:
        return 1.0, c, 1.0, c
    xf = (z - zf) / (zb - zf)
    xb = (zb - z) / (zb - zf)
    if a > FLT_MIN:
        af = -math.expm1(xf * math.log1p(-a))
        ab = -math.expm1(xb * math.log1p(-a))
        return af, (af / a) * c, ab, (ab / a) * c
    return a * xf, c * xf, a * xb, c * xb


def merge_pair(a1, c1, a2, c2):
    """OpenEXR mergeOverlappingSamples: (am, cm)."""
    a1, a2 = clamp01(a1), clamp01(a2)
    # exactly opaque when either is (a1 + a2 - a1 a2 can round to 1 - ulp)
    am = 1.0 if (a1 == 1 or a2 == 1) else a1 + a2 - a1 * a2
    if a1 == 1 and a2 == 1:
        return am, (c1 + c2) / 2
    if a1 == 1:
        return am, c1
    if a2 == 1:
        return am, c2
    u1 = -math.log1p(-a1)
    v1 = u1 / a1 if u1 < a1 * DBL_MAX else 1.0
    u2 = -math.log1p(-a2)
    v2 = u2 / a2 if u2 < a2 * DBL_MAX else 1.0
    u = u1 + u2
    w = am / u if (u > 1 or am < u * DBL_MAX) else 1.0
    return am, (c1 * v1 + c2 * v2) * w


# A sample is (z, zb, [c0, c1, ...], a): colours premultiplied, zb <= z means a point.

def fraction(a, c, x):
    """Alpha and colour of the depth fraction x of a volume sample (what split_volume does per part)."""
    a = clamp01(a)
    if a == 1.0:
        return 1.0, c
    if a > FLT_MIN:
        ap = -math.expm1(x * math.log1p(-a))
        return ap, (ap / a) * c
    return a * x, c * x


def _split_sample(s, at):
    z, zb, cols, a = s
    if math.isinf(zb - z):
        # an infinitely long sample: the part of infinite length keeps everything (rgbaz's rule)
        xf = 1.0 if math.isinf(at - z) else 0.0
        xb = 1.0 - xf
        front = [fraction(a, c, xf) for c in cols]
        back = [fraction(a, c, xb) for c in cols]
        return ((z, at, [c for _, c in front], fraction(a, 0.0, xf)[0]),
                (at, zb, [c for _, c in back], fraction(a, 0.0, xb)[0]))
    front, back = [], []
    af = ab = a
    for c in cols:
        af, cf, ab, cb = split_volume(a, c, z, zb, at)
        front.append(cf)
        back.append(cb)
    return (z, at, front, af), (at, zb, back, ab)


def _is_volume(s):
    return s[1] > s[0]


def split_overlaps(samples, split):
    """Split partially overlapping samples (``split(sample, at)`` -> the two parts), one split at a
    time, until there are none."""
    samples = list(samples)
    changed = True
    while changed:
        changed = False
        for j in range(len(samples)):
            sj = samples[j]
            if not _is_volume(sj):
                continue
            for i in range(len(samples)):
                if i == j:
                    continue
                si = samples[i]
                at = None
                if sj[0] < si[0] < sj[1]:
                    at = si[0]
                elif _is_volume(si) and sj[0] < si[1] < sj[1]:
                    at = si[1]
                if at is not None:
                    samples[j:j + 1] = list(split(sj, at))
                    changed = True
                    break
            if changed:
                break
    return samples


def tidy_pixel(samples):
    """The document's "Making an Image Tidy", one step at a time."""
    samples = [(float(z), float(max(zb, z)), [float(c) for c in cols], float(a)) for z, zb, cols, a in samples]
    # 1. split partially overlapping samples until there are none
    samples = split_overlaps(samples, _split_sample)
    # 2. merge perfectly overlapping samples, earlier ones absorbing later ones
    out = []
    for s in samples:
        for k, o in enumerate(out):
            if o[0] == s[0] and o[1] == s[1]:
                cols = []
                am = o[3]
                for c1, c2 in zip(o[2], s[2], strict=True):
                    am, cm = merge_pair(o[3], c1, s[3], c2)
                    cols.append(cm)
                if not o[2]:
                    am, _ = merge_pair(o[3], 0.0, s[3], 0.0)
                out[k] = (o[0], o[1], cols, am)
                break
        else:
            out.append(s)
    # 3. sort by (Z, ZBack)
    out.sort(key=lambda s: (s[0], s[1]))
    return out


def flatten_pixel(samples, z_rule="front", cull=1.0):
    """Front-to-back over of tidy samples; returns (cols, alpha, z)."""
    ncol = len(samples[0][2]) if samples else 3
    acc = [0.0] * ncol
    A = 0.0
    zf = math.inf
    zw = ww = 0.0
    zo = math.inf
    for z, zb, cols, a in samples:
        t = 1.0 - A
        if t <= 0 or A >= cull:
            break
        for k, c in enumerate(cols):
            acc[k] += t * c
        A += t * a
        if (a != 0 or any(c != 0 for c in cols)) and zf == math.inf:
            zf = z
        if t * a > 0:
            zw += t * a * (z if zb <= z else 0.5 * (z + zb))
            ww += t * a
        if A >= 1.0 and zo == math.inf:
            zo = z if (a >= 1.0 or zb <= z) else zb
    if A == 0 and all(c == 0 for c in acc):
        return acc, A, math.inf
    zout = {"front": zf, "alpha-weighted": zw / ww if ww > 0 else zf, "opaque": zo}[z_rule]
    return acc, A, zout


def pixel_samples(deep, p):
    """Samples of pixel index p of a DeepLayer as tuples (colours R, G, B then extras)."""
    out = []
    names = list(deep.extra)
    for i in range(int(deep.offsets[p]), int(deep.offsets[p + 1])):
        cols = [float(deep.rgba[i, 0]), float(deep.rgba[i, 1]), float(deep.rgba[i, 2])]
        cols += [float(deep.extra[n][i]) for n in names]
        z = float(deep.z[i])
        zb = float(deep.zback[i])
        if math.isnan(z):
            z = math.inf
        if not (zb >= z):
            zb = z
        out.append((z, zb, cols, float(deep.rgba[i, 3])))
    return out


def merge_images(deeps, window):
    """Per pixel of ``window``: concatenated samples of every input (input order), tidied."""
    result = []
    for y in range(window.y0, window.y1 + 1):
        for x in range(window.x0, window.x1 + 1):
            samples = []
            for d in deeps:
                dw = d.data_window
                if dw.x0 <= x <= dw.x1 and dw.y0 <= y <= dw.y1:
                    samples += pixel_samples(d, (y - dw.y0) * dw.width + (x - dw.x0))
            result.append(tidy_pixel(samples))
    return result


def as_arrays(pixels):
    """A list of tidy pixels as (counts, z, zb, rgba) numpy arrays (colour columns R, G, B)."""
    counts = np.array([len(p) for p in pixels], np.int64)
    flat = [s for p in pixels for s in p]
    z = np.array([s[0] for s in flat], np.float64)
    zb = np.array([s[1] for s in flat], np.float64)
    rgba = np.array([s[2][:3] + [s[3]] for s in flat], np.float64).reshape(-1, 4)
    return counts, z, zb, rgba


def naive_front_value(pixels):
    """A data channel of a flattened deep pixel: the value of its front-most sample with non-zero alpha
    (smallest Z, the earlier input on ties); ``pixels``: per pixel a list of (z, alpha, value)
    in input order.  0 where no sample has alpha."""
    out = []
    for samples in pixels:
        alive = [(z, k, v) for k, (z, a, v) in enumerate(samples) if a != 0]
        out.append(min(alive)[2] if alive else 0.0)
    return out


# --------------------------------------------------------------------------- data channels in a merge

def tidy_pixel_data(samples, data):
    """:func:`tidy_pixel` with data columns (the indices in ``data``; docs/channels.md): a split keeps
    a data value in every part, and a merge of coincident samples keeps the value of the earlier one
    (input order, then file order) unless it has none (None: its input lacks the channel) or it has
    no alpha and the later one has.  Colour columns as :func:`tidy_pixel`."""
    def split(s, at):
        front, back = _split_sample((s[0], s[1], [0.0 if c is None else c for c in s[2]], s[3]), at)
        keep = [c if k in data else None for k, c in enumerate(s[2])]
        return tuple((p[0], p[1], [keep[k] if k in data else c for k, c in enumerate(p[2])], p[3])
                     for p in (front, back))

    samples = [(float(z), float(max(zb, z)), list(cols), float(a)) for z, zb, cols, a in samples]
    samples = split_overlaps(samples, split)
    out = []
    for s in samples:
        for k, o in enumerate(out):
            if o[0] == s[0] and o[1] == s[1]:
                cols = []
                for c, (c1, c2) in enumerate(zip(o[2], s[2], strict=True)):
                    if c in data:
                        take = c2 is not None and (c1 is None or (clamp01(o[3]) == 0 and clamp01(s[3]) > 0))
                        cols.append(c2 if take else c1)
                    else:
                        cols.append(merge_pair(o[3], c1, s[3], c2)[1])
                out[k] = (o[0], o[1], cols, merge_pair(o[3], 0.0, s[3], 0.0)[0])
                break
        else:
            out.append(s)
    out.sort(key=lambda s: (s[0], s[1]))
    return out


def merge_images_data(deeps, window, names, data_names):
    """Per pixel of ``window``: every input's samples with the columns R, G, B and then ``names``
    (0 where an input lacks a colour channel, None where it lacks a data one), tidied by
    :func:`tidy_pixel_data`."""
    data = {3 + j for j, n in enumerate(names) if n in data_names}
    result = []
    for y in range(window.y0, window.y1 + 1):
        for x in range(window.x0, window.x1 + 1):
            samples = []
            for d in deeps:
                dw = d.data_window
                if not (dw.x0 <= x <= dw.x1 and dw.y0 <= y <= dw.y1):
                    continue
                p = (y - dw.y0) * dw.width + (x - dw.x0)
                for i in range(int(d.offsets[p]), int(d.offsets[p + 1])):
                    cols = [float(d.rgba[i, c]) for c in range(3)]
                    for j, n in enumerate(names):
                        if n in d.extra:
                            cols.append(float(d.extra[n][i]))
                        else:
                            cols.append(None if 3 + j in data else 0.0)
                    z, zb = float(d.z[i]), float(d.zback[i])
                    z = math.inf if math.isnan(z) else z
                    samples.append((z, zb if zb >= z else z, cols, float(d.rgba[i, 3])))
            result.append(tidy_pixel_data(samples, data))
    return result
