"""Strobing detection: do consecutive sub-frames jump further than the moving features are long?

Accumulating sub-frames still aliases in time when an object moves too
fast for the size of its features in the direction of travel: instead of a
blur, several copies of the object appear (strobing; docs/blur.md,
"Strobing detection").  This module measures exactly that, one sub-frame
at a time (streaming, nothing frame-sized is kept):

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

Opaque sub-frames (alpha nearly 1 everywhere, the background baked in) have
no coverage to follow; when colour and Z are given, the features are found
in the *changes* between consecutive sub-frames instead (:func:`opaque_changes`):

* change mask: a pixel changed when one of its colour channels, or its
  relative Z, changed by more than the noise floor, estimated from the data
  (per quantity ``median + K_NOISE * 1.4826 * MAD`` of the differences over the
  frame, plus a small absolute floor), so render noise and grain raise no
  alarm as long as the moving objects cover less than half of the frame;
  components smaller than ``min_change_area`` pixels are noise;
* footprints: Z says which changed pixels the object arrived at (nearer
  now) and which it left (farther now).  A component of the change mask
  (holes filled: a flat object's unchanged overlap) that holds both is one
  object moving less than its size.  When the object's depths are all nearer
  than the background's there, its old footprint is the pixels at its depth
  in the old Z connected to where it left, the new one the same in the new Z
  and where it arrived (so its unchanged overlap with itself is counted
  whether or not the changes enclose it); otherwise it was at the component
  minus its arrivals and is now at the component minus its departures.  An arrival
  component with no departure of its own is an object whose new footprint
  neither overlaps nor touches its old one: it is paired with the nearest
  departure component of similar area, and that is strobing;
* camera motion: when a global translation explains the change (phase
  correlation of the luminance; the shifted difference at most half the
  unshifted one), the step is a camera move, reported as such and never as
  an object; objects moving against a moving camera are not analysed;
* texture: a component whose colour changed but whose Z did not (texture
  moving over an object that stays in place, a spinning ball) is measured by
  :func:`texture_motion`: the shift ``d`` that best takes the old luminance to
  the new one inside the component (phase-correlation candidates, refined to
  sub-pixel by Gauss-Newton steps), kept only when it explains at least half
  of the change (render noise, grain and a flickering light do not move, so
  no shift explains them), measured over the whole component and in tiles
  (the upper quartile of the tiles counts: a rotation moves the rim faster
  than the hub), and the texture's feature size ``w`` along ``d``
  (:func:`feature_size`: twice the lag at which its autocorrelation, noise
  taken out, falls to 1/2).  The texture strobes when ``d > w`` (medians over
  the steps); ``ceil(L * speed / w)`` sub-frames avoid it.  Regions under
  ``TEXTURE_MIN_AREA`` pixels are not measured, and a texture measured in
  fewer than ``TEXTURE_STEADY`` of the steps is not judged (fireflies).
  Components that no shift explains, and colour changes without Z, are
  counted (``colour_only_changes``) but not measured.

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
from ..core.model import Window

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

        self.min_change_area = 4
        self.opaque_prev = None  # (rgb, z, window, time) of the previous opaque sub-frame
        self.opaque_steps = 0
        self.changed_steps = 0
        self.colour_only = 0
        self.camera_steps: list[list[float]] = []
        self._ends: list[tuple[float, float, int]] = []
        self.texture_tracks: dict[int, dict] = {}

    def add(self, alpha: np.ndarray, window: Window, display: Window, time: float, name: str = "",
            rgb: np.ndarray | None = None, z: np.ndarray | None = None):
        """One sub-frame: ``alpha`` ``(H, W)`` over ``window``; ``rgb`` ``(H, W, 3)`` and ``z`` are used
        (and copied) only when the sub-frame is opaque (see the module text)."""
        self.diagonal = max(self.diagonal, math.hypot(display.width, display.height))
        if rgb is not None and is_opaque(alpha):
            self._add_opaque(rgb, z, window, display, float(time))
            return
        self.opaque_prev = None
        feats = find_features(alpha, window, display, self.alpha_threshold, self.min_area)
        self.features_per_subframe.append(len(feats))
        self.clipped += sum(f.clipped for f in feats)
        if self.prev is not None:
            self._match(self.prev, feats, float(time) - self.prev_time, self.count)
        self.prev, self.prev_time = feats, float(time)
        self.count += 1

    def _add_opaque(self, rgb, z, window: Window, display: Window, time: float):
        rgb = np.nan_to_num(np.asarray(rgb, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        z = None if z is None else np.asarray(z, np.float32)
        prev = self.opaque_prev
        if prev is not None and prev[2] == window:
            self.opaque_steps += 1
            moves = opaque_changes(prev[0], prev[1], rgb, z, window, display, self.min_change_area,
                                   self.area_ratio, 0.5 * self.diagonal)
            if moves["changed"]:
                self.changed_steps += 1
            self.colour_only += moves["colour_only"]
            self.clipped += moves["clipped"]
            self.unmatched += moves["unmatched"]
            if moves["camera"] is not None:
                self.camera_steps.append(moves["camera"])
            self._link(moves["moves"], time - prev[3], self.count)
            self._link_textures(moves["textures"], time - prev[3], self.count)
            self.features_per_subframe.append(len(moves["moves"]))
        else:
            self.features_per_subframe.append(0)
        # the one sub-frame kept: the caller's arrays may be reused or freed
        self.opaque_prev = (rgb.copy(), None if z is None else z.copy(), window, time)
        self.prev = None
        self.count += 1

    def _link(self, moves, dt: float, index: int):
        """Chain this step's motions to the last step's: an object's old footprint is where it last arrived."""
        ends = []
        for (x0, y0, x1, y1, extent) in moves:
            tid = -1
            best = max(2.0, 0.5 * extent)  # render noise moves a footprint's centroid a little
            for (ex, ey, t) in self._ends:
                d = math.hypot(ex - x0, ey - y0)
                if d < best:
                    tid, best = t, d
            if tid < 0 or tid in {e[2] for e in ends}:
                tid = self._next_track
                self._next_track += 1
                self.tracks[tid] = dict(first=index - 1, steps=[], extents=[], dts=[], start=[x0, y0])
            tr = self.tracks[tid]
            tr["steps"].append(math.hypot(x1 - x0, y1 - y0))
            tr["extents"].append(extent)
            tr["dts"].append(dt)
            tr["last"] = index
            tr["end"] = [x1, y1]
            ends.append((x1, y1, tid))
        self._ends = ends

    def _link_textures(self, textures, dt: float, index: int):
        """Add this step's texture motions to the tracks of their stationary objects: the nearest track whose
        region is centred within half the region's size (a region may come in several parts, each kept)."""
        for (cx, cy, dx, dy, w, area) in textures:
            size = math.sqrt(area)
            tid, best = -1, math.inf
            for t, tr in self.texture_tracks.items():
                d = math.hypot(tr["centre"][0] - cx, tr["centre"][1] - cy)
                if d < max(2.0, 0.5 * max(size, tr["size"])) and d < best:
                    tid, best = t, d
            if tid < 0:
                tid = len(self.texture_tracks)
                self.texture_tracks[tid] = dict(first=index - 1, steps=[], widths=[], dts=[], centre=[cx, cy],
                                                size=size, area=0.0, indices=set())
            tr = self.texture_tracks[tid]
            tr["steps"].append(math.hypot(dx, dy))
            tr["widths"].append(w)
            tr["dts"].append(dt)
            tr["last"] = index
            tr["indices"].add(index)
            if area > tr["area"]:  # the largest region seen says where the object is
                tr["centre"], tr["size"], tr["area"] = [cx, cy], size, area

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
        textures = []
        for tid, tr in sorted(self.texture_tracks.items()):
            steps, widths, dts = np.asarray(tr["steps"]), np.asarray(tr["widths"]), np.asarray(tr["dts"])
            speeds = np.where(dts > 0, steps / np.where(dts > 0, dts, 1), 0.0)
            width = float(np.median(widths))
            # medians over the steps: a texture moves in every step, and one step's chance match must not
            # raise the alarm alone
            ratio = float(np.median(steps / np.maximum(widths, 1e-9)))
            need = max(1, math.ceil(L * float(np.median(speeds / np.maximum(widths, 1e-9))) - 1e-9))
            smooth = max(1, math.ceil(L * float(np.median(speeds)) / self.max_step_px - 1e-9))
            # render noise can look like texture moving in one step; a spinning object's moves in every step
            steady = len(tr["indices"]) >= max(1.0, TEXTURE_STEADY * self.opaque_steps)
            textures.append(dict(
                id=tid, first_subframe=tr["first"], last_subframe=tr["last"], measurements=len(steps),
                steps_measured=len(tr["indices"]), steady=steady,
                centre_px=[round(v, 3) for v in tr["centre"]],
                feature_px=round(width, 3) if math.isfinite(width) else None,
                max_step_px=round(float(steps.max()), 3), median_step_px=round(float(np.median(steps)), 3),
                speed_px_per_frame=round(float(np.median(speeds)), 3),
                step_over_feature=round(ratio, 3), strobing=bool(steady and ratio > 1.0),
                needed_subframes=need, smooth_subframes=smooth))
        moving = objects + [t for t in textures if t["steady"]]
        strobing = any(o["strobing"] for o in moving)
        needed = max((o["needed_subframes"] for o in moving), default=None)
        smooth = max((o["smooth_subframes"] for o in moving), default=None)
        fewer = None
        if moving and smooth < n:
            fewer = smooth
        opaque_still = (self.opaque_steps > 0 and not objects and not self.changed_steps
                        and not any(self.features_per_subframe))
        if opaque_still and n > 1:
            fewer = 1
        camera = None
        if self.camera_steps:
            shifts = np.asarray(self.camera_steps)
            camera = dict(steps=len(shifts), median_shift_px=[round(float(v), 3) for v in np.median(shifts, axis=0)])
        if moving:
            motion = "none" if all(o["max_step_px"] < 0.05 for o in moving) else "measured"
        else:
            motion = "camera" if camera else "none" if opaque_still else "unknown"
        return dict(
            subframes=n, shutter_length=L, alpha_threshold=self.alpha_threshold,
            max_step_criterion_px=self.max_step_px,
            features_per_subframe=self.features_per_subframe,
            clipped_features=self.clipped, tracked_objects=len(objects),
            motion=motion, strobing=strobing, needed_subframes=needed, smooth_subframes=smooth,
            fewer_would_do=fewer, opaque_steps=self.opaque_steps, camera_motion=camera,
            colour_only_changes=self.colour_only, objects=objects, tracked_textures=len(textures),
            textures=textures)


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
    for t in report.get("textures", []):
        cx, cy = t["centre_px"]
        if not t["steady"]:
            details.append(
                f"colour changes near ({cx:.0f}, {cy:.0f}) px look like texture moving in only "
                f"{t['steps_measured']} of {report['opaque_steps']} steps (render noise?): not judged")
        elif t["strobing"]:
            warnings.append(
                f"strobing: texture inside a stationary object near ({cx:.0f}, {cy:.0f}) px moves "
                f"{t['median_step_px']:.1f} px per sub-frame, features about {t['feature_px']:.1f} px: {n} sub-frames "
                f"show separate images of it; the motion needs at least {t['needed_subframes']} sub-frames "
                f"({t['smooth_subframes']} for steps of at most {report['max_step_criterion_px']:g} px)")
        elif t["median_step_px"] > report["max_step_criterion_px"]:
            details.append(
                f"texture inside a stationary object near ({cx:.0f}, {cy:.0f}) px moves {t['median_step_px']:.1f} px "
                f"per sub-frame (less than its features' {t['feature_px'] or math.inf:.1f} px: no separate images); "
                f"{t['smooth_subframes']} sub-frames give 1-pixel steps")
    if report["fewer_would_do"] is not None:
        if report["motion"] == "none":
            notes.append(f"no motion between the {n} sub-frames: 1 sub-frame would do")
        else:
            steady = [t for t in report.get("textures", []) if t["steady"]]
            largest = max(o["max_step_px"] for o in report["objects"] + steady)
            notes.append(f"fewer sub-frames would do: {report['fewer_would_do']} give steps of at most "
                         f"{report['max_step_criterion_px']:g} px (largest step now {largest:.2f} px)")
    cam = report.get("camera_motion")
    if cam:
        dx, dy = cam["median_shift_px"]
        notes.append(f"camera motion: the whole frame moves about ({dx:.0f}, {dy:.0f}) px per sub-frame in "
                     f"{cam['steps']} of {n - 1} steps; those steps are a camera move, not checked for "
                     f"strobing objects")
    if report.get("colour_only_changes"):
        details.append(f"strobing check: {report['colour_only_changes']} changes of colour without a change of Z "
                       f"(no Z, or no shift of the texture explains them) were not measured")
    if report["motion"] == "unknown" and n > 1 and report.get("opaque_steps"):
        details.append("strobing check: opaque sub-frames: no change between them could be measured "
                       "(changes of colour only, or they touch the frame edge)")
    elif report["motion"] == "unknown" and n > 1:
        details.append("strobing check: no feature could be followed between sub-frames "
                       "(no alpha coverage, or only features crossing the frame edge)")
    return warnings, notes, details


#: noise floor of the opaque path, in robust standard deviations of the differences
K_NOISE = 6.0
#: absolute floors: colour (linear units) and relative Z changes smaller than these are never motion
COLOUR_FLOOR = 2e-3
Z_FLOOR = 1e-3


def is_opaque(alpha: np.ndarray) -> bool:
    """Alpha (nearly) 1 everywhere: a full-frame sub-frame with the background baked in."""
    a = np.asarray(alpha)
    return a.size > 0 and float(np.mean(a >= 0.99)) >= 0.99


def noise_floor(d: np.ndarray, floor: float) -> float:
    """``median + K_NOISE * 1.4826 * MAD + floor`` of the finite values of ``d``."""
    d = d[np.isfinite(d)]
    if d.size == 0:
        return floor
    med = float(np.median(d))
    mad = float(np.median(np.abs(d - med)))
    return med + K_NOISE * 1.4826 * mad + floor


def _label(mask: np.ndarray) -> tuple[np.ndarray, int]:
    kb = kernels("blur")
    mask = np.ascontiguousarray(mask)
    labels = np.zeros(mask.shape, dtype=np.int32)
    nfg = int(mask.sum()) + 1
    n = kb.label_components(mask, labels, np.zeros(nfg, np.int64), np.zeros(nfg, np.int64))
    return labels, n


def _dilate(mask: np.ndarray) -> np.ndarray:
    """``mask`` grown by its 8 neighbours."""
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    row = out.copy()
    out[:, 1:] |= row[:, :-1]
    out[:, :-1] |= row[:, 1:]
    return out


def _stats(labels: np.ndarray, part: np.ndarray, n: int, window: Window) -> np.ndarray:
    """component_stats of the pixels of ``part`` in each of the ``n`` components."""
    stats = np.zeros((n, 4 + 2 * len(DIRECTIONS)), dtype=np.float64)
    kernels("blur").component_stats(np.where(part, labels, 0).astype(np.int32), np.ones(labels.shape, np.float32),
                                    n, float(window.x0), float(window.y0), DIRECTIONS, stats)
    return stats


def _width_along(row: np.ndarray, dx: float, dy: float) -> float:
    widths = row[5::2] - row[4::2] + 1.0
    return Feature(1.0, 0.0, 0.0, widths, False).width_along(dx, dy)


def global_shift(l0: np.ndarray, l1: np.ndarray) -> tuple[float, float, float]:
    """(dx, dy, ratio): the translation best taking luminance ``l0`` to ``l1`` (phase correlation on a
    copy reduced to at most 256 pixels a side) and the median difference after it over the one before it."""
    f = max(1, math.ceil(max(l0.shape) / 256))
    h, w = (l0.shape[0] // f) * f, (l0.shape[1] // f) * f
    a = l0[:h, :w].reshape(h // f, f, w // f, f).mean(axis=(1, 3))
    b = l1[:h, :w].reshape(h // f, f, w // f, f).mean(axis=(1, 3))
    # a window: the frame's own edges, which do not move, must not dominate the correlation
    hann = np.outer(np.hanning(a.shape[0]), np.hanning(a.shape[1]))
    r = _phase_correlation((a - a.mean()) * hann, (b - b.mean()) * hann, lambda mag: 1e-12)
    sx, sy = _signed_shift(int(np.argmax(r)), r.shape)
    before = float(np.median(np.abs(b - a)))
    if (sx == 0 and sy == 0) or before <= 0 or abs(sy) >= a.shape[0] // 2 or abs(sx) >= a.shape[1] // 2:
        return 0.0, 0.0, 1.0
    bs = b[max(sy, 0):a.shape[0] + min(sy, 0), max(sx, 0):a.shape[1] + min(sx, 0)]
    as_ = a[max(-sy, 0):a.shape[0] + min(-sy, 0), max(-sx, 0):a.shape[1] + min(-sx, 0)]
    after = float(np.median(np.abs(bs - as_)))
    return float(sx * f), float(sy * f), after / before


def _box(row: np.ndarray, window: Window) -> tuple[slice, slice]:
    """The array slices of a component's bounding box (its stats row holds ranges of pixel centres)."""
    lo, hi = row[4::2], row[5::2]
    return (slice(math.floor(lo[4]) - window.y0, math.floor(hi[4]) + 1 - window.y0),
            slice(math.floor(lo[0]) - window.x0, math.floor(hi[0]) + 1 - window.x0))


def _touching(mask: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """The 8-connected components of ``mask`` that hold a pixel of ``seeds``."""
    labels, _ = _label(mask)
    ids = np.unique(labels[seeds & mask])
    return np.isin(labels, ids[ids > 0])


def _footprints(labels, k, row, filled, nearer, farther, z0, z1, window: Window):
    """Stats rows of component ``k``'s old and new footprints (see the module text).

    Where the object's depths (old Z where it left, new Z where it arrived) are all nearer than the
    background's (the other way round), each footprint is read from Z itself: the pixels at the
    object's depth connected to where it left (old) or arrived (new), in the component's box.  The
    unchanged pixels between its arrivals and departures are then its overlap with itself whether or not
    the changes enclose them (a long flat edge does not change).  Otherwise the footprints are the filled
    component less its arrivals (old) and less its departures (new).
    """
    h, w = labels.shape
    box = _box(row, window)
    box = (slice(max(box[0].start - 2, 0), min(box[0].stop + 2, h)),
           slice(max(box[1].start - 2, 0), min(box[1].stop + 2, w)))
    lab = labels[box] == k + 1
    near, far = nearer[box] & lab, farther[box] & lab
    a, b = z0[box], z1[box]
    obj = np.concatenate([a[far], b[near]])
    bgd = np.concatenate([b[far], a[near]])
    obj, bgd = obj[np.isfinite(obj)], bgd[np.isfinite(bgd)]
    old, new = None, None
    if obj.size and bgd.size:
        top, bottom = float(np.percentile(obj, 95)), float(np.percentile(bgd, 5))
        if top < bottom:
            cut = 0.5 * (top + bottom)
            with np.errstate(invalid="ignore"):
                old, new = _touching(a < cut, far), _touching(b < cut, near)
    if old is None:
        keep = filled[box] & lab
        old, new = keep & ~near, keep & ~far
    sub = Window(window.x0 + box[1].start, window.y0 + box[0].start,
                 window.x0 + box[1].stop - 1, window.y0 + box[0].stop - 1)
    one = np.ones(lab.shape, np.int32)
    f0, f1 = _stats(one, old, 1, sub)[0], _stats(one, new, 1, sub)[0]
    if f0[0] <= 0 or f1[0] <= 0:
        return None
    return f0, f1


def opaque_changes(rgb0, z0, rgb1, z1, window: Window, display: Window, min_area: int = 4,
                   area_ratio: float = 2.0, gate: float = math.inf) -> dict:
    """Motions between two opaque sub-frames (see the module text).

    Returns ``moves`` (``(x0, y0, x1, y1, extent)`` per object: old and new
    footprint centroids and its width along the step), ``camera`` (the
    ``[dx, dy]`` of a camera move, or None) and counts of what was seen but
    not measured.
    """
    out = dict(moves=[], textures=[], camera=None, changed=False, colour_only=0, clipped=0, unmatched=0)
    d = np.abs(rgb1 - rgb0)
    score = np.zeros(d.shape[:2], np.float32)
    for c in range(d.shape[2]):
        score = np.maximum(score, d[..., c] / noise_floor(d[..., c], COLOUR_FLOOR))
    changed = score > 1.0
    nearer = farther = np.zeros(changed.shape, bool)
    if z0 is not None and z1 is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            dz = np.where(z0 == z1, 0.0, np.abs(z1 - z0) / np.maximum(np.minimum(np.abs(z0), np.abs(z1)), 1e-6))
        dz = np.nan_to_num(dz, nan=0.0, posinf=np.inf)
        zc = dz > noise_floor(dz, Z_FLOOR)
        nearer, farther = zc & (z1 < z0), zc & (z1 > z0)
        changed |= zc
    # before the change mask's verdict: under a pan the noise floor is the pan's own change
    luma = np.array([0.2126, 0.7152, 0.0722], np.float32)
    l0, l1 = rgb0 @ luma, rgb1 @ luma
    dx, dy, ratio = global_shift(l0, l1)
    if ratio <= 0.5:
        out["camera"], out["changed"] = [dx, dy], True
        return out
    if not changed.any():
        return out
    # components of the changes grown by a pixel (footprints that touch are one object), holes filled:
    # unchanged pixels enclosed by changes are a flat object's overlap with itself
    grown = _dilate(changed)
    bg, _ = _label(~grown)
    edge = np.unique(np.concatenate([bg[0], bg[-1], bg[:, 0], bg[:, -1]]))
    holes = (bg > 0) & ~np.isin(bg, edge)
    labels, n = _label(grown | holes)
    # the filled region less the rim that growing added outside: an object's whole footprint, also where
    # changes inside it (texture, shading above the noise floor) are scattered and leave no hole to fill
    filled = changed | ~_dilate(~(grown | holes))
    whole = _stats(labels, filled, n, window)
    na = _stats(labels, nearer, n, window)[:, 0]
    nd = _stats(labels, farther, n, window)[:, 0]
    arrivals, departures, colour_only = [], [], []
    for k in range(n):
        row = whole[k]
        if row[0] < min_area:
            continue
        out["changed"] = True
        lo, hi = row[4::2], row[5::2]
        if lo[0] - 0.5 <= display.x0 or lo[4] - 0.5 <= display.y0 or hi[0] - 0.5 >= display.x1 \
                or hi[4] - 0.5 >= display.y1:
            out["clipped"] += 1
            continue
        small = 0.05 * row[0]
        feet = _footprints(labels, k, row, filled, nearer, farther, z0, z1, window) \
            if na[k] > small and nd[k] > small else None
        if feet is not None:
            f0, f1 = feet
            x0, y0 = f0[2] / f0[1], f0[3] / f0[1]
            x1, y1 = f1[2] / f1[1], f1[3] / f1[1]
            sx, sy = x1 - x0, y1 - y0
            extent = min(_width_along(f0, sx, sy), _width_along(f1, sx, sy))
            out["moves"].append((x0, y0, x1, y1, extent))
        elif na[k] > small:
            arrivals.append(row)
        elif nd[k] > small:
            departures.append(row)
        else:
            colour_only.append(k)
    if z0 is None or z1 is None:  # without Z a moving object's colour changes look like texture
        out["colour_only"] += len(colour_only)
        colour_only = []
    if colour_only:
        # one sub-frame's luminance noise: most pixels do not change, so the differences' MAD is the noise's
        dl = (l1 - l0)[np.isfinite(l1 - l0)]
        sigma = 1.4826 * float(np.median(np.abs(dl - np.median(dl)))) / math.sqrt(2.0) if dl.size else 0.0
    for k in colour_only:
        row = whole[k]
        if row[0] < TEXTURE_MIN_AREA:  # a firefly in one sub-frame next to one in the other is no texture
            out["colour_only"] += 1
            continue
        box = _box(row, window)
        parts = texture_motion(l0[box], l1[box], labels[box] == k + 1, sigma)
        if not parts:
            out["colour_only"] += 1
            continue
        # the parts whose texture jumps furthest for its feature size say whether the object strobes; the
        # upper quartile, not the largest, since a tile's best shift can be a chance match
        ratios = [math.hypot(p[0], p[1]) / max(p[2], 1e-9) for p in parts]
        order = np.argsort(ratios)
        dx, dy, w = parts[int(order[min(len(parts) - 1, int(0.75 * len(parts)))])][:3]
        out["textures"].append((row[2] / row[1], row[3] / row[1], dx, dy, w, row[0]))
    for a in sorted(arrivals, key=lambda r: -r[0]):
        ax, ay = a[2] / a[1], a[3] / a[1]
        best, best_d = None, gate
        for j, dep in enumerate(departures):
            if not (1.0 / area_ratio <= a[0] / dep[0] <= area_ratio):
                continue
            dd = math.hypot(dep[2] / dep[1] - ax, dep[3] / dep[1] - ay)
            if dd < best_d:
                best, best_d = j, dd
        if best is None:
            out["unmatched"] += 1
            continue
        dep = departures.pop(best)
        x0, y0 = dep[2] / dep[1], dep[3] / dep[1]
        sx, sy = ax - x0, ay - y0
        out["moves"].append((x0, y0, ax, ay, min(_width_along(a, sx, sy), _width_along(dep, sx, sy))))
    out["unmatched"] += len(departures)
    return out


#: a texture shift is accepted when it leaves at most this fraction of the unshifted difference
TEXTURE_MATCH = 0.5
#: candidate shifts tried from the phase correlation (the residual decides between them)
TEXTURE_CANDIDATES = 6
#: texture shifts shorter than this (pixels) are not motion
MIN_TEXTURE_STEP = 0.05
#: changed regions smaller than this (pixels) are not measured as texture
TEXTURE_MIN_AREA = 64
#: a texture strobes only when it is measured in at least this fraction of the steps (it moves in all)
TEXTURE_STEADY = 0.5
#: texture regions are measured in tiles about this many pixels a side (and at least 4 steps)
TEXTURE_TILE = 16
#: longest lag (pixels) of the structure function: textures coarser than this count as this coarse
MAX_FEATURE_LAG = 64


def _shift_residual(a: np.ndarray, b: np.ndarray, m: np.ndarray, sx: int, sy: int,
                    target: np.ndarray | None = None) -> tuple[float, int]:
    """Mean of ``(b[p] - a[p - s])**2`` over the pixels ``p`` in ``target`` (default ``m``) with ``p - s``
    in ``m``."""
    h, w = a.shape
    if abs(sx) >= w or abs(sy) >= h:
        return math.inf, 0
    bs = (slice(max(sy, 0), h + min(sy, 0)), slice(max(sx, 0), w + min(sx, 0)))
    as_ = (slice(max(-sy, 0), h + min(-sy, 0)), slice(max(-sx, 0), w + min(-sx, 0)))
    both = (m if target is None else target)[bs] & m[as_]
    count = int(both.sum())
    if count == 0:
        return math.inf, 0
    d = (b[bs] - a[as_])[both]
    return float(np.mean(d * d)), count


def _candidate_shifts(a: np.ndarray, b: np.ndarray, m: np.ndarray, count: int) -> list[tuple[int, int]]:
    """The highest peaks of the phase correlation of the masked, mean-removed texture (whole pixels)."""
    if not m.any():
        return []
    mf = m.astype(np.float64)
    # the mask's own edge is the same in both sub-frames: the texture, not the edge, must dominate
    ma, mb = float(a[m].mean()), float(b[m].mean())
    r = _phase_correlation((a - ma) * mf, (b - mb) * mf, lambda mag: 1e-6 * max(float(mag.max()), 1e-30))
    return [_signed_shift(int(idx), r.shape) for idx in np.argsort(r, axis=None)[::-1][:count]]


def _phase_correlation(a: np.ndarray, b: np.ndarray, floor) -> np.ndarray:
    """The phase-correlation surface of (windowed, mean-removed) ``a`` and ``b``: its peak is at the shift
    taking ``a`` to ``b``; cross-spectrum magnitudes are clamped below at ``floor(magnitudes)``."""
    cross = np.fft.rfft2(b) * np.conj(np.fft.rfft2(a))
    mag = np.abs(cross)
    return np.fft.irfft2(cross / np.maximum(mag, floor(mag)), s=a.shape)


def _signed_shift(index: int, shape) -> tuple[int, int]:
    """(dx, dy) of a flat index into a correlation surface, past half the size meaning negative."""
    sy, sx = np.unravel_index(index, shape)
    sy = sy - shape[0] if sy > shape[0] // 2 else sy
    sx = sx - shape[1] if sx > shape[1] // 2 else sx
    return int(sx), int(sy)


def _warp(a: np.ndarray, m: np.ndarray, dx: float, dy: float, *more: np.ndarray, target=None):
    """``a(p - d)`` by bilinear interpolation (and the same of each of ``more``), with the pixels of
    ``target`` (default ``m``) where it is defined: every source pixel inside ``m``."""
    h, w = a.shape
    ix, iy = math.floor(dx), math.floor(dy)
    fx, fy = dx - ix, dy - iy
    pad = int(max(abs(ix), abs(iy))) + 2
    if pad > max(h, w):
        return None
    mp = np.pad(m, pad)
    arrays = [np.pad(x, pad) for x in (a, *more)]
    valid = (m if target is None else target).copy()
    outs = [np.zeros((h, w)) for _ in arrays]
    for ox, wx in ((ix, 1.0 - fx), (ix + 1, fx)):
        for oy, wy in ((iy, 1.0 - fy), (iy + 1, fy)):
            sl = (slice(pad - oy, pad - oy + h), slice(pad - ox, pad - ox + w))
            if wx * wy > 0:
                valid &= mp[sl]
                for o, x in zip(outs, arrays, strict=True):
                    o += (wx * wy) * x[sl]
    return outs, valid


def _residual_at(a: np.ndarray, b: np.ndarray, m: np.ndarray, dx: float, dy: float,
                 target: np.ndarray | None = None) -> tuple[float, int]:
    """:func:`_shift_residual` at a sub-pixel shift."""
    warped = _warp(a, m, dx, dy, target=target)
    if warped is None:
        return math.inf, 0
    (aw,), valid = warped
    count = int(valid.sum())
    if count == 0:
        return math.inf, 0
    d = (b - aw)[valid]
    return float(np.mean(d * d)), count


def _refine(a: np.ndarray, b: np.ndarray, m: np.ndarray, dx: float, dy: float, steps: int = 3,
            target: np.ndarray | None = None):
    """Gauss-Newton (Lucas-Kanade) steps from shift ``(dx, dy)``: the least-squares sub-pixel shift."""
    gy, gx = np.gradient(a)
    for _ in range(steps):
        warped = _warp(a, m, dx, dy, gx, gy, target=target)
        if warped is None:
            break
        (aw, wx, wy), valid = warped
        if valid.sum() < 9:
            break
        e, wx, wy = (b - aw)[valid], wx[valid], wy[valid]
        g = np.array([[wx @ wx, wx @ wy], [wx @ wy, wy @ wy]])
        # b(p) = a(p - d - delta) ~ aw(p) - grad . delta: a texture varying along one direction only
        # (the aperture problem) gets the smallest delta, along its gradient
        delta = -np.linalg.lstsq(g, np.array([wx @ e, wy @ e]), rcond=1e-6)[0]
        delta = np.clip(delta, -1.0, 1.0)
        dx, dy = dx + float(delta[0]), dy + float(delta[1])
        if abs(delta[0]) + abs(delta[1]) < 1e-3:
            break
    return dx, dy


def feature_size(a: np.ndarray, m: np.ndarray, ux: float, uy: float, sigma: float) -> float:
    """Correlation length of the texture ``a`` inside ``m`` along the unit direction ``(ux, uy)``.

    The structure function ``D(l) = mean (a[p + l u] - a[p])**2`` less the noise's ``2 sigma**2``
    gives the autocorrelation ``rho(l) = 1 - D'(l) / (2 var)``; the feature size is twice the lag at
    which it falls to 1/2 (for features of width ``w`` with sharp edges ``rho`` falls linearly to 0 at
    ``w``).  A texture still correlated at ``MAX_FEATURE_LAG`` gives twice that.
    """
    var = float(np.var(a[m])) - sigma * sigma
    if var <= 0:
        return math.inf
    longest = int(min(MAX_FEATURE_LAG, max(a.shape) // 2))
    prev_l, prev_rho = 0.0, 1.0
    seen = set()
    for step in range(1, longest + 1):
        sx, sy = int(round(step * ux)), int(round(step * uy))
        if (sx, sy) in seen:
            continue
        seen.add((sx, sy))
        dsq, count = _shift_residual(a, a, m, sx, sy)
        if count < 8:
            break
        lag = math.hypot(sx, sy)
        rho = 1.0 - (dsq - 2.0 * sigma * sigma) / (2.0 * var)
        if rho <= 0.5:
            f = (prev_rho - 0.5) / max(prev_rho - rho, 1e-12)
            return 2.0 * (prev_l + f * (lag - prev_l))
        prev_l, prev_rho = lag, rho
    return 2.0 * max(prev_l, 1.0)


def _measure(a, b, m, target, candidates, sigma):
    """``(dx, dy, w)`` of the texture at the pixels ``target`` (sources anywhere in ``m``), or None."""
    base, n0 = _shift_residual(a, b, m, 0, 0, target)
    if n0 < 9 or not base > 2.0 * sigma * sigma:
        return None
    best, best_r = (0.0, 0.0), base
    for sx, sy in candidates:
        if sx == int(sx) and sy == int(sy):
            r, count = _shift_residual(a, b, m, int(sx), int(sy), target)
        else:
            r, count = _residual_at(a, b, m, sx, sy, target)
        if count >= 0.25 * n0 and r < best_r:
            best, best_r = (sx, sy), r
    dx, dy = _refine(a, b, m, float(best[0]), float(best[1]), target=target)
    r, count = _residual_at(a, b, m, dx, dy, target)
    step = math.hypot(dx, dy)
    if count < 0.25 * n0 or r > TEXTURE_MATCH * base or step < MIN_TEXTURE_STEP:
        return None
    return dx, dy, feature_size(a, target, dx / step, dy / step, sigma)


def texture_motion(l0: np.ndarray, l1: np.ndarray, mask: np.ndarray, sigma: float,
                   tile: int = TEXTURE_TILE) -> list[tuple[float, float, float, float, float]]:
    """How the texture inside ``mask`` moved from luminance ``l0`` to ``l1``: ``(dx, dy, w, x, y)`` per
    part of the region (sub-pixel shift in pixels, feature size along it, the part's centre in array
    coordinates); empty when no shift explains the change.

    Candidate whole-pixel shifts come from the phase correlation of the masked texture; the one with the
    smallest residual ``mean (l1[p] - l0[p - s])**2`` (no shift included) is refined to sub-pixel by
    Gauss-Newton steps on the bilinearly shifted texture, and kept when it leaves at most
    ``TEXTURE_MATCH`` of the unshifted difference (render noise and grain do not move, so no shift
    explains them).  The region is measured whole, then in tiles about ``tile`` px (at least 4 steps)
    a side, each against the whole region's texture: a spinning object moves faster in some parts than
    in others.  ``sigma`` is the noise of one sub-frame's luminance, taken out of the feature size's
    structure function (:func:`feature_size`).
    """
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size < 3 or cols.size < 3:
        return []
    r0, c0 = int(rows[0]), int(cols[0])
    box = (slice(r0, rows[-1] + 1), slice(c0, cols[-1] + 1))
    a = np.ascontiguousarray(l0[box], np.float64)
    b = np.ascontiguousarray(l1[box], np.float64)
    m = np.ascontiguousarray(mask[box])
    candidates = [(float(x), float(y)) for x, y in _candidate_shifts(a, b, m, TEXTURE_CANDIDATES)]
    whole = _measure(a, b, m, m, candidates, sigma)
    if whole is not None:
        candidates.append(whole[:2])
    h, w = a.shape
    step = math.hypot(*whole[:2]) if whole is not None else 0.0
    # at most about 100 tiles: a large region is cut into larger tiles, not into more
    size = max(tile, 4 * math.ceil(step), math.ceil(math.sqrt(h * w / 100)))
    ny, nx = max(1, round(h / size)), max(1, round(w / size))
    out = []
    if ny * nx > 1:
        margin = size // 2 + math.ceil(step) + 2
        near = [c for c in candidates if max(abs(c[0]), abs(c[1])) < margin - 1]
        ys, xs = np.linspace(0, h, ny + 1).astype(int), np.linspace(0, w, nx + 1).astype(int)
        for i in range(ny):
            for j in range(nx):
                # each tile's target pixels against the region's texture around it, in a crop of that size
                cy0, cy1 = max(ys[i] - margin, 0), min(ys[i + 1] + margin, h)
                cx0, cx1 = max(xs[j] - margin, 0), min(xs[j + 1] + margin, w)
                ac, bc, mc = a[cy0:cy1, cx0:cx1], b[cy0:cy1, cx0:cx1], m[cy0:cy1, cx0:cx1]
                part = np.zeros_like(mc)
                tile_px = (slice(ys[i] - cy0, ys[i + 1] - cy0), slice(xs[j] - cx0, xs[j + 1] - cx0))
                part[tile_px] = mc[tile_px]
                if part.sum() < 0.25 * (ys[i + 1] - ys[i]) * (xs[j + 1] - xs[j]):
                    continue
                # the tile's own candidates too: a rotation is no one translation of the whole region
                own = [(float(x), float(y)) for x, y in _candidate_shifts(ac, bc, mc, TEXTURE_CANDIDATES)]
                t = _measure(ac, bc, mc, part, near + own, sigma)
                if t is not None:
                    py, px = np.nonzero(part)
                    out.append((*t, c0 + cx0 + float(px.mean()) + 0.5, r0 + cy0 + float(py.mean()) + 0.5))
    if not out and whole is not None:
        py, px = np.nonzero(m)
        out.append((*whole, c0 + float(px.mean()) + 0.5, r0 + float(py.mean()) + 0.5))
    return out
