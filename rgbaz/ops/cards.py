"""Billboards and cards (docs/cards.md): textured quads placed in world space, made into layers.

A card is a planar, partly transparent, textured quad standing in for a
complex object (a tree, a cloud, fire).  It becomes an ordinary rgbaz layer
(premultiplied colour, coverage alpha, Z the camera depth of the card's plane,
closest-filtered), so ``comp`` joins it to rendered layers and anti-aliases
where it crosses them.  The camera and the windows come from a reference
layer's header (``worldToCamera`` / ``worldToNDC``, :class:`rgbaz.core.camera.Camera`).

Placement (:func:`card_frame`): the card's centre, or its base with
``anchor="bottom"``, is at ``at``; it is ``W x H`` world units; it faces

* ``camera``: its normal points from its centre towards the camera (along the
  line of sight, so an orthographic camera gives the view direction), its up
  as close to world up as possible;
* ``cylindrical``: it turns only about world up (trees): its normal is the
  horizontal part of the direction to the camera and its up is world up;
* ``view-plane``: parallel to the image plane, its axes the image's right and
  up (least distortion at the image's sides);
* ``fixed``: a given normal, up as close to world up as possible.

``roll`` then turns it counter-clockwise (as seen from the front) about the
anchor point.  The texture's top row lies along the card's upper edge and its
left column on the left as seen from the front (the side the normal points
to), so a camera in front sees the image unmirrored, whatever the handedness
of the camera's matrices.

What a card is made of lives beside this module: its specification,
keyframes, sprite loops and card lists in :mod:`rgbaz.ops.cardspec`, its
texture (linear, premultiplied, mip-mapped; sampled anisotropically, see
:mod:`rgbaz.kernels.card`) in :mod:`rgbaz.io.texture`, its reference camera
in :mod:`rgbaz.io.reference`.  The ``card`` and ``cards`` commands run as
shots (:mod:`rgbaz.shot`): one frame or sub-frame per task.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..core.camera import Camera
from ..core.errors import InputError, UsageError
from ..core.formats import FACINGS
from ..io.reference import Reference, read_reference
from ..io.texture import (Texture, TextureCache, bound_levels, mip_levels, read_texture, srgb_to_linear,
                          texture_from_array)
from ..core.model import DeepLayer, Layer, Window
from .cardspec import CardSpec, Keyframes, Loop, frame_of, parse_size, read_card_list, spec_from_entry

#: the card operation and what it is made of, under one name (the specs, textures and reference of the
#: modules beside it are part of what a caller of rgbaz.ops.cards works with)
__all__ = ["Atlas", "CardFrame", "CardSpec", "Keyframes", "Loop", "Placed", "Quality", "Reference", "Texture",
           "TextureCache", "View", "behind_camera", "bound_levels", "card_frame", "card_frames", "card_table",
           "frame_of", "mip_levels", "parse_size", "place", "place_all", "read_card_list", "read_reference",
           "read_texture", "render", "render_cards", "spec_from_entry", "srgb_to_linear", "texture_from_array"]

#: sampling of the texture per pixel where it varies (see rgbaz.kernels.card): at least KMIN and at
#: most KMAX samples per screen axis, DENSITY samples per texel of the mip level used; one sample
#: where it varies by at most FLAT around the pixel, 2 x 2 where by at most SMOOTH
KMIN, KMAX, DENSITY, FLAT, SMOOTH = 4, 8, 1.25, 1.0 / 1024, 0.03

#: the near plane of the clip, relative to the card's largest camera depth
NEAR_FRACTION = 1e-6


# --------------------------------------------------------------------------- placement

def _unit(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    n = math.sqrt(float(v @ v))
    return v / n if n > 0 else v * np.nan


def _cross(a, b) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class View:
    """A camera's matrices, computed once, and the world directions of its image.

    ``forward`` is normal to the image plane, into the scene; ``right`` and
    ``up`` are the directions that appear to the right and up on screen;
    ``hand`` is +1 when right x up = forward.  They come from the projection,
    so cameras whose matrices flip an axis still give upright, unmirrored cards.
    """

    def __init__(self, cam: Camera):
        self.camera = cam
        self.w2c = np.asarray(cam.world_to_camera, np.float64)
        self.c2w = np.linalg.inv(self.w2c)
        self.w2n = np.asarray(cam.world_to_ndc, np.float64)
        self.c2n = self.c2w @ self.w2n
        d = cam.display_window
        self.win = (float(d.x0), float(d.y0), float(d.width), float(d.height))
        self.forward = _unit(self.w2c[:3, 2])  # the gradient of camera depth: normal to the image plane

        def pixel(p):
            q = np.append(p, 1.0) @ self.c2n
            return np.array([self.win[0] + self.win[2] * q[0] / q[3], self.win[1] + self.win[3] * q[1] / q[3]])

        p0 = np.array([0.0, 0.0, 1.0])
        eps = 1e-6
        with np.errstate(divide="ignore", invalid="ignore"):
            j = np.stack([(pixel(p0 + [eps, 0, 0]) - pixel(p0)) / eps,
                          (pixel(p0 + [0, eps, 0]) - pixel(p0)) / eps], axis=1)
        if not np.all(np.isfinite(j)) or abs(np.linalg.det(j)) < 1e-12:
            raise InputError("the camera's projection is degenerate (no image axes)", None)
        jinv = np.linalg.inv(j)
        right = np.append(jinv @ [1.0, 0.0], 0.0) @ self.c2w[:3, :3]
        up = np.append(jinv @ [0.0, -1.0], 0.0) @ self.c2w[:3, :3]
        f = self.forward
        self.right = _unit(right - (right @ f) * f)
        up = up - (up @ f) * f - (up @ self.right) * self.right
        self.up = _unit(up)
        self.hand = 1.0 if _cross(self.right, self.up) @ f > 0 else -1.0

    def to_camera(self, p) -> np.ndarray:
        return np.asarray(p, np.float64) @ self.w2c[:3, :3] + self.w2c[3, :3]

    def toward_camera(self, points) -> np.ndarray:
        """Unit world directions from ``points`` (..., 3) back along their lines of sight (towards a
        perspective camera's position; against the view direction of an orthographic one).  NaN
        where a point has no line of sight (it is at the camera's position)."""
        p = np.asarray(points, np.float64)
        q = p @ self.w2n[:3] + self.w2n[3]
        m = self.c2n
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = q[..., 0] / q[..., 3], q[..., 1] / q[..., 3]
            # the sight line's direction (camera z = 1 per unit), as in rgbaz.core.camera.sight_lines_ndc
            a11, a12 = m[0, 0] - u * m[0, 3], m[1, 0] - u * m[1, 3]
            a21, a22 = m[0, 1] - v * m[0, 3], m[1, 1] - v * m[1, 3]
            det = a11 * a22 - a12 * a21
            s1, s2 = -(m[2, 0] - u * m[2, 3]), -(m[2, 1] - v * m[2, 3])
            b = np.stack([(s1 * a22 - a12 * s2) / det, (a11 * s2 - s1 * a21) / det, np.ones_like(u)], axis=-1)
        return -_units(b @ self.c2w[:3, :3])


def _units(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` (..., 3) scaled to length 1 (NaN where zero)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return v / np.sqrt((v * v).sum(axis=-1))[..., None]


def _dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(axis=-1)


@dataclass
class CardFrame:
    """A placed card: centre, unit axes (right, up, normal towards the front) and size in world units."""

    centre: np.ndarray
    right: np.ndarray
    up: np.ndarray
    normal: np.ndarray
    width: float
    height: float

    def corners(self, rect=(0.0, 0.0, 1.0, 1.0)) -> np.ndarray:
        """World corners at texture (s, t) = (0, 0), (1, 0), (1, 1), (0, 1): top-left first, clockwise
        as seen from the front; of the texture rectangle ``rect`` = (s0, t0, s1, t1) if given."""
        return corner_points(self.centre[None], self.right[None], self.up[None], np.array([self.width]),
                             np.array([self.height]), np.asarray(rect, np.float64)[None])[0]


def corner_points(centre, right, up, width, height, rect) -> np.ndarray:
    """(N, 4, 3) world corners of the texture rectangles ``rect`` (N, 4) = (s0, t0, s1, t1) of N cards."""
    o = centre - right * (width / 2)[:, None] + up * (height / 2)[:, None]
    es = right * width[:, None]
    et = -up * height[:, None]
    s = rect[:, [0, 2, 2, 0]]
    t = rect[:, [1, 1, 3, 3]]
    return o[:, None] + s[..., None] * es[:, None] + t[..., None] * et[:, None]


FACING_CODES = {name: k for k, name in enumerate(FACINGS)}


def card_frames(view: View, at, width, height, *, bottom, facing, normal, up, roll, labels=None) -> list:
    """Place N cards at once (see the module notes): their axes from ``facing`` (codes of
    :data:`FACING_CODES`), then ``roll`` degrees about the anchor (``bottom``: the base is at ``at``).

    All arguments are arrays over the cards (``normal`` NaN where unused).
    Returns a list of :class:`CardFrame`.
    """
    at = np.asarray(at, np.float64).reshape(-1, 3)
    n_cards = len(at)
    width = np.broadcast_to(np.asarray(width, np.float64), (n_cards,))
    height = np.broadcast_to(np.asarray(height, np.float64), (n_cards,))
    bottom = np.broadcast_to(np.asarray(bottom, bool), (n_cards,))
    facing = np.broadcast_to(np.asarray(facing, np.int64), (n_cards,))
    world_up = _units(np.broadcast_to(np.asarray(up, np.float64), (n_cards, 3)))
    normal = np.broadcast_to(np.asarray(normal, np.float64), (n_cards, 3))
    theta = np.radians(np.broadcast_to(np.asarray(roll, np.float64), (n_cards,)))
    cr, sr = np.cos(theta)[:, None], np.sin(theta)[:, None]
    labels = labels or [f"card {k}" for k in range(n_cards)]
    vp, cyl, fixed = (facing == FACING_CODES[f] for f in ("view-plane", "cylindrical", "fixed"))
    cam_facing = facing == FACING_CODES["camera"]

    def fail(mask, msg):
        k = int(np.flatnonzero(mask)[0])
        raise UsageError(f"{labels[k]}: {msg}" if labels[k] != "card" else msg)

    def axes(centre):
        t = view.toward_camera(centre)
        if np.any((cam_facing | cyl) & ~np.all(np.isfinite(t), axis=1)):
            fail((cam_facing | cyl) & ~np.all(np.isfinite(t), axis=1),
                 "the card is at the camera's position: it has no direction to face")
        n = np.where(fixed[:, None], _units(np.where(np.isfinite(normal), normal, 1.0)), t)
        horiz = t - _dots(t, world_up)[:, None] * world_up
        flat = np.sqrt(_dots(horiz, horiz)) < 1e-9
        if np.any(cyl & flat):
            f = -view.forward
            alt = f - _dots(f[None], world_up)[:, None] * world_up
            horiz = np.where(flat[:, None], alt, horiz)
            if np.any(cyl & (np.sqrt(_dots(horiz, horiz)) < 1e-9)):
                fail(cyl & (np.sqrt(_dots(horiz, horiz)) < 1e-9), "the camera looks straight along the up "
                     "axis: a cylindrical card has no horizontal direction to face")
        n = np.where(cyl[:, None], _units(horiz), n)
        n = np.where(vp[:, None], -view.forward, n)
        # up as close to world up as possible (the image's up where world up is along the normal)
        u = world_up - _dots(world_up, n)[:, None] * n
        weak = np.sqrt(_dots(u, u)) <= 1e-9
        if np.any(weak & fixed):  # a given normal along the up axis leaves the card's turn undefined
            fail(weak & fixed, "the card's normal (--normal) is parallel to its up axis (--up): give "
                 "another --up or --normal")
        if np.any(weak & ~cyl & ~vp):
            u2 = view.up[None] - _dots(view.up[None], n)[:, None] * n
            u = np.where(weak[:, None], u2, u)
            if np.any(~cyl & ~vp & (np.sqrt(_dots(u, u)) <= 1e-9)):
                fail(~cyl & ~vp & (np.sqrt(_dots(u, u)) <= 1e-9),
                     "the card's up axis is parallel to its normal: give another --up")
        u = np.where(cyl[:, None], world_up, _units(u))
        u = np.where(vp[:, None], view.up, u)
        r = np.where(vp[:, None], view.right, view.hand * np.cross(n, u))
        r, u = cr * r + sr * u, cr * u - sr * r
        return _units(r), _units(u), n

    def centre_of(u):
        return np.where(bottom[:, None], at + (height / 2)[:, None] * u, at)

    guess = centre_of(world_up)
    r, u, n = axes(guess)
    moving = cam_facing | cyl
    # the normal depends on the centre, which (bottom anchor, roll) depends on the axes
    for _ in range(8):
        c = centre_of(u)
        if not np.any(moving) or np.all(np.abs(c - guess) <= 1e-12 * np.maximum(1.0, np.abs(c))):
            break
        guess = c
        r, u, n = axes(guess)
    c = centre_of(u)
    return [CardFrame(c[k], r[k], u[k], n[k], float(width[k]), float(height[k])) for k in range(n_cards)]


def card_frame(cam, at, width: float, height: float, *, anchor: str = "center",
               facing: str = "camera", normal=None, up=(0.0, 1.0, 0.0), roll: float = 0.0) -> CardFrame:
    """Place one card (see :func:`card_frames`); ``cam`` is a :class:`rgbaz.core.camera.Camera` or a :class:`View`.

    >>> from rgbaz.core.model import Window
    >>> cam = Camera.from_fov(90.0, np.eye(4), Window(0, 0, 99, 99))
    >>> f = card_frame(cam, (0, 0, 5), 2.0, 1.0)
    >>> f.normal.round(6).tolist(), f.right.round(6).tolist(), f.up.round(6).tolist()
    ([-0.0, -0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    """
    view = cam if isinstance(cam, View) else View(cam)
    if facing not in FACING_CODES:
        raise UsageError(f"unknown facing '{facing}' (choose from {', '.join(FACINGS)})")
    nrm = np.full(3, np.nan) if normal is None else np.asarray(normal, np.float64)
    if facing == "fixed" and not np.all(np.isfinite(nrm)):
        raise UsageError("facing 'fixed' needs a normal (--normal X,Y,Z)")
    return card_frames(view, [at], width, height, bottom=anchor == "bottom", facing=FACING_CODES[facing],
                       normal=nrm, up=up, roll=roll, labels=["card"])[0]


# --------------------------------------------------------------------------- to kernel parameters

def _clip_near(poly: np.ndarray, znear: float) -> np.ndarray:
    """The part of a camera-space polygon ``(n, 3)`` with z >= znear (Sutherland-Hodgman)."""
    out = []
    n = len(poly)
    for i in range(n):
        p, q = poly[i - 1], poly[i]
        pin, qin = p[2] >= znear, q[2] >= znear
        if qin:
            if not pin:
                f = (znear - p[2]) / (q[2] - p[2])
                out.append(p + f * (q - p))
            out.append(q)
        elif pin:
            f = (znear - p[2]) / (q[2] - p[2])
            out.append(p + f * (q - p))
    return np.array(out).reshape(-1, 3)


@dataclass
class Placed:
    """A card at one time: where it is, and its texture."""

    frame: CardFrame
    texture: Texture
    color: tuple = (1.0, 1.0, 1.0)
    opacity: float = 1.0
    label: str = "card"


def behind_camera(view: View, frame: CardFrame) -> bool:
    return not float(view.to_camera(frame.corners())[:, 2].max()) > 0


def _outline_rows(view: View, polys: np.ndarray, origin, es, et, rects, region: Window, mults, level_rows,
                  nlevs, znear):
    """Kernel parameter rows of N cards whose visible outlines are the camera-space polygons ``polys``
    (N, V, 3) (all in front of the near plane); None where a card covers no pixel of ``region``."""
    from ..kernels import codes as K

    n_cards, nv = polys.shape[:2]
    x0w, y0w, ww, hw = view.win
    q = polys @ view.c2n[:3] + view.c2n[3]
    with np.errstate(divide="ignore", invalid="ignore"):
        px = x0w + ww * (q[..., 0] / q[..., 3])
        py = y0w + hw * (q[..., 1] / q[..., 3])
    ok = np.all(np.isfinite(px) & np.isfinite(py), axis=1)
    area2 = np.sum(px * np.roll(py, -1, axis=1) - np.roll(px, -1, axis=1) * py, axis=1)
    ok &= np.abs(area2) > 1e-12          # edge-on: the card is a line on screen
    with np.errstate(invalid="ignore"):
        bx0 = np.maximum(np.floor(np.nanmin(px, axis=1)), region.x0)
        by0 = np.maximum(np.floor(np.nanmin(py, axis=1)), region.y0)
        bx1 = np.minimum(np.ceil(np.nanmax(px, axis=1)) - 1, region.x1)
        by1 = np.minimum(np.ceil(np.nanmax(py, axis=1)) - 1, region.y1)
    ok &= (bx1 >= bx0) & (by1 >= by0)
    # texture (s, t, 1) -> world -> homogeneous NDC -> homogeneous pixel position
    w2n = view.w2n
    cols = np.stack([es @ w2n[:3], et @ w2n[:3], origin @ w2n[:3] + w2n[3]], axis=1)   # (N, 3, 4)
    m = np.stack([x0w * cols[..., 3] + ww * cols[..., 0], y0w * cols[..., 3] + hw * cols[..., 1],
                  cols[..., 3]], axis=1)                                                  # (N, 3, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        det = np.linalg.det(np.where(ok[:, None, None], m, np.eye(3)))
        ok &= np.isfinite(det) & (np.abs(det) > 0)
        h = np.linalg.inv(np.where(ok[:, None, None], m, np.eye(3)))
    ok &= np.all(np.isfinite(h), axis=(1, 2))
    h = h / np.abs(h).max(axis=(1, 2))[:, None, None]
    w2c = view.w2c
    dz = np.stack([es @ w2c[:3, 2], et @ w2c[:3, 2], origin @ w2c[:3, 2] + w2c[3, 2]], axis=1)
    p = np.zeros((n_cards, K.NPARAM))
    p[:, K.P_H:K.P_H + 9] = h.reshape(n_cards, 9)
    p[:, K.P_D:K.P_D + 3] = dz
    p[:, K.P_ZN:K.P_ZN + 3] = (dz[:, :, None] * h).sum(axis=1)
    p[:, K.P_NE] = nv
    sign = np.where(area2 > 0, 1.0, -1.0)[:, None]
    ax, ay = np.roll(px, 1, axis=1), np.roll(py, 1, axis=1)       # edge k runs from vertex k-1 to k
    ea, eb = -(py - ay) * sign, (px - ax) * sign
    norm = np.hypot(ea, eb)
    with np.errstate(divide="ignore", invalid="ignore"):
        ea, eb = np.where(norm > 0, ea / norm, 0.0), np.where(norm > 0, eb / norm, 0.0)
    ec = np.where(norm > 0, -(ea * ax + eb * ay), 0.0)      # a repeated vertex: an edge excluding nothing
    p[:, K.P_E:K.P_E + 3 * nv] = np.stack([ea, eb, ec], axis=-1).reshape(n_cards, 3 * nv)
    p[:, K.P_BOX:K.P_BOX + 4] = np.stack([bx0, by0, bx1, by1], axis=1)
    p[:, K.P_MUL:K.P_MUL + 4] = mults
    p[:, K.P_LEV] = level_rows
    p[:, K.P_NLEV] = nlevs
    p[:, K.P_ZNEAR] = znear
    p[:, K.P_RECT:K.P_RECT + 4] = rects
    return p, ok


def card_table(view: View, placed: list, region: Window, atlas: Atlas):
    """The kernel's parameter table (:mod:`rgbaz.kernels.card`) of the cards that cover some pixel of
    ``region`` (left out: behind the camera, edge-on, off screen): (rows (M, NPARAM), their pixel
    boxes, their indices in ``placed``)."""
    from ..kernels import codes as K

    n_cards = len(placed)
    if n_cards == 0:
        return np.zeros((0, K.NPARAM)), [], []
    centre = np.stack([pc.frame.centre for pc in placed])
    right = np.stack([pc.frame.right for pc in placed])
    up = np.stack([pc.frame.up for pc in placed])
    width = np.array([pc.frame.width for pc in placed])
    height = np.array([pc.frame.height for pc in placed])
    rects = np.array([pc.texture.extent for pc in placed], np.float64)
    full = np.tile([0.0, 0.0, 1.0, 1.0], (n_cards, 1))
    corners = corner_points(centre, right, up, width, height, full)
    origin, es, et = corners[:, 0], right * width[:, None], -up * height[:, None]
    # only the part of the texture that is not empty can cover anything: outline that part
    cam_pts = view.to_camera(corner_points(centre, right, up, width, height, rects))
    zmax = cam_pts[..., 2].max(axis=1)
    znear = NEAR_FRACTION * zmax
    level_rows = np.array([atlas.add(pc.texture) for pc in placed])
    nlevs = np.array([len(pc.texture.levels) for pc in placed])
    mults = np.array([list(np.asarray(pc.color, np.float64) * pc.opacity) + [pc.opacity] for pc in placed])
    front = zmax > 0
    whole = front & (cam_pts[..., 2].min(axis=1) >= znear)
    rows = np.zeros((n_cards, K.NPARAM))
    keep = np.zeros(n_cards, bool)
    idx = np.flatnonzero(whole)
    if idx.size:
        p, ok = _outline_rows(view, cam_pts[idx], origin[idx], es[idx], et[idx], rects[idx], region,
                              mults[idx], level_rows[idx], nlevs[idx], znear[idx])
        rows[idx], keep[idx] = p, ok
    for k in np.flatnonzero(front & ~whole):
        # crossing the camera plane: the part in front of the near plane, up to five edges
        vis = _clip_near(cam_pts[k], znear[k])
        if len(vis) < 3 or len(vis) > K.MAX_EDGES:
            continue
        p, ok = _outline_rows(view, vis[None], origin[k:k + 1], es[k:k + 1], et[k:k + 1], rects[k:k + 1],
                              region, mults[k:k + 1], level_rows[k:k + 1], nlevs[k:k + 1], znear[k:k + 1])
        rows[k], keep[k] = p[0], ok[0]
    kept = np.flatnonzero(keep)
    boxes = [Window(*(int(v) for v in rows[k, K.P_BOX:K.P_BOX + 4])) for k in kept]
    return np.ascontiguousarray(rows[kept]), boxes, [int(k) for k in kept]


class Atlas:
    """Every level of every texture in one float32 ``(N, 4)`` array and a level table ``(L, 3)``
    (offset, width, height), the layout the kernels read."""

    def __init__(self):
        self._rows: dict = {}
        self._chunks: list = []
        self._bounds: list = []
        self._table: list = []
        self._size = 0

    def add(self, tex: Texture) -> int:
        key = id(tex)
        if key not in self._rows:
            self._rows[key] = len(self._table)
            for lev, bounds in zip(tex.levels, tex.bounds, strict=True):
                h, w = lev.shape[:2]
                self._table.append((self._size, w, h))
                self._chunks.append(lev.reshape(-1, 4))
                self._bounds.append(bounds.reshape(-1, 2))
                self._size += w * h
        return self._rows[key]

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(texels ``(N, 4)`` float64, or float32 when large, bounds ``(N, 2)`` float32, level table
        ``(L, 3)`` int64)."""
        if not self._chunks:
            return np.zeros((1, 4), np.float32), np.zeros((1, 2), np.float32), np.zeros((0, 3), np.int64)
        # float64 texels read faster (no conversion per tap) while they fit in 256 MB
        kind = np.float64 if self._size <= (8 << 20) else np.float32
        atlas = np.ascontiguousarray(np.concatenate(self._chunks), kind)
        bounds = np.ascontiguousarray(np.concatenate(self._bounds), np.float32)
        return atlas, bounds, np.array(self._table, np.int64).reshape(-1, 3)


# --------------------------------------------------------------------------- rendering

@dataclass
class Quality:
    """Texture sampling per pixel (see :mod:`rgbaz.kernels.card`)."""

    kmin: int = KMIN
    kmax: int = KMAX
    density: float = DENSITY
    flat: float = FLAT
    smooth: float = SMOOTH

    @classmethod
    def named(cls, name: str) -> Quality:
        """``draft`` (few samples), ``normal`` (the default) or ``high`` (dense everywhere: slow)."""
        table = {"draft": cls(1, 4, 1.0, 1.0 / 256, 0.1), "normal": cls(),
                 "high": cls(4, 16, 4.0, 0.0, 0.0)}
        if name not in table:
            raise UsageError(f"unknown quality '{name}' (choose from {', '.join(table)})")
        return table[name]

    def args(self) -> tuple:
        return (self.kmin, self.kmax, self.density, self.flat, self.smooth)


def _chunks(height: int) -> int:
    from ..core.threads import configured_threads

    return max(1, min(height, 4 * configured_threads()))


def _row_capacity(boxes: list, window: Window) -> int:
    """Most fragments one row of ``window`` can receive: the sum of the cards' box widths on that row."""
    acc = np.zeros(window.height + 1, np.int64)
    for b in boxes:
        bb = b.intersect(window)
        if bb.is_empty:
            continue
        acc[bb.y0 - window.y0] += bb.width
        acc[bb.y1 - window.y0 + 1] -= bb.width
    return max(1, int(np.cumsum(acc).max()))


def _scratch(window: Window, boxes: list):
    from ..kernels import codes as K

    n = _chunks(window.height)
    cap = _row_capacity(boxes, window)
    return (np.zeros((n, cap, K.NFRAG)), np.zeros((n, cap), np.int64),
            np.zeros((n, window.width + 1), np.int64), np.zeros((n, 2, 2, K.MAX_POLY)))


def _nonempty_box(mask: np.ndarray, window: Window) -> Window:
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return Window(0, 0, -1, -1)
    return Window(window.x0 + int(cols[0]), window.y0 + int(rows[0]),
                  window.x0 + int(cols[-1]), window.y0 + int(rows[-1]))


def _empty_flat(ref: Reference) -> Layer:
    return Layer(np.zeros((0, 0, 4), np.float32), np.zeros((0, 0), np.float32), Window(0, 0, -1, -1),
                 ref.display_window, attributes=dict(ref.attributes),
                 channel_types={c: "float" for c in "RGBAZ"})


def _empty_deep(ref: Reference) -> DeepLayer:
    z = np.zeros(0, np.float32)
    return DeepLayer(np.zeros(1, np.int64), np.zeros((0, 4), np.float32), z, z.copy(), Window(0, 0, -1, -1),
                     ref.display_window, attributes=dict(ref.attributes), tidy=True,
                     channel_types={c: "float" for c in "RGBAZ"})


def render(placed: list, ref: Reference, *, deep: bool = False, quality: Quality | None = None,
           log: Callable | None = None):
    """Render cards into one layer: a flat :class:`Layer` (cards composited per pixel in depth order with
    ``over``) or, with ``deep``, a :class:`DeepLayer` with one point sample per card per covered pixel.

    The data window is the bounding box of the non-empty pixels (inside the
    reference's display and data windows); cards that cover nothing there
    (behind the camera, edge-on, off screen) are left out.
    """
    from ..kernels import codes as K

    from ..kernels.aot import kernels

    kc = kernels("card")
    q = quality or Quality()
    view = View(ref.camera)
    atlas = Atlas()
    P, boxes, kept = card_table(view, placed, ref.region, atlas)
    if log:
        for k in sorted(set(range(len(placed))) - set(kept)):
            log(f"{placed[k].label}: covers no pixel (behind the camera, edge-on or off screen)")
    if not kept:
        return _empty_deep(ref) if deep else _empty_flat(ref)
    tex, bounds, table = atlas.arrays()
    window = boxes[0]
    for b in boxes[1:]:
        window = window.union(b)
    from ..core.limits import check_window

    check_window(window, ref.name, what="the cards' window", bytes_per_pixel=24)
    frag, perm, starts, poly = _scratch(window, boxes)
    h, w = window.shape
    args = (P, table, tex, bounds, window.x0, window.y0, w, h) + q.args()
    none_f = np.zeros((1, 1, 4), np.float32)
    none_z = np.zeros((1, 1), np.float32)
    none_i = np.zeros(1, np.int64)
    if not deep:
        rgba = np.zeros((h, w, 4), np.float32)
        z = np.full((h, w), np.inf, np.float32)
        kc.render_rows(*args, K.MODE_FLAT, frag, perm, starts, poly, rgba, z, none_i, none_i,
                       none_f[0], none_z[0], 0, frag.shape[0])
        box = _nonempty_box(np.isfinite(z), window)
        if box.is_empty:
            return _empty_flat(ref)
        ys, xs = box.slices_in(window)
        return Layer(np.ascontiguousarray(rgba[ys, xs]), np.ascontiguousarray(z[ys, xs]), box,
                     ref.display_window, attributes=dict(ref.attributes),
                     channel_types={c: "float" for c in "RGBAZ"})
    counts = np.zeros(h * w, np.int64)
    kc.render_rows(*args, K.MODE_COUNT, frag, perm, starts, poly, none_f, none_z, counts, none_i,
                   none_f[0], none_z[0], 0, frag.shape[0])
    box = _nonempty_box(counts.reshape(h, w) > 0, window)
    if box.is_empty:
        return _empty_deep(ref)
    ys, xs = box.slices_in(window)
    sub = counts.reshape(h, w)[ys, xs]
    offsets = np.zeros(sub.size + 1, np.int64)
    np.cumsum(sub.ravel(), out=offsets[1:])
    n = int(offsets[-1])
    from ..core.limits import check_samples

    check_samples(n, box, ref.name, bytes_per_sample=20, what="the deep card layer")
    drgba = np.zeros((n, 4), np.float32)
    dz = np.zeros(n, np.float32)
    frag, perm, starts, poly = _scratch(box, boxes)
    kc.render_rows(P, table, tex, bounds, box.x0, box.y0, box.width, box.height, *q.args(),
                   K.MODE_DEEP, frag, perm, starts, poly, none_f, none_z, none_i, offsets, drgba, dz, 0, frag.shape[0])
    return DeepLayer(offsets, drgba, dz, dz.copy(), box, ref.display_window, has_zback=False,
                     attributes=dict(ref.attributes), tidy=True,
                     channel_types={c: "float" for c in "RGBAZ"})


# --------------------------------------------------------------------------- cards at a time

def place_all(specs: list, view: View, time: float, textures: TextureCache, files: list | None = None) -> list:
    """The cards of ``specs`` at ``time``: their sprites (``files``, one per card, when the caller
    has chosen them already), (interpolated) positions and frames."""
    if not specs:
        return []
    files = files if files is not None else [s.texture_at(time) for s in specs]
    texs = [textures.get(f, s.colorspace) for s, f in zip(specs, files, strict=True)]
    widths = np.array([s.size[0] for s in specs], np.float64)
    heights = np.array([s.size[1] if s.size[1] is not None else s.size[0] * t.height / t.width
                        for s, t in zip(specs, texs, strict=True)], np.float64)
    frames = card_frames(
        view, np.stack([s.position_at(time) for s in specs]), widths, heights,
        bottom=np.array([s.anchor == "bottom" for s in specs]),
        facing=np.array([FACING_CODES[s.facing] for s in specs]),
        normal=np.array([s.normal if s.normal is not None else (np.nan,) * 3 for s in specs], np.float64),
        up=np.array([s.up for s in specs], np.float64), roll=np.array([s.roll for s in specs], np.float64),
        labels=[s.label for s in specs])
    return [Placed(f, t, tuple(s.color), float(s.opacity), s.label)
            for s, t, f in zip(specs, texs, frames, strict=True)]


def place(spec: CardSpec, view: View, time: float, textures: TextureCache) -> Placed:
    """``spec`` at ``time``: its sprite, its (interpolated) position and its frame."""
    return place_all([spec], view, time, textures)[0]


def render_cards(specs: list, ref: Reference, time: float = 0.0, *, deep: bool = False,
                 textures: TextureCache | None = None, quality: Quality | None = None,
                 log: Callable | None = None, warn: Callable | None = None, files: list | None = None):
    """Render card specifications at ``time`` against the reference camera (see :func:`render`).

    A card wholly behind the camera leaves the layer empty (with a warning).
    """
    textures = textures or TextureCache(warn)
    # a card far outside the camera's view overflows in its projection: it covers nothing, which
    # render() says (-v); numpy's overflow warnings would say nothing the user can act on
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return _render_cards(specs, ref, time, deep, textures, quality, log, warn, files)


def _render_cards(specs, ref, time, deep, textures, quality, log, warn, files):
    view = View(ref.camera)
    placed = place_all(specs, view, time, textures, files)
    if warn:
        for pc in placed:
            if behind_camera(view, pc.frame):
                cz = float(view.to_camera(pc.frame.centre)[2])
                warn(f"{pc.label}: the card is behind the camera (camera z {cz:.4g}): it covers nothing")
    return render(placed, ref, deep=deep, quality=quality, log=log)
