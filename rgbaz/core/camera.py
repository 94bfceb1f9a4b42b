"""The camera of a layer: pixels <-> camera space <-> world, and the ground plane.

A camera is the pair of EXR header attributes ``worldToCamera`` and
``worldToNDC`` (OpenEXR standard attributes, Imath row-vector 4x4 matrices:
``p_row @ M``) plus the display window.  Camera space is RenderMan's: +x
right, +y up, +z forward, so a layer's Z channel is the camera-space z of the
surface.  NDC is ``(x_h / w, y_h / w)`` with (0, 0) the top-left *corner* and
(1, 1) the bottom-right corner of the display window, so in continuous pixel
coordinates ``X = x0 + u * width``; pixel ``i`` covers ``[i, i + 1)`` and its
centre is at ``i + 0.5``.

Nothing here assumes a perspective camera: a point at camera depth ``z`` on
the line of sight through NDC ``(u, v)`` is found by solving the two linear
equations ``(p @ C2N)_x = u (p @ C2N)_w`` and ``(p @ C2N)_y = v (p @ C2N)_w``
for camera x, y, which works for perspective and orthographic matrices alike.
Because the right-hand side is affine in ``z`` the line of sight is
``p(z) = A + z B`` in camera space.

>>> cam = Camera.from_fov(90.0, np.eye(4), Window(0, 0, 1, 1))
>>> [round(float(c), 6) for c in cam.camera_point(1.0, 1.0, 2.0)]   # centre pixel corner, depth 2
[0.0, 0.0, 2.0]
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError, UsageError
from .model import Window

MATRIX_FLAGS = "--camera-matrix and --camera-fov"


def parse_floats(text: str, n: int | tuple[int, ...], what: str) -> np.ndarray:
    """``"1,2,3"`` -> float64 array of ``n`` numbers; :class:`UsageError` naming ``what`` otherwise.

    >>> parse_floats("0,1,0,0", 4, "--plane").tolist()
    [0.0, 1.0, 0.0, 0.0]
    """
    counts = (n,) if isinstance(n, int) else tuple(n)
    parts = [p for p in text.replace(";", ",").replace(" ", ",").split(",") if p != ""]
    try:
        vals = np.array([float(p) for p in parts], dtype=np.float64)
    except ValueError:
        raise UsageError(f"{what} wants {' or '.join(map(str, counts))} comma-separated numbers, "
                         f"got '{text}'") from None
    if vals.size not in counts:
        raise UsageError(f"{what} wants {' or '.join(map(str, counts))} comma-separated numbers, got {vals.size}")
    if not np.all(np.isfinite(vals)):
        raise UsageError(f"{what} must be finite numbers, got '{text}'")
    return vals


#: the narrowest --camera-fov (degrees); a 2000 mm lens on a full-frame camera sees about one degree
MIN_FOV = 1e-3


def perspective_camera_to_ndc(fov_x_deg: float, display: Window) -> np.ndarray:
    """Camera-to-NDC matrix of a pinhole camera with horizontal field of view ``fov_x_deg``.

    Square pixels over the display window: ``u = 0.5 + x / (2 z tan(fov/2))``,
    ``v = 0.5 - y / (2 z tan(fov/2) * height / width)``, ``w = z``.
    """
    if not (MIN_FOV <= fov_x_deg < 180.0):
        # below a thousandth of a degree the projection's scale overflows what the kernels compute in
        raise UsageError(f"--camera-fov must be at least {MIN_FOV:g} and below 180 degrees, got {fov_x_deg:g}")
    tx = math.tan(math.radians(fov_x_deg) / 2.0)
    ty = tx * display.height / display.width
    return np.array([[0.5 / tx, 0.0, 0.0, 0.0],
                     [0.0, -0.5 / ty, 0.0, 0.0],
                     [0.5, 0.5, 0.0, 1.0],
                     [0.0, 0.0, 1.0, 0.0]])



def _matrix44(value, name: str, path: str | None) -> np.ndarray:
    """A header matrix as a 4x4 float64 array, or the InputError that names it (a damaged or
    mistyped attribute, e.g. one rgbaz keeps as raw bytes, is not a camera)."""
    try:
        return np.asarray(value, np.float64).reshape(4, 4)
    except (TypeError, ValueError):
        raise InputError(f"{name} is not a 4x4 matrix (type {getattr(value, 'type', type(value).__name__)})",
                         path) from None

@dataclass(frozen=True)
class Camera:
    """A camera: ``world_to_camera`` and ``world_to_ndc`` (row-vector 4x4) and the display window."""

    world_to_camera: np.ndarray
    world_to_ndc: np.ndarray
    display_window: Window

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_fov(cls, fov_x_deg: float, world_to_camera: np.ndarray, display: Window) -> Camera:
        w2c = np.asarray(world_to_camera, np.float64).reshape(4, 4)
        return cls(w2c, w2c @ perspective_camera_to_ndc(fov_x_deg, display), display)

    @classmethod
    def of_layer(cls, layer, *, fov: float | None = None, matrix: np.ndarray | None = None) -> Camera:
        """The camera of ``layer`` from its header attributes, overridden by the flag values.

        ``matrix`` (``--camera-matrix``, 16 numbers, worldToCamera) replaces
        the file's worldToCamera; ``fov`` (``--camera-fov``, degrees across
        the display width) replaces its worldToNDC by a pinhole projection.
        A layer lacking what the flags do not give raises an
        :class:`InputError` naming the flags.
        """
        attrs = layer.attributes or {}
        w2c = np.asarray(matrix, np.float64).reshape(4, 4) if matrix is not None else attrs.get("worldToCamera")
        if w2c is None:
            raise InputError(f"has no worldToCamera attribute: give the camera with {MATRIX_FLAGS}",
                             layer.name)
        w2c = _matrix44(w2c, "worldToCamera", layer.name)
        if fov is not None:
            cam = cls.from_fov(fov, w2c, layer.display_window)
        else:
            w2n = attrs.get("worldToNDC")
            if w2n is None:
                flag = "--camera-fov" if "worldToCamera" in attrs or matrix is not None else MATRIX_FLAGS
                raise InputError(f"has no worldToNDC attribute: give the camera with {flag}", layer.name)
            w2n = _matrix44(w2n, "worldToNDC", layer.name)
            if matrix is not None and "worldToCamera" in attrs:
                # keep the file's projection but move it with the new camera
                file_w2c = _matrix44(attrs["worldToCamera"], "worldToCamera", layer.name)
                if abs(np.linalg.det(file_w2c)) < 1e-12:
                    raise InputError("worldToCamera is singular", layer.name)
                w2n = w2c @ (np.linalg.inv(file_w2c) @ w2n)
            cam = cls(w2c, w2n, layer.display_window)
        cam.check(layer.name)
        return cam

    def check(self, path: str | None = None) -> None:
        if not (np.all(np.isfinite(self.world_to_camera)) and np.all(np.isfinite(self.world_to_ndc))):
            raise InputError("camera matrices are not finite", path)
        if abs(np.linalg.det(self.world_to_camera)) < 1e-12:
            raise InputError("worldToCamera is singular", path)
        if self.display_window.is_empty:
            raise InputError("empty display window", path)

    def same_as(self, other: Camera, rtol: float = 1e-5) -> bool:
        scale = max(1.0, float(np.abs(self.world_to_ndc).max()), float(np.abs(self.world_to_camera).max()))
        return (self.display_window == other.display_window
                and np.allclose(self.world_to_camera, other.world_to_camera, rtol=0, atol=rtol * scale)
                and np.allclose(self.world_to_ndc, other.world_to_ndc, rtol=0, atol=rtol * scale))

    # ------------------------------------------------------------------ matrices

    @property
    def camera_to_world(self) -> np.ndarray:
        return np.linalg.inv(self.world_to_camera)

    @property
    def camera_to_ndc(self) -> np.ndarray:
        """``p_cam @ C2N`` = homogeneous NDC (the projection without the camera's placement)."""
        return self.camera_to_world @ self.world_to_ndc

    @property
    def window_params(self) -> np.ndarray:
        """``[x0, y0, width, height]`` of the display window (continuous pixel = x0 + u * width)."""
        d = self.display_window
        return np.array([d.x0, d.y0, d.width, d.height], dtype=np.float64)

    # ------------------------------------------------------------------ points

    def pixel_to_ndc(self, px, py):
        d = self.display_window
        return (np.asarray(px, np.float64) - d.x0) / d.width, (np.asarray(py, np.float64) - d.y0) / d.height

    def ndc_to_pixel(self, u, v):
        d = self.display_window
        return d.x0 + np.asarray(u, np.float64) * d.width, d.y0 + np.asarray(v, np.float64) * d.height

    def sight_lines(self, px, py) -> tuple[np.ndarray, np.ndarray]:
        """Lines of sight through continuous pixel positions: camera points ``A + z B`` (shape (..., 3))."""
        u, v = self.pixel_to_ndc(px, py)
        return sight_lines_ndc(self.camera_to_ndc, u, v)

    def camera_point(self, px, py, z) -> np.ndarray:
        """Camera-space point at depth ``z`` seen at continuous pixel position (px, py)."""
        a, b = self.sight_lines(px, py)
        return a + np.asarray(z, np.float64)[..., None] * b

    def world_point(self, px, py, z) -> np.ndarray:
        return camera_to_world_points(self.camera_point(px, py, z), self.world_to_camera)

    def project(self, p_world) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World points (..., 3) -> continuous pixel x, y and camera z."""
        p = np.asarray(p_world, np.float64)
        ph = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1)
        q = ph @ self.world_to_ndc
        c = ph @ self.world_to_camera
        with np.errstate(divide="ignore", invalid="ignore"):
            px, py = self.ndc_to_pixel(q[..., 0] / q[..., 3], q[..., 1] / q[..., 3])
        return px, py, c[..., 2]

    # ------------------------------------------------------------------ the ground plane

    def plane_in_camera(self, plane_world) -> np.ndarray:
        """World plane ``n.p + D = 0`` (4 numbers) as the same plane in camera space.

        Planes transform by the inverse transpose; with row vectors,
        ``plane_cam = W2C^-1 @ plane_world`` (p_cam @ plane_cam = p_world @ plane_world).
        """
        return plane_to_camera(plane_world, self.world_to_camera)

    def plane_depth(self, px, py, plane_world) -> np.ndarray:
        """Camera z where the line of sight through (px, py) meets the plane; +inf where it does not.

        The plane is "not visible" where the line of sight is parallel to it
        or meets it behind the camera (z <= 0).
        """
        a, b = self.sight_lines(px, py)
        return plane_depth_lines(a, b, self.plane_in_camera(plane_world))


def sight_lines_ndc(c2n: np.ndarray, u, v) -> tuple[np.ndarray, np.ndarray]:
    """Camera-space lines ``A + z B`` that project to NDC (u, v) under ``c2n``.

    Solves ``x (M00 - u M03) + y (M10 - u M13) = -(z (M20 - u M23) + M30 - u M33)``
    and the same with column 1 and v, by Cramer's rule; A, B have z = 0, 1.
    """
    m = np.asarray(c2n, np.float64)
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    a11 = m[0, 0] - u * m[0, 3]
    a12 = m[1, 0] - u * m[1, 3]
    a21 = m[0, 1] - v * m[0, 3]
    a22 = m[1, 1] - v * m[1, 3]
    det = a11 * a22 - a12 * a21
    out = []
    for zc in (0.0, 1.0):
        r1 = -(zc * (m[2, 0] - u * m[2, 3]) + m[3, 0] - u * m[3, 3])
        r2 = -(zc * (m[2, 1] - v * m[2, 3]) + m[3, 1] - v * m[3, 3])
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (r1 * a22 - a12 * r2) / det
            y = (a11 * r2 - r1 * a21) / det
        out.append(np.stack([x, y, np.full_like(x, zc)], axis=-1))
    a, p1 = out
    return a, p1 - a


def plane_to_camera(plane_world, world_to_camera) -> np.ndarray:
    plane = np.asarray(plane_world, np.float64).reshape(4)
    return np.linalg.inv(np.asarray(world_to_camera, np.float64)) @ plane


def plane_depth_lines(a: np.ndarray, b: np.ndarray, plane_cam: np.ndarray) -> np.ndarray:
    """z where ``A + z B`` meets the camera-space plane; +inf if parallel or behind the camera."""
    n = plane_cam[:3]
    num = -(a @ n + plane_cam[3])
    den = b @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        z = num / den
    return np.where(np.isfinite(z) & (z > 0) & (den != 0), z, np.inf)


def camera_to_world_points(p_cam: np.ndarray, world_to_camera: np.ndarray) -> np.ndarray:
    c2w = np.linalg.inv(np.asarray(world_to_camera, np.float64))
    p = np.asarray(p_cam, np.float64)
    return p @ c2w[:3, :3] + c2w[3, :3]


def world_to_camera_points(p_world, world_to_camera) -> np.ndarray:
    m = np.asarray(world_to_camera, np.float64)
    return np.asarray(p_world, np.float64) @ m[:3, :3] + m[3, :3]


def world_to_camera_dirs(d_world, world_to_camera) -> np.ndarray:
    """Directions transform by the 3x3 part only (no translation)."""
    return np.asarray(d_world, np.float64) @ np.asarray(world_to_camera, np.float64)[:3, :3]


def unit_vector(v, what: str) -> np.ndarray:
    """``v / |v|`` without overflow: 1e308,1e308,1e308 is a direction like any other.

    >>> unit_vector((1e308, 1e308, 1e308), "--light-dir").round(6).tolist()
    [0.57735, 0.57735, 0.57735]
    """
    d = np.asarray(v, np.float64)
    scale = float(np.max(np.abs(d))) if d.size else 0.0
    if not (scale > 0 and np.isfinite(scale)):
        raise UsageError(f"{what} must be a finite, non-zero vector")
    d = d / scale  # largest component +-1: the norm below cannot overflow or underflow
    return d / float(np.linalg.norm(d))


def normalize_plane(plane) -> np.ndarray:
    """``--plane NX,NY,NZ,D`` scaled so |n| = 1 (the signed distance is then ``n.p + D``)."""
    p = np.asarray(plane, np.float64).reshape(4)
    scale = float(np.max(np.abs(p[:3])))
    if not (scale > 0 and np.isfinite(scale)):
        raise UsageError("--plane needs a non-zero normal NX,NY,NZ")
    p = p / scale
    norm = float(np.linalg.norm(p[:3]))
    return p / norm
