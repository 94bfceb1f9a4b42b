"""Slow, obviously-correct references for holdout, frontier holdout, deepen and recolor.

Samples are Python tuples ``(z, zb, [colours...], a)`` as in naive_deep.py,
arithmetic is float64, and every formula is the one docs/deep.md states,
written out per pixel without the kernels' tricks (the kernels get A's share
of a merged sample by merging the holdouts with zero colour; here the share
is computed from OpenEXR's merge formula directly).
"""
from __future__ import annotations

import math


import naive_deep as nd


def _pieces(tagged):
    """Split tagged samples ``(src, sample)`` at every boundary of every other sample; no merging."""
    items = [(src, (float(z), float(max(zb, z)), [float(c) for c in cols], float(a)))
             for src, (z, zb, cols, a) in tagged]
    changed = True
    while changed:
        changed = False
        for j, (src, sj) in enumerate(items):
            if not sj[1] > sj[0]:
                continue
            for i, (_, si) in enumerate(items):
                if i == j:
                    continue
                at = si[0] if sj[0] < si[0] < sj[1] else si[1] if (si[1] > si[0] and sj[0] < si[1] < sj[1]) else None
                if at is not None:
                    front, back = nd._split_sample(sj, at)
                    items[j:j + 1] = [(src, front), (src, back)]
                    changed = True
                    break
            if changed:
                break
    return items


def _slots(items):
    """Pieces grouped by (Z, ZBack), in depth order; each group in arrival (input) order."""
    groups: dict = {}
    for src, s in items:
        groups.setdefault((s[0], s[1]), []).append((src, s))
    return [groups[k] for k in sorted(groups)]


def _shares(group, mine):
    """(merged alpha, mine's colour share, mine's alpha share) of one slot by OpenEXR's merge rule."""
    alphas = [nd.clamp01(s[3]) for _, s in group]
    ncol = len(group[0][1][2])
    am = 0.0
    for a in alphas:  # a1 + a2 - a1 a2 in turn, as the merge does (1 - prod(1 - a) loses tiny alphas)
        am = 1.0 if (am == 1.0 or a == 1.0) else am + a - am * a
    opaque = [k for k, a in enumerate(alphas) if a == 1.0]
    if opaque:
        n = len(opaque)
        # pairwise averages in arrival order: ((c1 + c2) / 2 + c3) / 2 ...
        weight = {k: 2.0 ** -(n - 1) if r == 0 else 2.0 ** -(n - r) for r, k in enumerate(opaque)}
        cols = [sum(weight.get(k, 0.0) * s[2][c] for k, (src, s) in enumerate(group) if src in mine)
                for c in range(ncol)]
        return 1.0, cols, sum(weight.get(k, 0.0) for k, (src, _) in enumerate(group) if src in mine)
    u = [-math.log1p(-a) for a in alphas]
    v = [uk / a if a > 0 else 1.0 for uk, a in zip(u, alphas, strict=True)]
    U = sum(u)
    w = am / U if U > 0 else 1.0
    cols = [sum(s[2][c] * v[k] * w for k, (src, s) in enumerate(group) if src in mine) for c in range(ncol)]
    return am, cols, sum(am * u[k] / U for k, (src, _) in enumerate(group) if src in mine) if U > 0 else 0.0


def holdout_pixel(a_samples, b_samples):
    """Held-out samples of A: each slot where A has a share, as (z, zb, cols, alpha).

    A's samples carry a marker colour 1, split and merged like any colour: a slot where A's share of
    it is 0 (a zero-length piece of an infinitely deep sample, a piece coincident with an opaque
    holdout sample) holds nothing of A and gives no output sample.
    """
    marked = [(z, zb, list(cols) + [1.0], a) for z, zb, cols, a in a_samples]
    others = [(z, zb, list(cols) + [0.0], a) for z, zb, cols, a in b_samples]
    items = _pieces([(0, s) for s in marked] + [(1, s) for s in others])
    T, P, out = 1.0, 1.0, []
    for group in _slots(items):
        am, cols, alpha = _shares(group, {0})
        if cols[-1] != 0.0:
            z, zb = group[0][1][0], group[0][1][1]
            w = T * alpha
            if P > 0 and T > 0:
                out.append((z, zb, [T * c / P for c in cols[:-1]], min(w / P, 1.0)))
            else:
                out.append((z, zb, [0.0] * (len(cols) - 1), 0.0))
            P -= w
        T *= 1.0 - am
    return out


def contribution(a_samples, b_samples):
    """A's part of the flattened merge of A and B: (colours, alpha)."""
    items = _pieces([(0, s) for s in a_samples] + [(1, s) for s in b_samples])
    T, cols_acc, alpha_acc = 1.0, None, 0.0
    for group in _slots(items):
        am, cols, alpha = _shares(group, {0})
        cols_acc = [0.0] * len(cols) if cols_acc is None else cols_acc
        cols_acc = [x + T * c for x, c in zip(cols_acc, cols, strict=True)]
        alpha_acc += T * alpha
        T *= 1.0 - am
    return cols_acc or [0.0, 0.0, 0.0], alpha_acc


def opaque_z(samples):
    for z, zb, _, a in samples:
        if a >= 1.0:
            return max(zb, z)
    return math.inf


def frontier_pixel(a_samples, t):
    """oiiotool's deep_holdout on one pixel (samples in stored order)."""
    kept = []
    for s in a_samples:
        if s[0] > t:
            break
        kept.append(s)
    if not any(z < t < zb for z, zb, _, _ in kept):
        return kept
    out = []
    for z, zb, cols, a in kept:
        if z < t < zb:
            x = (t - z) / (zb - z)
            parts = [nd.fraction(a, c, x) for c in cols]
            out.append((z, t, [c for _, c in parts], nd.fraction(a, 0.0, x)[0]))
            break
        if zb > t:
            break
        out.append((z, zb, cols, a))
    return out


def deepen_pixel(rgba, z, zvalue=1.0):
    """oiiotool's deepen rule: the sample of one pixel, or None (z None: the image has no Z)."""
    if any(v != 0 for v in rgba) or (z is not None and z != 0 and z < 1e30):
        return (z if z is not None else zvalue, list(rgba))
    return None


def recolor_pixel(tidy_samples, flat_rgba, target_alpha=False):
    """Each tidy sample's share of the flattened pixel, given the flat colour (docs/deep.md), by the
    definition and in exact rational arithmetic: the output's transmittance in front of a sample is one
    less the contributions in front of it, a difference that cancels behind a nearly opaque sample."""
    from fractions import Fraction as Q

    n = len(tidy_samples)
    if not n:
        return []
    A = Q(0)
    for _, _, _, a in tidy_samples:
        A += (1 - A) * Q(nd.clamp01(a))
    goal = Q(nd.clamp01(flat_rgba[3])) if target_alpha else A
    T, P, out = Q(1), Q(1), []
    for z, zb, cols, a in tidy_samples:
        a = Q(nd.clamp01(a))
        share = T * a / A if A > 0 else Q(1, n)
        w = share * goal
        if P > 0:
            out.append((z, zb, [float(Q(flat_rgba[c]) * share / P) for c in range(3)] + list(cols[3:]),
                        float(min(w / P, Q(1)))))
        else:  # behind an opaque sample: nothing of it is seen
            out.append((z, zb, [0.0, 0.0, 0.0] + list(cols[3:]), 0.0))
        P -= w
        T *= 1 - a
    return out


as_arrays = nd.as_arrays  # the tidy pixels as numpy arrays, as naive_deep writes them
