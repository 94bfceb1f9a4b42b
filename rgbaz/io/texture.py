"""Card textures: an image file made into a linear, premultiplied, mip-mapped texture.

:func:`read_texture` reads EXR, PNG, TIFF or anything OpenImageIO reads.
Colour is made linear and premultiplied once on read: a texture stored as
8- or 16-bit integers is taken as sRGB-encoded unless its header names a
linear colour space, a float texture as linear unless its header says sRGB
(``colorspace`` overrides), a log DPX (OpenImageIO's ``KodakLog``) as
Cineon printing density; the curve is applied to unpremultiplied
colour, and unassociated alpha (PNG, TIFF with unassociated alpha) is
premultiplied after it.  A texture without alpha is opaque.  The mip levels
are exact area averages (any size); :func:`bound_levels` gives the kernel
(:mod:`rgbaz.kernels.card`) bounds on how much the texture varies around
each texel.  The card operation itself is :mod:`rgbaz.ops.cards`.
"""
from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError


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

# Cineon (Kodak) printing-density log, as DPX scans store it: 10-bit code 95 is black, 685 is
# white, 0.002 density per code at a film gamma of 0.6 (the conversion OpenColorIO's and Nuke's
# "Cineon" spaces make)
_CINEON_BLACK = 10.0 ** ((95.0 - 685.0) * 0.002 / 0.6)


def cineon_to_linear(v: np.ndarray) -> np.ndarray:
    """Cineon log code values (normalised to [0, 1]: code / 1023) to linear, black 0 and white 1.

    >>> [round(float(x), 4) for x in cineon_to_linear(np.array([95, 685]) / 1023)]
    [0.0, 1.0]
    """
    v = np.asarray(v, np.float64)
    lin = (10.0 ** ((v * 1023.0 - 685.0) * 0.002 / 0.6) - _CINEON_BLACK) / (1.0 - _CINEON_BLACK)
    return lin.astype(np.float32)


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


def _is_cineon_name(cs: str) -> bool:
    """OpenImageIO names a DPX or Cineon file whose transfer is logarithmic ``KodakLog``."""
    c = cs.lower()
    return c in ("kodaklog", "log") or c.startswith("cineon")


def texture_from_array(pixels: np.ndarray, *, unassociated: bool, encoded: bool, source: str = "") -> Texture:
    """A :class:`Texture` from ``(h, w, 4)`` values: linearised when ``encoded`` (sRGB), premultiplied
    when ``unassociated``; colour stored premultiplied by an associated alpha is decoded unpremultiplied."""
    px = np.array(pixels, np.float32)
    if px.ndim != 3 or px.shape[2] != 4 or px.shape[0] < 1 or px.shape[1] < 1:
        raise InputError("a texture must be a non-empty (h, w, 4) image", source)
    levels = mip_levels(linear_premultiplied(px, unassociated=unassociated, encoded=encoded))
    return Texture(levels, bound_levels(levels), source)


def linear_premultiplied(px: np.ndarray, *, unassociated: bool, encoded: bool,
                         decode: Callable = srgb_to_linear) -> np.ndarray:
    """``px`` (float32 ``(h, w, 4)``, edited in place) made linear (by ``decode``, the sRGB curve unless
    said, when ``encoded``) and premultiplied (when ``unassociated``): what a texture and a plate hold."""
    a = px[..., 3:4]
    if encoded:
        if unassociated:
            px[..., :3] = decode(px[..., :3])
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                straight = np.where(a > 0, px[..., :3] / a, px[..., :3])
            px[..., :3] = np.where(a > 0, decode(straight) * a, decode(px[..., :3]))
    if unassociated:
        px[..., :3] *= a
    return px


def read_texture(path: str, colorspace: str = "auto", warn: Callable | None = None) -> Texture:
    """Read an image with OpenImageIO into a linear premultiplied :class:`Texture` (see the module notes).

    The texture covers the image's display window; for an EXR whose data
    window is smaller, the rest is transparent.  Channels: R G B A (or Y, or
    Y A; an alpha-only image is white with that alpha); no alpha: opaque.
    """
    img = read_image(path, colorspace, what="texture")
    if not img.has_alpha and warn:
        warn(f"{path}: the texture has no alpha channel: the card is opaque")
    rgba, spec = img.rgba, img.spec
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
    if rgba.shape[0] < 1 or rgba.shape[1] < 1:
        raise InputError("a texture must be a non-empty (h, w, 4) image", path)
    levels = mip_levels(rgba)
    tex = Texture(levels, bound_levels(levels), path)
    tex.has_alpha = img.has_alpha
    return tex


@dataclass
class LinearImage:
    """An image as :func:`read_image` gives it: ``rgba`` float32 ``(h, w, 4)``, linear and premultiplied,
    over the data window of ``spec`` (the OpenImageIO ImageSpec); ``has_alpha``: the file had alpha."""

    rgba: np.ndarray
    spec: object
    has_alpha: bool


def read_image(path: str, colorspace: str = "auto", *, what: str = "image") -> LinearImage:
    """Read any image OpenImageIO reads as linear premultiplied RGBA (the module notes say how);
    ``what`` names it in messages (``texture``, ``plate``)."""
    import OpenImageIO as oiio

    from ..core.threads import configure_threads

    configure_threads()
    if not os.path.exists(path):
        raise InputError(f"no such {what} file", path)
    if os.path.isdir(path):
        raise InputError("is a folder, not an image", path)
    with open(path, "rb") as fh:
        is_exr = fh.read(4) == b"\x76\x2f\x31\x01"
    if is_exr:
        from .validate import check_file
        check_file(path, path)
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # we premultiply ourselves, after linearising
    from .paths import binding_path
    from .quiet import library_output

    # libpng, libtiff and OpenEXR print their complaints on stderr: the error below says it in one line
    with library_output():
        inp = oiio.ImageInput.open(binding_path(path), config)
    if inp is None:
        msg = (oiio.geterror() or "cannot be read as an image").strip().splitlines()
        raise InputError(f"cannot read {what}: {msg[0] if msg else 'unknown format'}", path)
    try:
        spec = inp.spec()
        if spec.deep:
            raise InputError(f"is a deep image; a {what} must be flat", path)
        check_texture_size(spec, path)
        with library_output():
            data = inp.read_image(0, 0, 0, spec.nchannels, "float")
        if data is None:
            raise InputError(f"cannot read {what}: {inp.geterror() or 'read failed'}", path)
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
    unassociated = has_alpha and bool(spec.get_int_attribute("oiio:UnassociatedAlpha", 0))
    curve = encoding(spec, colorspace)
    return LinearImage(linear_premultiplied(rgba, unassociated=unassociated, encoded=curve != "linear",
                                            decode=cineon_to_linear if curve == "cineon" else srgb_to_linear),
                       spec, has_alpha)


def encoding(spec, colorspace: str = "auto") -> str:
    """How an image with OpenImageIO ImageSpec ``spec`` is encoded: ``'linear'``, ``'srgb'`` or
    ``'cineon'`` (module notes; ``colorspace`` ``linear``/``srgb`` overrides ``auto``)."""
    if colorspace != "auto":
        return "srgb" if colorspace == "srgb" else "linear"
    fmt = str(spec.format)
    integer = fmt.startswith("uint") or fmt.startswith("int")
    cs = spec.get_string_attribute("oiio:ColorSpace", "")
    if _is_cineon_name(cs):
        return "cineon"  # a log DPX scan: decoded as Cineon, not as sRGB
    encoded = (integer and not _is_linear_name(cs)) or (not integer and bool(cs) and _is_srgb_name(cs))
    return "srgb" if encoded else "linear"


def mip_texels(width: int, height: int) -> int:
    """Texels of a ``width x height`` texture and all its mip levels (:func:`mip_levels`)."""
    n = width * height
    while width > 1 or height > 1:
        width, height = max(1, (width + 1) // 2), max(1, (height + 1) // 2)
        n += width * height
    return n


def check_texture_size(spec, path: str) -> None:
    """Refuse a texture whose header declares more pixels than ``--max-pixels`` (InputError), before it
    is decoded: its data window as read, its display window (the texture), and the mip chain built
    from it (about 4/3 of its texels).  A PNG of a few MB can declare 30000 x 30000 pixels."""
    from ..core.limits import check_window, max_pixels
    from ..core.model import Window

    # a decoded texel is float32 RGBA read, then a level and its bounds: about 40 bytes
    per = 40
    check_window(Window(spec.x, spec.y, spec.x + spec.width - 1, spec.y + spec.height - 1), path,
                 what="texture data window", bytes_per_pixel=per)
    fw, fh = max(1, spec.full_width), max(1, spec.full_height)
    check_window(Window(0, 0, fw - 1, fh - 1), path, what="texture display window", bytes_per_pixel=per)
    limit = max_pixels()
    total = mip_texels(fw, fh)
    if limit and total > limit:
        raise InputError(f"texture of {fw} x {fh} pixels has {total} texels with its mip levels, above the "
                         f"limit of {limit} pixels (raise it with --max-pixels N or RGBAZ_MAX_PIXELS)", path)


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

    def put(self, path: str, colorspace: str, texture: Texture) -> None:
        """Hold ``texture`` as the one of ``path`` (read elsewhere, e.g. by a shot's static cache)."""
        self._items[(os.path.abspath(path), colorspace)] = texture
