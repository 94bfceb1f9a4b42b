"""Billboards and cards (seed section A.5): textured quads placed in world space, made into layers.

A card is a planar, partly transparent, textured quad standing in for a
complex object (a tree, a cloud, fire).  It becomes an ordinary rgbaz layer
(premultiplied colour, coverage alpha, Z the camera depth of the card's plane,
closest-filtered), so ``comp`` joins it to rendered layers and anti-aliases
where it crosses them.  The camera and the windows come from a reference
layer's header (``worldToCamera`` / ``worldToNDC``, :class:`rgbaz.camera.Camera`).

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

Textures (:func:`read_texture`): EXR, PNG, TIFF or anything OpenImageIO
reads.  Colour is made linear and premultiplied once on read: a texture
stored as 8- or 16-bit integers is taken as sRGB-encoded unless its header
names a linear colour space, a float texture as linear unless its header
says sRGB (``colorspace`` overrides); the sRGB curve is applied to
unpremultiplied colour, and unassociated alpha (PNG, TIFF with unassociated
alpha) is premultiplied after it.  A texture without alpha is opaque.
Sampling is mip-mapped (levels are exact area averages, any size) and
anisotropic; see :mod:`rgbaz.kernels.card`.

Animation: a sprite loop (:class:`Loop`) picks the texture by frame,
wrapping around; keyframed positions (:class:`Keyframes`) are interpolated
linearly, also at fractional times (sub-frames for ``rgbaz blur``).
"""
from __future__ import annotations

import functools
import json
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..camera import Camera, parse_floats
from ..errors import InputError, UsageError
from ..model import DeepLayer, Layer, Window

FACINGS = ("camera", "cylindrical", "view-plane", "fixed")
ANCHORS = ("center", "bottom")
COLORSPACES = ("auto", "linear", "srgb")

#: sampling of the texture per pixel where it varies (see rgbaz.kernels.card): at least KMIN and at
#: most KMAX samples per screen axis, DENSITY samples per texel of the mip level used; one sample
#: where it varies by at most FLAT around the pixel, 2 x 2 where by at most SMOOTH
KMIN, KMAX, DENSITY, FLAT, SMOOTH = 4, 8, 1.25, 1.0 / 1024, 0.03

#: the near plane of the clip, relative to the card's largest camera depth
NEAR_FRACTION = 1e-6


# --------------------------------------------------------------------------- cards as specified

@dataclass
class CardSpec:
    """One card as the user gives it (``rgbaz card`` flags, or one entry of a card list)."""

    image: str | None = None
    loop: str | None = None
    loop_offset: int = 0
    at: tuple | None = None
    path: Keyframes | None = None
    size: tuple = (1.0, None)
    anchor: str = "center"
    facing: str = "camera"
    normal: tuple | None = None
    up: tuple = (0.0, 1.0, 0.0)
    roll: float = 0.0
    color: tuple = (1.0, 1.0, 1.0)
    opacity: float = 1.0
    colorspace: str = "auto"
    label: str = "card"

    def validate(self) -> None:
        where = f"{self.label}: " if self.label != "card" else ""
        if (self.image is None) == (self.loop is None):
            raise UsageError(f"{where}give an image or a loop pattern (one of them)")
        if self.at is None and self.path is None:
            raise UsageError(f"{where}give a position (--at X,Y,Z) or keyframes (--path FILE)")
        if self.anchor == "centre":
            self.anchor = "center"
        if self.anchor not in ANCHORS:
            raise UsageError(f"{where}unknown anchor '{self.anchor}' (choose from {', '.join(ANCHORS)})")
        if self.facing not in FACINGS:
            raise UsageError(f"{where}unknown facing '{self.facing}' (choose from {', '.join(FACINGS)})")
        if self.facing == "fixed" and self.normal is None:
            raise UsageError(f"{where}facing 'fixed' needs a normal (--normal X,Y,Z)")
        if self.normal is not None and not np.linalg.norm(self.normal) > 0:
            raise UsageError(f"{where}the normal must not be zero")
        if not np.linalg.norm(self.up) > 0:
            raise UsageError(f"{where}the up axis must not be zero")
        w, h = self.size
        if not (math.isfinite(w) and w > 0) or (h is not None and not (math.isfinite(h) and h > 0)):
            raise UsageError(f"{where}the size must be positive (got {w}{'' if h is None else f',{h}'}): "
                             "a card of zero size covers nothing")
        if not math.isfinite(self.roll):
            raise UsageError(f"{where}the roll must be a finite angle")
        if not (0.0 <= self.opacity <= 1.0):
            raise UsageError(f"{where}the opacity must be between 0 and 1, got {self.opacity}")
        if len(self.color) != 3 or not all(math.isfinite(c) for c in self.color):
            raise UsageError(f"{where}the color wants three finite numbers R,G,B")
        if self.colorspace not in COLORSPACES:
            raise UsageError(f"{where}unknown texture colour space '{self.colorspace}' "
                             f"(choose from {', '.join(COLORSPACES)})")

    @property
    def animated(self) -> bool:
        return self.loop is not None or self.path is not None

    def texture_at(self, time: float) -> str:
        if self.loop is None:
            return self.image
        return Loop.of(self.loop).file_at(frame_of(time), self.loop_offset)

    def position_at(self, time: float) -> np.ndarray:
        if self.path is not None:
            return self.path.at(time)
        return np.asarray(self.at, np.float64)


def frame_of(time: float) -> int:
    """The frame whose interval ``[F - 0.5, F + 0.5)`` holds ``time`` (sub-frames use their frame's sprite)."""
    return int(math.floor(time + 0.5))


# --------------------------------------------------------------------------- keyframes and loops

@dataclass
class Keyframes:
    """Keyframed world positions, linearly interpolated; held constant before the first and after the last key."""

    frames: np.ndarray
    points: np.ndarray
    source: str = ""

    def at(self, time: float) -> np.ndarray:
        return np.array([np.interp(float(time), self.frames, self.points[:, k]) for k in range(3)])

    @classmethod
    def from_rows(cls, rows, source: str) -> Keyframes:
        if not rows:
            raise InputError("no keyframes (want lines of frame,x,y,z)", source)
        arr = np.asarray(rows, np.float64)
        if arr.ndim != 2 or arr.shape[1] != 4 or not np.all(np.isfinite(arr)):
            raise InputError("keyframes must be finite frame,x,y,z", source)
        order = np.argsort(arr[:, 0], kind="stable")
        arr = arr[order]
        if np.any(np.diff(arr[:, 0]) == 0):
            dup = arr[1:, 0][np.diff(arr[:, 0]) == 0][0]
            raise InputError(f"frame {dup:g} is keyed twice", source)
        return cls(arr[:, 0].copy(), arr[:, 1:].copy(), source)

    @classmethod
    def read(cls, path: str) -> Keyframes:
        """CSV (``frame,x,y,z`` per line; ``#`` comments and a header line are skipped) or JSON."""
        try:
            with open(path) as fh:
                text = fh.read()
        except OSError as e:
            raise InputError(f"cannot read keyframes: {e.strerror or e}", path) from None
        if path.lower().endswith(".json") or text.lstrip()[:1] in ("[", "{"):
            try:
                data = json.loads(text)
            except json.JSONDecodeError as e:
                raise InputError(f"not valid JSON: {e}", path) from None
            return cls.from_json(data, path)
        rows = []
        for n, line in enumerate(text.splitlines(), 1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            parts = [p for p in re.split(r"[,;\s]+", line) if p]
            try:
                vals = [float(p) for p in parts]
            except ValueError:
                if not rows:
                    continue  # a header line
                raise InputError(f"line {n}: not numbers: '{line}'", path) from None
            if len(vals) != 4:
                raise InputError(f"line {n}: want frame,x,y,z, got {len(vals)} values", path)
            rows.append(vals)
        return cls.from_rows(rows, path)

    @classmethod
    def from_json(cls, data, source: str) -> Keyframes:
        """``[[f, x, y, z], ...]``, ``[{"frame": f, "x": .., "y": .., "z": ..} | {"frame": f, "at": [..]}]``,
        or either under a ``"keys"`` member."""
        if isinstance(data, dict):
            data = data.get("keys", data.get("path"))
        if not isinstance(data, list):
            raise InputError("keyframes JSON wants a list of [frame, x, y, z] or {frame, x, y, z}", source)
        rows = []
        for k, e in enumerate(data):
            try:
                if isinstance(e, dict):
                    p = e["at"] if "at" in e else [e["x"], e["y"], e["z"]]
                    rows.append([float(e["frame"])] + [float(v) for v in p])
                else:
                    rows.append([float(v) for v in e])
            except (KeyError, TypeError, ValueError):
                raise InputError(f"keyframe {k}: want [frame, x, y, z] or {{frame, x, y, z}}", source) from None
        return cls.from_rows(rows, source)


_TOKEN = re.compile(r"%0?(\d*)d|#+|@+")


@dataclass
class Loop:
    """A sprite loop: the files of a frame pattern (``fire.####.png``) that exist, in frame order."""

    pattern: str
    numbers: list
    files: list

    @classmethod
    def of(cls, pattern: str) -> Loop:
        hit = _LOOPS.get(pattern)
        if hit is None:
            hit = _LOOPS[pattern] = cls.scan(pattern)
        return hit

    @classmethod
    def scan(cls, pattern: str) -> Loop:
        """The existing files of ``pattern``.  The one place that lists a pattern's files on disk
        (:mod:`rgbaz.sequence` has no such function yet)."""
        folder, base = os.path.split(pattern)
        matches = list(_TOKEN.finditer(base))
        if not matches:
            raise UsageError(f"loop '{pattern}' has no frame token (#, @ or %04d)")
        m = matches[-1]
        tok = m.group(0)
        width = int(m.group(1) or 0) if tok.startswith("%") else len(tok)
        rx = re.compile(re.escape(base[:m.start()]) + r"(-?\d+)" + re.escape(base[m.end():]) + r"\Z")
        found = []
        try:
            names = os.listdir(folder or ".")
        except OSError as e:
            raise InputError(f"cannot list the loop's folder: {e.strerror or e}", pattern) from None
        for name in names:
            hit = rx.match(name)
            if hit and len(hit.group(1).lstrip("-")) >= width:
                found.append((int(hit.group(1)), os.path.join(folder, name)))
        if not found:
            raise InputError("no files match this loop pattern", pattern)
        found.sort()
        nums = [n for n, _ in found]
        if len(set(nums)) != len(nums):
            raise InputError("two files of the loop have the same frame number", pattern)
        return cls(pattern, nums, [f for _, f in found])

    def index(self, frame: int, offset: int = 0) -> int:
        """Position in the loop of output frame ``frame``: frame ``first`` shows the first sprite
        (shifted by ``offset``), wrapping around after the last."""
        return (int(frame) + int(offset) - self.numbers[0]) % len(self.files)

    def file_at(self, frame: int, offset: int = 0) -> str:
        return self.files[self.index(frame, offset)]


_LOOPS: dict = {}


# --------------------------------------------------------------------------- textures

@dataclass
class Texture:
    """A premultiplied linear RGBA texture: its mip levels (float32 ``(h, w, 4)`` each, finest first)
    and, per level, bounds on how much it varies and how large it is around each texel
    (:func:`bound_levels`)."""

    levels: list
    bounds: list
    source: str = ""
    has_alpha: bool = True

    @functools.cached_property
    def extent(self) -> tuple:
        """(s0, t0, s1, t1): the texture rectangle outside which every texel is zero (all of it if none is)."""
        ne = self.bounds[0][..., 1] > 0
        rows, cols = np.flatnonzero(ne.any(axis=1)), np.flatnonzero(ne.any(axis=0))
        if rows.size == 0:
            return (0.0, 0.0, 1.0, 1.0)
        h, w = ne.shape
        # bounds[0] is dilated by a texel, and bilinear reaches half a texel further
        return (max(0.0, (cols[0] - 0.5) / w), max(0.0, (rows[0] - 0.5) / h),
                min(1.0, (cols[-1] + 1.5) / w), min(1.0, (rows[-1] + 1.5) / h))

    @property
    def width(self) -> int:
        return self.levels[0].shape[1]

    @property
    def height(self) -> int:
        return self.levels[0].shape[0]


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """The sRGB decoding curve (IEC 61966-2-1), applied to encoded values in [0, 1]."""
    v = np.asarray(v, np.float32)
    if v.size > 4096:
        k = np.round(v * np.float32(255.0))
        if np.all((np.abs(v * np.float32(255.0) - k) < 1e-3) & (k >= 0) & (k <= 255)):
            # 8-bit values (most sRGB textures): one table look-up each
            return _SRGB_LUT[k.astype(np.uint8)]
    return _srgb_curve(v)


def _srgb_curve(v):
    return np.where(v <= 0.04045, v / 12.92, ((np.maximum(v, 0.04045) + 0.055) / 1.055) ** 2.4).astype(np.float32)


_SRGB_LUT = _srgb_curve(np.arange(256, dtype=np.float32) / np.float32(255.0))


def _area_weights(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices and weights (``(n_out, taps)``) of an exact box (area) resampling from n_in to n_out texels."""
    f = n_in / n_out
    taps = int(math.ceil(f)) + 1
    j = np.arange(n_out)[:, None]
    lo = np.floor(j * f).astype(np.int64)
    idx = lo + np.arange(taps)[None, :]
    left = np.maximum(idx, j * f)
    right = np.minimum(idx + 1, (j + 1) * f)
    w = np.clip(right - left, 0.0, None) / f
    return np.clip(idx, 0, n_in - 1), w


def _downsample(img: np.ndarray, h: int, w: int) -> np.ndarray:
    if img.shape[0] == 2 * h and img.shape[1] == 2 * w:  # exact halving: the common case, 2 x 2 means
        a = img.astype(np.float64)
        return (0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2])).astype(np.float32)
    iy, wy = _area_weights(img.shape[0], h)
    ix, wx = _area_weights(img.shape[1], w)
    rows = np.zeros((h, img.shape[1], 4), np.float64)
    for k in range(iy.shape[1]):
        rows += wy[:, k, None, None] * img[iy[:, k]]
    out = np.zeros((h, w, 4), np.float64)
    for k in range(ix.shape[1]):
        out += wx[None, :, k, None] * rows[:, ix[:, k]]
    return out.astype(np.float32)


def _dilate(a: np.ndarray, op) -> np.ndarray:
    """``op`` (np.maximum or np.minimum) over each element's 3 x 3 neighbourhood (edges replicated),
    as two passes of three."""
    out = a.copy()
    out[1:] = op(out[1:], a[:-1])
    out[:-1] = op(out[:-1], a[1:])
    rows = out.copy()
    out[:, 1:] = op(out[:, 1:], rows[:, :-1])
    out[:, :-1] = op(out[:, :-1], rows[:, 1:])
    return out


def _block_max(a: np.ndarray, h: int, w: int) -> np.ndarray:
    """Maximum over the texels each texel of an (h, w) level covers (the area resampling's support)."""
    iy, wy = _area_weights(a.shape[0], h)
    ix, wx = _area_weights(a.shape[1], w)
    rows = np.full((h, a.shape[1]), -np.inf, np.float32)
    for k in range(iy.shape[1]):
        rows = np.where(wy[:, k, None] > 0, np.maximum(rows, a[iy[:, k]]), rows)
    out = np.full((h, w), -np.inf, np.float32)
    for k in range(ix.shape[1]):
        out = np.where(wx[None, :, k] > 0, np.maximum(out, rows[:, ix[:, k]]), out)
    return out


def bound_levels(levels: list) -> list:
    """Per mip level, for each texel, two bounds on the finest level around it (float32 ``(h, w, 2)``):

    * roughness: the largest spread (max - min, over the channels) of any
      3 x 3 block of finest texels within the texel and its eight neighbours;
    * peak: the largest absolute value of any channel there.

    The kernel reads them at the level whose texels are as big as a pixel's
    footprint, so they hold over the whole footprint.  Where the peak is 0
    the pixel is empty; where the texture is flat (no texel differs from its
    neighbours by more than ``flat``) one sample is exact, where it is
    smooth (locally almost linear) 2 x 2 samples are; elsewhere it takes as
    many as the footprint needs.
    """
    base = levels[0]
    spread = (_dilate(base, np.maximum) - _dilate(base, np.minimum)).max(axis=-1).astype(np.float32)
    peak = np.abs(base).max(axis=-1).astype(np.float32)
    out = [np.stack([_dilate(spread, np.maximum), _dilate(peak, np.maximum)], axis=-1)]
    for lev in levels[1:]:
        spread = _block_max(spread, lev.shape[0], lev.shape[1])
        peak = _block_max(peak, lev.shape[0], lev.shape[1])
        out.append(np.stack([_dilate(spread, np.maximum), _dilate(peak, np.maximum)], axis=-1))
    return out


def mip_levels(img: np.ndarray) -> list:
    """Level 0 and its area averages, halving (rounding up) to 1 x 1; any size, not only powers of two."""
    levels = [np.ascontiguousarray(img, np.float32)]
    while levels[-1].shape[0] > 1 or levels[-1].shape[1] > 1:
        h, w = levels[-1].shape[:2]
        levels.append(_downsample(levels[-1], max(1, (h + 1) // 2), max(1, (w + 1) // 2)))
    return levels


def _is_linear_name(cs: str) -> bool:
    c = cs.lower()
    return "lin" in c or c in ("raw", "scene_linear", "acescg", "aces2065-1")


def _is_srgb_name(cs: str) -> bool:
    c = cs.lower()
    return "srgb" in c and "lin" not in c or c in ("gamma22", "rec709", "g22_rec709")


def texture_from_array(pixels: np.ndarray, *, unassociated: bool, encoded: bool, source: str = "") -> Texture:
    """A :class:`Texture` from ``(h, w, 4)`` values: linearised when ``encoded`` (sRGB), premultiplied
    when ``unassociated``; colour stored premultiplied by an associated alpha is decoded unpremultiplied."""
    px = np.array(pixels, np.float32)
    if px.ndim != 3 or px.shape[2] != 4 or px.shape[0] < 1 or px.shape[1] < 1:
        raise InputError("a texture must be a non-empty (h, w, 4) image", source)
    a = px[..., 3:4]
    if encoded:
        if unassociated:
            px[..., :3] = srgb_to_linear(px[..., :3])
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                straight = np.where(a > 0, px[..., :3] / a, px[..., :3])
            px[..., :3] = np.where(a > 0, srgb_to_linear(straight) * a, srgb_to_linear(px[..., :3]))
    if unassociated:
        px[..., :3] *= a
    levels = mip_levels(px)
    return Texture(levels, bound_levels(levels), source)


def read_texture(path: str, colorspace: str = "auto", warn: Callable | None = None) -> Texture:
    """Read an image with OpenImageIO into a linear premultiplied :class:`Texture` (see the module notes).

    The texture covers the image's display window; for an EXR whose data
    window is smaller, the rest is transparent.  Channels: R G B A (or Y, or
    Y A; an alpha-only image is white with that alpha); no alpha: opaque.
    """
    import OpenImageIO as oiio

    from ..threads import configure_threads

    configure_threads()
    if not os.path.exists(path):
        raise InputError("no such texture file", path)
    if os.path.isdir(path):
        raise InputError("is a folder, not an image", path)
    with open(path, "rb") as fh:
        is_exr = fh.read(4) == b"\x76\x2f\x31\x01"
    if is_exr:
        from ..io.validate import check_file
        check_file(path, path)
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # we premultiply ourselves, after linearising
    inp = oiio.ImageInput.open(path, config)
    if inp is None:
        msg = (oiio.geterror() or "cannot be read as an image").strip().splitlines()
        raise InputError(f"cannot read texture: {msg[0] if msg else 'unknown format'}", path)
    try:
        spec = inp.spec()
        if spec.deep:
            raise InputError("is a deep image; a texture must be flat", path)
        data = inp.read_image(0, 0, 0, spec.nchannels, "float")
        if data is None:
            raise InputError(f"cannot read texture: {inp.geterror() or 'read failed'}", path)
    finally:
        inp.close()
    data = np.asarray(data, np.float32).reshape(spec.height, spec.width, spec.nchannels)
    names = [n.split(".")[-1] for n in spec.channelnames]
    lookup = {n.upper(): i for i, n in enumerate(names)}
    ai = spec.alpha_channel if spec.alpha_channel >= 0 else lookup.get("A")
    ci = [lookup.get(c) for c in "RGB"]
    rgba = np.zeros((spec.height, spec.width, 4), np.float32)
    if all(i is not None for i in ci):
        for k, i in enumerate(ci):
            rgba[..., k] = data[..., i]
    else:
        grey = lookup.get("Y")
        if grey is None:
            grey = next((i for i in range(spec.nchannels) if i != ai), None)
        if grey is None:
            rgba[..., :3] = 1.0  # alpha only: white, shaped by its alpha
        else:
            rgba[..., :3] = data[..., grey, None]
    has_alpha = ai is not None
    if has_alpha:
        rgba[..., 3] = data[..., ai]
    else:
        rgba[..., 3] = 1.0
        if warn:
            warn(f"{path}: the texture has no alpha channel: the card is opaque")
    unassociated = has_alpha and bool(spec.get_int_attribute("oiio:UnassociatedAlpha", 0))
    fmt = str(spec.format)
    integer = fmt.startswith("uint") or fmt.startswith("int")
    cs = spec.get_string_attribute("oiio:ColorSpace", "")
    if colorspace == "auto":
        encoded = (integer and not _is_linear_name(cs)) or (not integer and bool(cs) and _is_srgb_name(cs))
    else:
        encoded = colorspace == "srgb"
    # the image's display window is the texture; pixels of the data window outside it are dropped
    fw, fh = max(1, spec.full_width), max(1, spec.full_height)
    if (spec.x, spec.y, spec.width, spec.height) != (spec.full_x, spec.full_y, fw, fh):
        canvas = np.zeros((fh, fw, 4), np.float32)
        ox, oy = spec.x - spec.full_x, spec.y - spec.full_y
        x0, y0 = max(ox, 0), max(oy, 0)
        x1, y1 = min(ox + spec.width, fw), min(oy + spec.height, fh)
        if x1 > x0 and y1 > y0:
            canvas[y0:y1, x0:x1] = rgba[y0 - oy:y1 - oy, x0 - ox:x1 - ox]
        rgba = canvas
    tex = texture_from_array(rgba, unassociated=unassociated, encoded=encoded, source=path)
    tex.has_alpha = has_alpha
    return tex


class TextureCache:
    """Textures by (path, colour space), read once per process (a forest shares a few images)."""

    def __init__(self, warn: Callable | None = None):
        self._items: dict = {}
        self.warn = warn

    def get(self, path: str, colorspace: str = "auto") -> Texture:
        key = (os.path.abspath(path), colorspace)
        if key not in self._items:
            self._items[key] = read_texture(path, colorspace, self.warn)
        return self._items[key]


# --------------------------------------------------------------------------- the reference camera

@dataclass
class Reference:
    """What a card layer takes from its reference layer: the camera, the windows and the camera attributes."""

    camera: Camera
    display_window: Window
    data_window: Window
    attributes: dict
    name: str = ""

    @property
    def region(self) -> Window:
        """Where cards are rendered: the display window and the reference's data window (overscan)."""
        return self.display_window.union(self.data_window)


@dataclass
class _HeaderOnly:
    attributes: dict
    display_window: Window
    name: str


def read_reference(spec: str, *, fov: float | None = None, matrix=None) -> Reference:
    """The camera and windows of ``FILE[:NAME]`` from its header alone (no pixels are decoded).

    A missing ``worldToCamera`` or ``worldToNDC`` is an :class:`InputError`
    naming the attribute (and the flags that can stand in for it).
    """
    from ..io.exr import choose_part, open_input, read_attributes, spec_windows, split_spec

    path, name = split_spec(spec)
    inp = open_input(path)
    try:
        choice = choose_part(inp, path, name)
        data_w, disp_w = spec_windows(choice.spec)
    finally:
        inp.close()
    attrs = read_attributes(spec)
    cam = Camera.of_layer(_HeaderOnly(attrs, disp_w, path), fov=fov, matrix=matrix)
    # the card layers carry the reference's attributes (frame rate, chromaticities...), with the camera used
    keep = dict(attrs)
    for k, m in (("worldToCamera", cam.world_to_camera), ("worldToNDC", cam.world_to_ndc)):
        same = k in attrs and np.shape(attrs[k]) == np.shape(m) and np.array_equal(np.asarray(attrs[k], float), m)
        if not same:  # the file's own (type and bytes) when the camera is the file's
            keep[k] = m
    return Reference(cam, disp_w, data_w, keep, path)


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
            # the sight line's direction (camera z = 1 per unit), as in rgbaz.camera.sight_lines_ndc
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
    """Place one card (see :func:`card_frames`); ``cam`` is a :class:`rgbaz.camera.Camera` or a :class:`View`.

    >>> from rgbaz.model import Window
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
    from ..threads import configured_threads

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
    drgba = np.zeros((n, 4), np.float32)
    dz = np.zeros(n, np.float32)
    frag, perm, starts, poly = _scratch(box, boxes)
    kc.render_rows(P, table, tex, bounds, box.x0, box.y0, box.width, box.height, *q.args(),
                   K.MODE_DEEP, frag, perm, starts, poly, none_f, none_z, none_i, offsets, drgba, dz, 0, frag.shape[0])
    return DeepLayer(offsets, drgba, dz, dz.copy(), box, ref.display_window, has_zback=False,
                     attributes=dict(ref.attributes), tidy=True,
                     channel_types={c: "float" for c in "RGBAZ"})


# --------------------------------------------------------------------------- cards at a time

def place_all(specs: list, view: View, time: float, textures: TextureCache) -> list:
    """The cards of ``specs`` at ``time``: their sprites, (interpolated) positions and frames."""
    if not specs:
        return []
    texs = [textures.get(s.texture_at(time), s.colorspace) for s in specs]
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
                 log: Callable | None = None, warn: Callable | None = None):
    """Render card specifications at ``time`` against the reference camera (see :func:`render`).

    A card wholly behind the camera leaves the layer empty (with a warning).
    """
    textures = textures or TextureCache(warn)
    view = View(ref.camera)
    placed = place_all(specs, view, time, textures)
    if warn:
        for pc in placed:
            if behind_camera(view, pc.frame):
                cz = float(view.to_camera(pc.frame.centre)[2])
                warn(f"{pc.label}: the card is behind the camera (camera z {cz:.4g}): it covers nothing")
    return render(placed, ref, deep=deep, quality=quality, log=log)


# --------------------------------------------------------------------------- card lists

_LIST_KEYS = {"image", "loop", "loop_offset", "at", "path", "size", "anchor", "facing", "normal", "up",
              "roll", "color", "colour", "opacity", "colorspace", "name"}


def _vector(value, n, what, where) -> tuple:
    if isinstance(value, str):
        return tuple(parse_floats(value, n, what))
    if isinstance(value, (int, float)) and not isinstance(value, bool) and n == 1:
        return (float(value),)
    try:
        vals = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"{what} wants {n} numbers", where) from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputError(f"{what} wants {n} finite numbers, got {list(value)}", where)
    return vals


def parse_size(value, where: str = "--size") -> tuple:
    """``W`` or ``W,H`` (a number, a string or a list) -> (W, H or None)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (float(value), None)
    if isinstance(value, str):
        vals = parse_floats(value, (1, 2), where)
    else:
        try:
            vals = [float(v) for v in value]
        except (TypeError, ValueError):
            raise UsageError(f"{where} wants W or W,H") from None
        if len(vals) not in (1, 2):
            raise UsageError(f"{where} wants W or W,H")
    return (float(vals[0]), float(vals[1]) if len(vals) == 2 else None)


def spec_from_entry(entry: dict, base_dir: str, label: str, defaults: dict | None = None) -> CardSpec:
    """One card of a card list (see :func:`read_card_list`); relative file names are relative to the list."""
    where = label
    if not isinstance(entry, dict):
        raise InputError("a card must be a JSON object", where)
    merged = dict(defaults or {})
    merged.update(entry)
    unknown = sorted(set(merged) - _LIST_KEYS)
    if unknown:
        raise InputError(f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} "
                         f"(known: {', '.join(sorted(_LIST_KEYS))})", where)

    def rel(p):
        return p if os.path.isabs(p) else os.path.join(base_dir, p)

    spec = CardSpec(label=merged.get("name", label))
    try:
        if "image" in merged:
            spec.image = rel(str(merged["image"]))
        if "loop" in merged:
            spec.loop = rel(str(merged["loop"]))
        spec.loop_offset = int(merged.get("loop_offset", 0))
        if "at" in merged:
            spec.at = _vector(merged["at"], 3, "at", where)
        if "path" in merged:
            p = merged["path"]
            spec.path = Keyframes.read(rel(p)) if isinstance(p, str) else Keyframes.from_json(p, where)
        if "size" in merged:
            spec.size = parse_size(merged["size"], f"{where}: size")
        spec.anchor = str(merged.get("anchor", spec.anchor))
        spec.facing = str(merged.get("facing", spec.facing))
        if "normal" in merged:
            spec.normal = _vector(merged["normal"], 3, "normal", where)
        if "up" in merged:
            spec.up = _vector(merged["up"], 3, "up", where)
        spec.roll = float(merged.get("roll", 0.0))
        col = merged.get("color", merged.get("colour"))
        if col is not None:
            spec.color = _vector(col, 3, "color", where)
        spec.opacity = float(merged.get("opacity", 1.0))
        spec.colorspace = str(merged.get("colorspace", "auto"))
    except (TypeError, ValueError) as e:
        raise InputError(f"bad value: {e}", where) from None
    except UsageError as e:
        raise InputError(e.message, where) from None
    try:
        spec.validate()
    except UsageError as e:
        raise InputError(e.message.removeprefix(f"{spec.label}: "), where) from None
    return spec


def read_card_list(path: str) -> list:
    """A card list: ``[card, ...]`` or ``{"defaults": {...}, "cards": [card, ...]}``, each card a JSON
    object with the keys of ``rgbaz card``'s options (``image`` or ``loop``, ``at`` or ``path``,
    ``size``, ``anchor``, ``facing``, ``normal``, ``up``, ``roll``, ``color``, ``opacity``,
    ``loop_offset``, ``colorspace``, ``name``)."""
    try:
        with open(path) as fh:
            data = json.load(fh)
    except OSError as e:
        raise InputError(f"cannot read the card list: {e.strerror or e}", path) from None
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON: {e}", path) from None
    defaults = {}
    if isinstance(data, dict):
        defaults = data.get("defaults", {})
        if not isinstance(defaults, dict):
            raise InputError("'defaults' must be an object", path)
        extra = sorted(set(data) - {"defaults", "cards"})
        if extra:
            raise InputError(f"unknown top-level key {', '.join(extra)} (want 'cards' and 'defaults')", path)
        data = data.get("cards")
    if not isinstance(data, list):
        raise InputError("a card list is a JSON list of cards, or an object with a 'cards' list", path)
    base = os.path.dirname(os.path.abspath(path))
    return [spec_from_entry(e, base, f"{path}: card {k}", defaults) for k, e in enumerate(data)]


# --------------------------------------------------------------------------- shots

@dataclass
class Job:
    """One output file: the time the cards are evaluated at, the frame whose reference camera is used,
    and the number in its name (the frame, or the sub-frame 1..N)."""

    time: float
    frame: int
    output: str
    number: int | None = None
    inputs: tuple = ()


def plan_jobs(output: str, *, frames: str | None = None, time: float | None = None,
              subframes: int | None = None, animated: bool = False) -> list:
    """The files a card command writes (kept in one function for rgbaz.sequence's successor).

    * ``frames``: one file per frame through the output pattern (``card.####.exr``);
    * ``time``: one file at that (fractional) time;
    * ``subframes N`` with one frame or time ``T``: N files numbered 1..N through the
      pattern, at the centres of N equal slices of ``[T - 0.5, T + 0.5)`` (what
      ``rgbaz blur OUT.####.exr --frames 1-N`` takes with its default shutter).

    An animated card (a loop or a path) needs a time; a still one is rendered at time 0.
    """
    from ..sequence import expand_pattern, is_pattern, parse_frames

    if frames is not None and time is not None:
        raise UsageError("give --frames or --time, not both")
    if subframes is not None:
        if subframes < 1:
            raise UsageError("--subframes must be at least 1")
        if frames is not None:
            nums = parse_frames(frames)
            if len(nums) != 1:
                raise UsageError("--subframes renders the sub-frames of one frame: give one frame or --time")
            time = float(nums[0])
        if time is None:
            raise UsageError("--subframes needs the frame time: give --time T or --frames F")
        if not is_pattern(output):
            raise UsageError(f"--subframes writes {subframes} files: -o must be a pattern (e.g. sub.####.exr)")
        times = [time - 0.5 + (k + 0.5) / subframes for k in range(subframes)]
        names = expand_pattern(output, range(1, subframes + 1))
        return [Job(t, frame_of(time), n, k) for k, (t, n) in enumerate(zip(times, names, strict=True), 1)]
    if frames is not None:
        nums = parse_frames(frames)
        if not is_pattern(output):
            if len(nums) != 1:
                raise UsageError("--frames with several frames needs an output pattern (e.g. card.####.exr)")
            return [Job(float(nums[0]), nums[0], output, nums[0])]
        return [Job(float(f), f, n, f) for f, n in zip(nums, expand_pattern(output, nums), strict=True)]
    if time is not None:
        if not math.isfinite(time):
            raise UsageError("--time must be a finite number")
        return [Job(float(time), frame_of(time), output)]
    if animated:
        raise UsageError("an animated card (--loop or --path) needs --frames or --time")
    return [Job(0.0, 0, output)]


def reference_name(like: str, frame: int) -> str:
    """The file of reference ``like`` at ``frame``: a pattern (``render.####.exr``) names one file per frame."""
    from ..sequence import expand_pattern, is_pattern

    return expand_pattern(like, [frame])[0] if is_pattern(like) and not os.path.exists(like) else like


def reference_for(like: str, frame: int, cache: dict, **camera_flags) -> Reference:
    """The reference of ``like`` at ``frame`` (:func:`reference_name`), read once into ``cache``."""
    name = reference_name(like, frame)
    if name not in cache:
        cache[name] = read_reference(name, **camera_flags)
    return cache[name]


def write_result(layer, path: str, *, deep: bool, compression: str = "zip", colour_type: str | None = None,
                 no_clobber: bool = False, display: str | None = None, view: str | None = None,
                 command_line: str | None = None) -> None:
    """Write a card layer: flat EXR (or another format by the extension, :mod:`rgbaz.io.image`)
    or, with ``deep``, a deep EXR, with the reference's header attributes (:mod:`rgbaz.io.metadata`).

    Colour is written as half unless ``colour_type`` says ``float``; Z is
    float.  A deep file takes ``zips`` where the flat default ``zip`` was
    asked for (OpenEXR allows only none, rle and zips for deep parts).
    """
    from ..io.exr import write_layer

    kind = colour_type or "half"
    if deep:
        from ..io.deep import write_deep

        write_deep(layer, path, "zips" if compression == "zip" else compression, colour_type=kind,
                   no_clobber=no_clobber, command_line=command_line)
    else:
        write_layer(layer, path, compression=compression, colour_type=kind, no_clobber=no_clobber,
                    display=display, view=view, command_line=command_line)


def card_jobs(specs: list, like: str, output: str, *, frames: str | None = None,
              time: float | None = None, subframes: int | None = None, deep: bool = False,
              quality: Quality | None = None, camera_fov: float | None = None, camera_matrix=None,
              write_options: dict | None = None, warn: Callable | None = None) -> tuple[list, Callable]:
    """What ``rgbaz card`` and ``rgbaz cards`` run: the output files of :func:`plan_jobs` (each with the
    reference it is rendered against as its input) and ``make(job, msgs)``, which renders the cards at
    the job's time against ``like`` (a frame pattern gives each frame its own camera) and writes the file,
    saying what it does through ``msgs`` (``warn``, ``log``: :class:`rgbaz.shot.task.Messages`).
    Textures and references are read once for all jobs; what reading a texture says goes to the job that
    read it (``warn`` before any job)."""
    jobs = plan_jobs(output, frames=frames, time=time, subframes=subframes,
                     animated=any(s.animated for s in specs))
    for job in jobs:
        job.inputs = (reference_name(like, job.frame),)
    refs: dict = {}
    current = []  # the running job's messages: a texture read for a frame warns with that frame

    def texture_warning(msg: str) -> None:
        (current[-1].warn if current else warn or (lambda m: None))(msg)

    textures = TextureCache(texture_warning)
    opts = dict(write_options or {})

    def make(job: Job, msgs) -> None:
        current[:] = [msgs]
        ref = reference_for(like, job.frame, refs, fov=camera_fov, matrix=camera_matrix)
        layer = render_cards(specs, ref, job.time, deep=deep, textures=textures, quality=quality,
                             log=msgs.log, warn=msgs.warn)
        n = layer.total_samples if deep else int(np.count_nonzero(np.isfinite(layer.z))) if layer.z.size else 0
        msgs.log(f"{job.output}: time {job.time:g}, {len(specs)} card{'s' if len(specs) != 1 else ''}, "
                 f"window {layer.data_window.as_list()}, {n} {'samples' if deep else 'pixels'}")
        write_result(layer, job.output, deep=deep, **opts)

    return jobs, make
