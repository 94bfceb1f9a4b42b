"""Outputs in the other formats OpenImageIO writes, chosen by the output's extension.

``-o x.exr`` (or no extension, or ``-``) is rgbaz's own EXR writer; any
other extension is written by OpenImageIO in that format, and one that no
writer takes is a :class:`~rgbaz.core.errors.UsageError` (exit 2) before any
work is done (:func:`check_output`).

What is written (docs/metadata.md has the table):

* the display window, RGBA (RGB over black where the format has no alpha;
  Z alone for ``.zfile``); no other channels;
* the pixel type by the format's abilities (:data:`PIXEL_TYPES`): a half
  layer stays half where the format has half (TIFF, JPEG XL), else float
  where it has float, else uint16 (PNG, SGI, IFF, PPM), else uint8;
* float, half and 16-bit outputs hold the linear, premultiplied values
  (integers clamped to 0..1); only an 8-bit output is display-referred,
  with the sRGB curve (IEC 61966-2-1) on unpremultiplied colour;
* ``display``/``view``: an OCIO display transform instead (OpenImageIO's
  ``ociodisplay``, with ``$OCIO`` or OpenImageIO's built-in config), from
  the layer's linear space: the one its ``chromaticities`` name (Rec.709
  when it has none), else the config's ``scene_linear``.

OpenImageIO is imported only here, so an EXR-only run never loads it for
writing.
"""
from __future__ import annotations

import os

import numpy as np

from ..core.errors import UsageError, WorkError
from ..core.model import Layer
from ..core.threads import configure_threads
from .atomic import AtomicTarget

#: names rgbaz writes as EXR itself (OpenImageIO's openexr extensions; no extension; stdout)
EXR_EXTENSIONS = ("", ".exr", ".sxr", ".mxr")

#: OpenImageIO format -> pixel type written for (half, float) layers: the most precise type the
#: writer keeps (checked against OpenImageIO 3.2: e.g. its TIFF writer keeps half with tiff:half,
#: RLA turns half into uint16, FITS and DPX have float but no half, PNG stops at uint16)
PIXEL_TYPES = {
    "tiff": ("half", "float"), "jpegxl": ("half", "float"),
    "dpx": ("float", "float"), "fits": ("float", "float"), "rla": ("float", "float"),
    "hdr": ("float", "float"), "zfile": ("float", "float"),
    "png": ("uint16", "uint16"), "sgi": ("uint16", "uint16"), "iff": ("uint16", "uint16"),
    "jpeg2000": ("uint16", "uint16"), "pnm": ("uint16", "uint16"),
    "jpeg": ("uint8", "uint8"), "bmp": ("uint8", "uint8"), "gif": ("uint8", "uint8"),
    "ico": ("uint8", "uint8"), "targa": ("uint8", "uint8"), "webp": ("uint8", "uint8"),
}
#: OpenImageIO writers that make no file
_NOT_FILES = ("null", "term")
#: extensions whose format is decided by the extension inside one OpenImageIO writer
_BY_EXTENSION = {".pfm": ("float", "float")}

#: chromaticities (red, green, blue, white xy) -> OCIO colour interop id of that linear space
_PRIMARIES = {
    "lin_rec709_scene": (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290),
    "lin_ap1_scene": (0.713, 0.293, 0.165, 0.830, 0.128, 0.044, 0.32168, 0.33767),
    "lin_ap0_scene": (0.7347, 0.2653, 0.0, 1.0, 0.0001, -0.077, 0.32168, 0.33767),
    "lin_p3d65_scene": (0.680, 0.320, 0.265, 0.690, 0.150, 0.060, 0.3127, 0.3290),
    "lin_rec2020_scene": (0.708, 0.292, 0.170, 0.797, 0.131, 0.046, 0.3127, 0.3290),
}


def is_exr_path(path: str) -> bool:
    """True when ``path`` is written as EXR by rgbaz itself (``.exr``, no extension, ``-``).

    >>> is_exr_path("out.exr"), is_exr_path("-"), is_exr_path("out"), is_exr_path("out.TIF")
    (True, True, True, False)
    """
    return path == "-" or os.path.splitext(path)[1].lower() in EXR_EXTENSIONS


def require_exr(path: str, what: str) -> None:
    """Refuse a ``path`` whose extension names another image format (what only EXR holds)."""
    if not is_exr_path(path):
        raise UsageError(f"{what} can only be written as EXR (give the output a .exr name)", path)


def is_preview_path(path: str) -> bool:
    """True when ``path`` is written by OpenImageIO, not as EXR (the opposite of :func:`is_exr_path`)."""
    return not is_exr_path(path)


def _oiio():
    import OpenImageIO as oiio

    return oiio


def output_format(path: str) -> str:
    """The OpenImageIO format that writes ``path`` (``openexr`` for EXR names); a
    :class:`UsageError` naming the writable extensions when none does."""
    if is_exr_path(path):
        return "openexr"
    oiio = _oiio()
    out = oiio.ImageOutput.create(path)
    if out is None:
        oiio.geterror()  # OpenImageIO keeps the message until it is asked for
        ext = os.path.splitext(path)[1]
        raise UsageError(f"no image format writes '{ext}' files (rgbaz writes .exr, and through "
                         f"OpenImageIO: {', '.join(writable_extensions())})", path)
    if out.format_name() in _NOT_FILES:
        raise UsageError(f"'{out.format_name()}' is not an image file format", path)
    return out.format_name()


def writable_extensions() -> list[str]:
    """One extension per format OpenImageIO writes, other than EXR: ``['.tif', '.jpg', ...]``."""
    oiio = _oiio()
    out = []
    for entry in oiio.get_string_attribute("extension_list").split(";"):
        fmt, _, exts = entry.partition(":")
        first = exts.split(",")[0]
        if first and fmt not in _NOT_FILES + ("openexr",) and oiio.ImageOutput.create(f"x.{first}") is not None:
            out.append(f".{first}")
    oiio.geterror()
    return out


def check_display(display: str | None, view: str | None) -> tuple[str, str]:
    """``(display, view)`` resolved in the OCIO config (``$OCIO``, else OpenImageIO's built-in
    one): a missing display is the default display, a missing view that display's default view.
    Unknown names are a :class:`UsageError` listing the config's."""
    config = _oiio().ColorConfig()
    displays = list(config.getDisplayNames())
    display = display or config.getDefaultDisplayName()
    if display not in displays:
        raise UsageError(f"--display '{display}' is not a display of the OCIO config "
                         f"({config.configname()}; displays: {', '.join(displays)})")
    views = list(config.getViewNames(display))
    view = view or config.getDefaultViewName(display)
    if view not in views:
        raise UsageError(f"--display-view '{view}' is not a view of display '{display}' (views: {', '.join(views)})")
    return display, view


def check_output(path: str, display: str | None = None, view: str | None = None) -> None:
    """Fail early (exit 2) when nothing writes ``path`` or ``--display/--view`` do not apply to it."""
    if output_format(path) == "openexr":
        if display or view:
            raise UsageError("--display/--display-view apply to non-EXR outputs (an EXR stays scene-linear)", path)
        return
    if display or view:
        check_display(display, view)


def pixel_type(fmt: str, path: str, half: bool) -> str:
    """The pixel type :func:`write_image` asks format ``fmt`` for (:data:`PIXEL_TYPES`)."""
    types = _BY_EXTENSION.get(os.path.splitext(path)[1].lower()) or PIXEL_TYPES.get(fmt, ("float", "float"))
    return types[0] if half else types[1]


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """Linear light to sRGB-encoded 0..1 (IEC 61966-2-1), clamped; NaN becomes 0.

    >>> [round(float(v), 4) for v in srgb_encode(np.array([0.0, 0.0031308, 0.18, 1.0, 2.0]))]
    [0.0, 0.0404, 0.4614, 1.0, 1.0]
    """
    x = np.clip(np.nan_to_num(linear.astype(np.float32), nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def _display_window_rgba(layer: Layer) -> np.ndarray:
    """``(H, W, 4)`` float32 premultiplied RGBA of the display window (transparent outside the data)."""
    disp = layer.display_window
    img = np.zeros(disp.shape + (4,), np.float32)
    inter = layer.data_window.intersect(disp)
    if not inter.is_empty:
        img[inter.slices_in(disp)] = layer.rgba[inter.slices_in(layer.data_window)]
    return img


def _display_window_z(layer: Layer) -> np.ndarray:
    disp = layer.display_window
    z = np.full(disp.shape, np.inf, np.float32)
    inter = layer.data_window.intersect(disp)
    if layer.z is not None and not inter.is_empty:
        z[inter.slices_in(disp)] = layer.z[inter.slices_in(layer.data_window)]
    return z


def _unpremultiply(rgba: np.ndarray) -> np.ndarray:
    a = rgba[..., 3:4]
    out = rgba.copy()
    np.divide(rgba[..., :3], a, out=out[..., :3], where=a > 0)
    out[..., :3][np.broadcast_to(a <= 0, out[..., :3].shape)] = 0.0
    return out


def linear_interop_id(attributes: dict) -> str | None:
    """The colour interop id of a layer's linear values by its ``chromaticities`` (Rec.709 when it
    has none, as in OpenEXR), None for primaries not in :data:`_PRIMARIES`.

    >>> linear_interop_id({}), linear_interop_id({"chromaticities": _PRIMARIES["lin_ap1_scene"]})
    ('lin_rec709_scene', 'lin_ap1_scene')
    """
    chroma = (attributes or {}).get("chromaticities")
    if chroma is None:
        return "lin_rec709_scene"
    try:
        c = np.asarray(chroma, np.float64).ravel()
    except (TypeError, ValueError):
        return None
    for interop, ref in _PRIMARIES.items():
        if c.size == 8 and np.allclose(c, ref, atol=2e-3):
            return interop
    return None


def _linear_space(config, attributes: dict) -> str:
    """The OCIO colour space of the layer's linear values, else the config's scene_linear."""
    wanted = linear_interop_id(attributes)
    if wanted is not None:
        name = config.resolve(wanted)
        if name in set(config.getColorSpaceNames()):
            return name
    return config.getColorSpaceNameByRole("scene_linear") or "scene_linear"


def _ocio_display(rgb_a: np.ndarray, display: str, view: str, attributes: dict) -> np.ndarray:
    oiio = _oiio()
    config = oiio.ColorConfig()
    src = oiio.ImageBuf(np.ascontiguousarray(rgb_a))
    out = oiio.ImageBufAlgo.ociodisplay(src, display, view, fromspace=_linear_space(config, attributes),
                                        unpremult=False)
    if out.has_error:
        raise WorkError(f"OCIO display transform failed: {out.geterror().strip()}")
    return np.asarray(out.get_pixels(oiio.FLOAT), np.float32).reshape(rgb_a.shape)


#: EXR attributes with an OpenImageIO name other formats know (TIFF tags, PNG text, ...)
_OIIO_NAMES = {"owner": "Copyright", "comments": "ImageDescription", "capDate": "DateTime",
               "pixelAspectRatio": "PixelAspectRatio"}


def write_image(layer: Layer, path: str, *, no_clobber: bool = False, colour_type: str | None = None,
                attributes: dict | None = None, command_line: str | None = None,
                display: str | None = None, view: str | None = None, bits: int | None = None) -> None:
    """Write ``layer``'s display window in the format of ``path``'s extension, atomically.

    See the module docstring for what is written.  ``colour_type`` ``half``
    or ``float`` says which precision the layer counts as (default: its
    own); ``bits=8`` asks for 8 bits whatever the format could hold.
    ``attributes`` (default the layer's) give the copyright, description,
    date and pixel aspect where the format has them; ``Software`` and
    ``rgbaz:commandLine`` are written where the format keeps any metadata.
    """
    from .metadata import COMMAND_LINE, _software

    oiio = _oiio()
    configure_threads()
    fmt = output_format(path)
    if fmt == "openexr":
        raise UsageError("is an EXR name; write it with write_layer", path)
    if display or view:
        display, view = check_display(display, view)
    attributes = layer.attributes if attributes is None else attributes
    half = colour_type == "half" or (colour_type is None and layer.rgba.dtype == np.float16)
    want = "uint8" if bits == 8 else pixel_type(fmt, path, half)
    depth_only = fmt == "zfile"

    # the temporary keeps the output's extension: some writers (pnm) take the kind from the name
    target = AtomicTarget(path, no_clobber, check="image")
    tmp = target.tmp
    try:
        out = oiio.ImageOutput.create(path)
        nch = 1 if depth_only else (4 if out.supports("alpha") else 3)
        h, w = layer.display_window.shape
        spec = oiio.ImageSpec(w, h, nch, want)
        spec.x, spec.y = layer.display_window.x0, layer.display_window.y0
        if nch == 4:
            spec.alpha_channel = 3
        if want == "half" and fmt == "tiff":
            spec.attribute("tiff:half", 1)
        for exr_name, oiio_name in _OIIO_NAMES.items():
            value = attributes.get(exr_name)
            if isinstance(value, str) or (isinstance(value, float) and exr_name == "pixelAspectRatio"):
                spec.attribute(oiio_name, value)
        spec.attribute("Software", _software())
        if command_line:
            spec.attribute(COMMAND_LINE, command_line)
        referred = not depth_only and bool(display or want == "uint8")
        space = _encoded_space(display, view)
        linear = linear_interop_id(attributes) or "scene_linear"
        _open(oiio, out, tmp, spec, space if referred else linear, path, fmt, referred)
        if not referred and not depth_only and out.spec().format.basetype in (oiio.UINT8, oiio.INT8):
            out.close()  # a writer rgbaz has no row for chose 8 bits: those are display-referred too
            referred = True
            _open(oiio, out, tmp, spec, space, path, fmt, referred)
        if depth_only:
            pixels = _display_window_z(layer)[..., None]
        else:
            pixels = _display_window_rgba(layer)
            if referred:
                if nch == 4:  # a curve does not commute with alpha: it is applied to unpremultiplied colour
                    pixels = _unpremultiply(pixels)
                # without alpha the premultiplied colour is the image over black, as it is
                if display:
                    pixels = _ocio_display(pixels, display, view, attributes)
                else:
                    pixels[..., :3] = srgb_encode(pixels[..., :3])
            pixels = np.ascontiguousarray(pixels[..., :nch])
        ok = out.write_image(pixels)
        err = "" if ok else out.geterror()
        out.close()
        if not ok:
            raise WorkError(f"cannot write {fmt}: {(err or oiio.geterror()).strip()}", path)
    except BaseException:
        target.abort()
        raise
    target.commit()


def _encoded_space(display: str | None, view: str | None) -> str:
    """The colour space display-referred pixels are in: the OCIO display/view's, else sRGB."""
    if display:
        name = _oiio().ColorConfig().getDisplayViewColorSpaceName(display, view)
        if name:
            return name
    return "srgb_rec709_scene"


def _open(oiio, out, tmp: str, spec, space: str, path: str, fmt: str, referred: bool = False) -> None:
    """Open ``out`` on ``tmp``, saying the pixels are in colour space ``space``.  Display-referred
    pixels are handed over unassociated, so the writer neither divides them by alpha again (PNG)
    nor calls them associated (TIFF)."""
    spec.attribute("oiio:UnassociatedAlpha", 1 if referred and spec.nchannels == 4 else 0)
    spec.attribute("oiio:ColorSpace", space)
    if not out.open(tmp, spec):
        raise WorkError(f"cannot write {fmt}: {(out.geterror() or oiio.geterror()).strip()}", path)
