"""The in-memory data model: flat :class:`Layer` and deep :class:`DeepLayer`.

Conventions (docs/design.md has them in full):

* colour is premultiplied by alpha;
* ``Z`` is camera-space depth, float32, positive in front of the camera;
  an *empty* pixel (alpha 0 and rgb 0) has its Z ignored (stored as +inf
  after reading, whatever the file held);
* windows are inclusive pixel boxes, as in the EXR header:
  ``Window(x0, y0, x1, y1)`` covers ``x0..x1`` and ``y0..y1``;
* pixel arrays cover exactly the *data window*: row 0 of ``rgba`` is
  ``data_window.y0``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


#: the columns of ``Layer.rgba`` and ``DeepLayer.rgba``, in order
COLOUR = ("R", "G", "B", "A")
#: per-channel alpha (``Layer.alpha_rgb`` columns)
ALPHA_RGB = ("AR", "AG", "AB")
DEPTH = ("Z", "ZBack")

_NO_SIGN = {2: np.uint64(0x7FFF7FFF7FFF7FFF), 4: np.uint64(0x7FFFFFFF7FFFFFFF)}


def empty_pixels(rgba: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: the pixels whose four colour values are all zero (either sign), i.e. empty.

    The same as ``np.all(rgba == 0, axis=-1)``, but on the bits: a half
    pixel is one 64-bit word, so this is one masked compare per pixel
    instead of four float conversions (10x faster on half).

    >>> empty_pixels(np.array([[[0, -0.0, 0, 0], [0, 0, 0, 1e-8]]], np.float32)).tolist()
    [[True, False]]
    """
    a = np.ascontiguousarray(rgba)
    size = a.dtype.itemsize
    if a.ndim != 3 or a.shape[-1] != 4 or size not in _NO_SIGN or a.dtype.kind != "f":
        return np.all(rgba == 0, axis=-1)
    words = a.view(np.uint64)  # half: one word per pixel; float32: two
    if size == 4:
        words = words[..., 0] | words[..., 1]
    else:
        words = words[..., 0]
    return (words & _NO_SIGN[size]) == 0


@dataclass(frozen=True)
class Window:
    """An inclusive integer pixel box ``[x0, x1] x [y0, y1]`` (EXR Box2i).

    An empty window has ``x1 < x0`` or ``y1 < y0``.

    >>> Window(0, 0, 3, 1).width, Window(0, 0, 3, 1).height
    (4, 2)
    >>> Window(0, 0, 3, 3).union(Window(2, 2, 5, 5))
    Window(x0=0, y0=0, x1=5, y1=5)
    """

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        return max(0, self.x1 - self.x0 + 1)

    @property
    def height(self) -> int:
        return max(0, self.y1 - self.y0 + 1)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def is_empty(self) -> bool:
        return self.width == 0 or self.height == 0

    def union(self, other: Window) -> Window:
        if self.is_empty:
            return other
        if other.is_empty:
            return self
        return Window(min(self.x0, other.x0), min(self.y0, other.y0),
                      max(self.x1, other.x1), max(self.y1, other.y1))

    def intersect(self, other: Window) -> Window:
        return Window(max(self.x0, other.x0), max(self.y0, other.y0),
                      min(self.x1, other.x1), min(self.y1, other.y1))

    def offset(self, dx: int, dy: int) -> Window:
        return Window(self.x0 + dx, self.y0 + dy, self.x1 + dx, self.y1 + dy)

    def slices_in(self, outer: Window) -> tuple[slice, slice]:
        """Row and column slices of this window inside an array covering ``outer``."""
        return (slice(self.y0 - outer.y0, self.y1 - outer.y0 + 1),
                slice(self.x0 - outer.x0, self.x1 - outer.x0 + 1))

    def as_list(self) -> list[int]:
        return [self.x0, self.y0, self.x1, self.y1]


def _as_window(value, what: str) -> Window:
    """A :class:`Window` or four integers ``(x0, y0, x1, y1)`` as a Window (UsageError otherwise)."""
    from .errors import UsageError

    if isinstance(value, Window):
        return value
    try:
        x0, y0, x1, y1 = (int(v) for v in value)
    except (TypeError, ValueError):
        raise UsageError(f"{what} must be a Window or (x0, y0, x1, y1), got {value!r}") from None
    return Window(x0, y0, x1, y1)


def union_window(windows) -> Window:
    out = Window(0, 0, -1, -1)
    for w in windows:
        out = out.union(w)
    return out


def pad_array(a: np.ndarray | None, src: Window, dst: Window, fill) -> np.ndarray | None:
    """``a`` (covering ``src``) on the grid of ``dst``: ``fill`` outside ``src``, cropped outside ``dst``.

    Returns ``a`` itself when the windows are equal (no copy), None for None.
    Trailing axes (colour channels) are kept.

    >>> pad_array(np.array([[1, 2]]), Window(1, 0, 2, 0), Window(0, 0, 2, 0), 0).tolist()
    [[0, 1, 2]]
    """
    if a is None:
        return None
    if src == dst:
        return a
    out = np.full(dst.shape + a.shape[2:], fill, dtype=a.dtype)
    inter = src.intersect(dst)
    if not inter.is_empty:
        out[inter.slices_in(dst)] = a[inter.slices_in(src)]
    return out


@dataclass
class Layer:
    """A flat layer: premultiplied RGBA, depth and windows.

    ``rgba`` is ``(H, W, 4)`` in the file's colour precision (float16 or
    float32; uint channels are converted to float32), ``z`` is ``(H, W)``
    float32 or ``None`` when the file has no Z.  ``zback`` and
    ``alpha_rgb`` (per-channel alpha ``AR, AG, AB``, ``(H, W, 3)``) are
    optional.  ``extra`` holds other channels that were asked for by name
    (motion vectors, masks), or every other channel when the reader carries them
    (:class:`rgbaz.core.channels.ChannelRules`), as float32 ``(H, W)`` arrays (uint32 for uint
    channels); ``kinds`` says which of them are colour-like and which data.

    ``channel_types`` maps the *canonical* channel names (``R G B A Z``...)
    to the type they had in the file: ``"half"``, ``"float"`` or ``"uint"``.
    """

    rgba: np.ndarray
    z: np.ndarray | None
    data_window: Window
    display_window: Window
    zback: np.ndarray | None = None
    alpha_rgb: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    channel_types: dict = field(default_factory=dict)
    attributes: dict = field(default_factory=dict)
    name: str = ""
    #: extra channel name -> ``"colour"`` or ``"data"`` (:mod:`rgbaz.core.channels`); an extra missing
    #: here is classified by its name when an operator carries it
    kinds: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return self.data_window.shape

    @classmethod
    def from_arrays(cls, rgba, z=None, window: Window | tuple | None = None,
                    display_window: Window | tuple | None = None, channel_types: dict | None = None,
                    name: str = "") -> Layer:
        """A layer from numpy arrays: ``rgba`` ``(H, W, 4)`` premultiplied (``(H, W, 3)``: opaque, A = 1),
        ``z`` ``(H, W)`` or None.

        ``window`` is the data window (a :class:`Window` or ``(x0, y0, x1, y1)``;
        default ``(0, 0, W - 1, H - 1)``), ``display_window`` defaults to it.
        Colour stays float16 when given as float16, other dtypes become
        float32; Z is float32.  ``channel_types`` (``{"R": "half", ...}``, what
        a written file uses unless ``colour_type`` says otherwise) defaults to
        the arrays' own.  Shapes and dtypes that do not fit are a
        :class:`~rgbaz.core.errors.UsageError` saying which.

        >>> layer = Layer.from_arrays(np.ones((2, 3, 4), np.float16), z=np.full((2, 3), 5.0))
        >>> layer.data_window, layer.rgba.dtype, layer.z.dtype, layer.channel_types["R"]
        (Window(x0=0, y0=0, x1=2, y1=1), dtype('float16'), dtype('float32'), 'half')
        >>> Layer.from_arrays(np.zeros((2, 2)))
        Traceback (most recent call last):
        ...
        rgbaz.core.errors.UsageError: rgba must be an (H, W, 4) or (H, W, 3) array, got shape (2, 2)
        """
        from .errors import UsageError

        rgba = np.asarray(rgba)
        if rgba.ndim != 3 or rgba.shape[2] not in (3, 4):
            raise UsageError(f"rgba must be an (H, W, 4) or (H, W, 3) array, got shape {rgba.shape}")
        if rgba.dtype.kind not in "fiub":
            raise UsageError(f"rgba must hold numbers, got dtype {rgba.dtype}")
        dtype = np.float16 if rgba.dtype == np.float16 else np.float32
        if rgba.shape[2] == 3:
            rgba = np.concatenate([rgba.astype(dtype), np.ones(rgba.shape[:2] + (1,), dtype)], axis=2)
        rgba = np.ascontiguousarray(rgba, dtype)
        h, w = rgba.shape[:2]
        if z is not None:
            z = np.asarray(z)
            if z.shape != (h, w):
                raise UsageError(f"z must be an (H, W) array matching rgba's {(h, w)}, got shape {z.shape}")
            if z.dtype.kind not in "fiu":
                raise UsageError(f"z must hold numbers, got dtype {z.dtype}")
            z = np.ascontiguousarray(z, np.float32)
        data = _as_window(window, "window") if window is not None else Window(0, 0, w - 1, h - 1)
        if data.shape != (h, w):
            raise UsageError(f"window {data.as_list()} is {data.width}x{data.height}; the arrays are {w}x{h}")
        disp = _as_window(display_window, "display_window") if display_window is not None else data
        if disp.is_empty:
            raise UsageError(f"display_window {disp.as_list()} is empty")
        kind = "half" if dtype == np.float16 else "float"
        types = {c: kind for c in COLOUR}
        if z is not None:
            types["Z"] = "float"
        for c, t in (channel_types or {}).items():
            if t not in ("half", "float", "uint"):
                raise UsageError(f"channel_types[{c!r}] must be half, float or uint, got {t!r}")
            types[c] = t
        return cls(rgba=rgba, z=z, data_window=data, display_window=disp, channel_types=types, name=name)

    def with_window(self, data_window: Window) -> Layer:
        return replace(self, data_window=data_window)


@dataclass
class DeepLayer:
    """A deep layer in a flat layout numba can use.

    ``offsets`` has ``H * W + 1`` int64 entries; the samples of pixel
    ``(row, col)`` are ``offsets[i] : offsets[i + 1]`` with ``i = row * W + col``
    (rows of the data window, top to bottom).  Sample arrays are contiguous:
    ``rgba`` ``(N, 4)`` float32 premultiplied, ``z`` and ``zback`` ``(N,)``
    float32 (``zback == z`` for point samples; ``has_zback`` says whether the
    file had a ZBack channel).  ``extra`` maps other channel names to ``(N,)``
    float32 arrays.  ``tidy`` is True when samples are known to be sorted
    and non-overlapping (OpenEXR ``deepImageState`` tidy).
    """

    offsets: np.ndarray
    rgba: np.ndarray
    z: np.ndarray
    zback: np.ndarray
    data_window: Window
    display_window: Window
    has_zback: bool = False
    extra: dict = field(default_factory=dict)
    channel_types: dict = field(default_factory=dict)
    attributes: dict = field(default_factory=dict)
    name: str = ""
    tidy: bool = False
    kinds: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return self.data_window.shape

    @property
    def counts(self) -> np.ndarray:
        """Samples per pixel, ``(H, W)`` uint32."""
        h, w = self.shape
        return np.diff(self.offsets).astype(np.uint32).reshape(h, w)

    @property
    def total_samples(self) -> int:
        return int(self.offsets[-1])
