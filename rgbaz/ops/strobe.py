"""Strobing detection: do consecutive sub-frames jump further than the moving features are long?

Seed A.3: accumulating sub-frames "is still susceptible to temporal
aliasing artifacts if the object is moving too fast relative to the size
of its features in the direction of travel; instead of motion blur,
multiple images of the object may result".  This module measures exactly
that, one sub-frame at a time (streaming, nothing frame-sized is kept):

1. features: 8-connected components of ``alpha > alpha_threshold`` in each
   sub-frame, summarised by pixel count, alpha-weighted centroid and their
   width along 8 directions (every 22.5 degrees);
2. motion: each feature is matched to one of the next sub-frame (nearest
   to its predicted position, similar area); the centroid shift is its
   step, its width along the step direction its extent.  Features that
   touch or cross the display window's edge (entering or leaving the frame,
   so their centroid is biased by clipping) are counted but not measured;
3. verdict, per tracked feature with speed ``s`` (pixels per unit of time)
   and extent ``e`` over a shutter of length ``L``: strobing when a step is
   longer than ``e``; ``ceil(L s / e)`` sub-frames avoid separate images,
   ``ceil(L s / max_step_px)`` give steps of at most ``max_step_px`` (1 px:
   a smooth smear).  When every feature needs fewer sub-frames than were
   given (including no motion at all), the report says how many would do.

A 4-pixel square stepping 10 pixels per sub-frame strobes:

>>> a = StrobeAnalyser(shutter_length=1.0)
>>> for k in range(4):
...     alpha = np.zeros((8, 64), np.float32); alpha[2:6, 4 + 10 * k:8 + 10 * k] = 1
...     a.add(alpha, Window(0, 0, 63, 7), Window(-1, -1, 64, 8), time=(k + 0.5) / 4)
>>> r = a.report(); r["strobing"], r["needed_subframes"]
(True, 10)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..kernels.aot import kernels
from ..model import Window

#: unit directions (cos, sin) every 22.5 degrees over half a turn
_ANGLES = np.arange(8) * (math.pi / 8)
DIRECTIONS = np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], axis=1)


@dataclass
class Feature:
    """One connected region of coverage in one sub-frame."""

    area: float          # pixels with alpha above the threshold
    cx: float            # alpha-weighted centroid, absolute pixel coordinates
    cy: float
    widths: np.ndarray   # width (pixels) along each of DIRECTIONS
    clipped: bool        # touches the display window's edge
    track: int = -1
    vx: float = math.nan  # last measured velocity (pixels per unit time)
    vy: float = math.nan

    def width_along(self, dx: float, dy: float) -> float:
        """Width along direction (dx, dy), interpolated between the two nearest sampled directions."""
        ang = math.atan2(dy, dx) % math.pi
        pos = ang / (math.pi / 8)
        k0 = int(math.floor(pos)) % 8
        f = pos - math.floor(pos)
        return float((1 - f) * self.widths[k0] + f * self.widths[(k0 + 1) % 8])


def find_features(alpha: np.ndarray, window: Window, display: Window,
                  alpha_threshold: float = 0.1, min_area: int = 1) -> list[Feature]:
    """Features of one sub-frame's alpha (``(H, W)`` covering ``window``)."""
    kb = kernels("blur")
    mask = np.asarray(alpha) > alpha_threshold
    if not mask.any():
        return []
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    sub = np.ascontiguousarray(mask[r0:r1, c0:c1])
    # weights of the centroid: an infinite alpha counts as full coverage, not as inf / inf = NaN
    asub = np.nan_to_num(np.ascontiguousarray(alpha[r0:r1, c0:c1], dtype=np.float32), nan=0.0, posinf=1.0,
                         neginf=0.0)
    labels = np.zeros(sub.shape, dtype=np.int32)
    nfg = int(sub.sum()) + 1
    parent = np.zeros(nfg, dtype=np.int64)
    newlab = np.zeros(nfg, dtype=np.int64)
    n = kb.label_components(sub, labels, parent, newlab)
    stats = np.zeros((n, 4 + 2 * len(DIRECTIONS)), dtype=np.float64)
    ox, oy = window.x0 + c0, window.y0 + r0
    kb.component_stats(labels, asub, n, float(ox), float(oy), DIRECTIONS, stats)
    out = []
    for row in stats:
        area, asum = row[0], row[1]
        if area < min_area or asum <= 0:
            continue
        lo, hi = row[4::2], row[5::2]
        widths = hi - lo + 1.0  # pixel centres span (width - 1)
        # bounding box in pixel-centre coordinates (direction 0 is x, direction 4 is y)
        x_lo, x_hi, y_lo, y_hi = lo[0] - 0.5, hi[0] - 0.5, lo[4] - 0.5, hi[4] - 0.5
        clipped = (x_lo <= display.x0 or y_lo <= display.y0 or x_hi >= display.x1 or y_hi >= display.y1)
        out.append(Feature(area=float(area), cx=row[2] / asum, cy=row[3] / asum, widths=widths,
                           clipped=bool(clipped)))
    return out


class StrobeAnalyser:
    """Feed sub-frames in time order with :meth:`add`; :meth:`report` gives the verdict."""

    def __init__(self, shutter_length: float, alpha_threshold: float = 0.1, min_area: int = 1,
                 max_step_px: float = 1.0, area_ratio: float = 2.0):
        self.shutter_length = float(shutter_length)
        self.alpha_threshold = alpha_threshold
        self.min_area = min_area
        self.max_step_px = max_step_px
        self.area_ratio = area_ratio
        self.count = 0
        self.prev: list[Feature] | None = None
        self.prev_time = None
        self.tracks: dict[int, dict] = {}
        self.features_per_subframe: list[int] = []
        self.clipped = 0
        self.unmatched = 0
        self._next_track = 0
        self.diagonal = 0.0

    def add(self, alpha: np.ndarray, window: Window, display: Window, time: float, name: str = ""):
        feats = find_features(alpha, window, display, self.alpha_threshold, self.min_area)
        self.diagonal = max(self.diagonal, math.hypot(display.width, display.height))
        self.features_per_subframe.append(len(feats))
        self.clipped += sum(f.clipped for f in feats)
        if self.prev is not None:
            self._match(self.prev, feats, float(time) - self.prev_time, self.count)
        self.prev, self.prev_time = feats, float(time)
        self.count += 1

    def _match(self, prev: list[Feature], cur: list[Feature], dt: float, index: int):
        free = [c for c in cur if not c.clipped]
        gate = 0.5 * self.diagonal
        for f in sorted((p for p in prev if not p.clipped), key=lambda p: -p.area):
            px, py = f.cx, f.cy
            if f.track >= 0 and not math.isnan(f.vx):
                px, py = f.cx + f.vx * dt, f.cy + f.vy * dt  # predicted position
            best, best_d = None, math.inf
            for c in free:
                ratio = c.area / f.area
                if ratio > self.area_ratio or ratio < 1.0 / self.area_ratio:
                    continue
                d = math.hypot(c.cx - px, c.cy - py)
                if d < best_d:
                    best, best_d = c, d
            if best is None or best_d > gate:
                self.unmatched += 1
                continue
            free.remove(best)
            sx, sy = best.cx - f.cx, best.cy - f.cy
            step = math.hypot(sx, sy)
            if step > 1e-9:
                extent = min(f.width_along(sx, sy), best.width_along(sx, sy))
            else:
                extent = float(min(f.widths.min(), best.widths.min()))
            if f.track < 0:
                f.track = self._next_track
                self._next_track += 1
                self.tracks[f.track] = dict(first=index - 1, steps=[], extents=[], dts=[],
                                            start=[f.cx, f.cy])
            tr = self.tracks[f.track]
            tr["steps"].append(step)
            tr["extents"].append(extent)
            tr["dts"].append(dt)
            tr["last"] = index
            tr["end"] = [best.cx, best.cy]
            best.track = f.track
            if dt > 0:
                best.vx, best.vy = sx / dt, sy / dt

    def report(self) -> dict:
        """The analysis as a JSON-ready dict (see module docstring for the quantities)."""
        n = self.count
        objects = []
        L = self.shutter_length
        for tid, tr in sorted(self.tracks.items()):
            steps = np.asarray(tr["steps"])
            extents = np.asarray(tr["extents"])
            dts = np.asarray(tr["dts"])
            speeds = np.where(dts > 0, steps / np.where(dts > 0, dts, 1), 0.0)
            speed = float(speeds.max())
            k = int(np.argmax(steps / np.maximum(extents, 1e-9)))
            extent = float(np.median(extents))
            ratio = float(steps[k] / max(extents[k], 1e-9))
            need = max(1, math.ceil(L * speed / max(extent, 1e-9) - 1e-9))
            smooth = max(1, math.ceil(L * speed / self.max_step_px - 1e-9))
            objects.append(dict(
                id=tid, first_subframe=tr["first"], last_subframe=tr["last"],
                start_px=[round(v, 3) for v in tr["start"]], end_px=[round(v, 3) for v in tr["end"]],
                extent_px=round(extent, 3), max_step_px=round(float(steps.max()), 3),
                speed_px_per_frame=round(speed, 3), step_over_extent=round(ratio, 3),
                strobing=bool(ratio > 1.0), needed_subframes=need, smooth_subframes=smooth))
        strobing = any(o["strobing"] for o in objects)
        needed = max((o["needed_subframes"] for o in objects), default=None)
        smooth = max((o["smooth_subframes"] for o in objects), default=None)
        fewer = None
        if objects and smooth < n:
            fewer = smooth
        return dict(
            subframes=n, shutter_length=L, alpha_threshold=self.alpha_threshold,
            max_step_criterion_px=self.max_step_px,
            features_per_subframe=self.features_per_subframe,
            clipped_features=self.clipped, tracked_objects=len(objects),
            motion=("none" if objects and all(o["max_step_px"] < 0.05 for o in objects)
                    else "measured" if objects else "unknown"),
            strobing=strobing, needed_subframes=needed, smooth_subframes=smooth,
            fewer_would_do=fewer, objects=objects)


def report_messages(report: dict) -> tuple[list[str], list[str], list[str]]:
    """(warnings, notes, details) in words for a report from :meth:`StrobeAnalyser.report`.

    Warnings: strobing; notes (worth saying by default): fewer sub-frames
    would do; details (for -v): steps above 1 px that do not strobe, nothing could be measured.
    """
    warnings, notes, details = [], [], []
    n = report["subframes"]
    for o in report["objects"]:
        if o["strobing"]:
            warnings.append(
                f"strobing: an object near ({o['end_px'][0]:.0f}, {o['end_px'][1]:.0f}) px, "
                f"{o['extent_px']:.1f} px long in its direction of travel, jumps "
                f"{o['max_step_px']:.1f} px between sub-frames: {n} sub-frames show separate images; "
                f"the motion needs at least {o['needed_subframes']} sub-frames "
                f"({o['smooth_subframes']} for steps of at most {report['max_step_criterion_px']:g} px)")
        elif o["max_step_px"] > report["max_step_criterion_px"]:
            details.append(
                f"an object near ({o['end_px'][0]:.0f}, {o['end_px'][1]:.0f}) px steps {o['max_step_px']:.1f} px "
                f"between sub-frames (less than its {o['extent_px']:.1f} px extent: no separate images, but "
                f"stepped edges); {o['smooth_subframes']} sub-frames give 1-pixel steps")
    if report["fewer_would_do"] is not None:
        if report["motion"] == "none":
            notes.append(f"no motion between the {n} sub-frames: 1 sub-frame would do")
        else:
            notes.append(f"fewer sub-frames would do: {report['fewer_would_do']} give steps of at most "
                         f"{report['max_step_criterion_px']:g} px (largest step now "
                         f"{max(o['max_step_px'] for o in report['objects']):.2f} px)")
    if report["motion"] == "unknown" and n > 1:
        details.append("strobing check: no feature could be followed between sub-frames "
                       "(no alpha coverage, or only features crossing the frame edge)")
    return warnings, notes, details
