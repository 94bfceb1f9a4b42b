"""The camera model: pixels <-> camera <-> world, the ground plane, attributes and flags."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from conftest import SAMPLES, TOL
from naive_shadow import ortho_camera, perspective_camera
from rgbaz.core.camera import Camera, normalize_plane, parse_floats
from rgbaz.core.errors import InputError, UsageError
from rgbaz.core.model import Layer, Window

DISPLAY = Window(0, 0, 63, 47)


def cameras():
    return [perspective_camera((0.8, 2.4, -7.5), (0.0, 0.5, 0.0), 40.0, DISPLAY),
            perspective_camera((3.0, 1.0, 2.0), (0.0, 0.0, 0.0), 75.0, DISPLAY),
            ortho_camera((0.0, 5.0, 0.0), (0.0, 0.0, 0.0), 2.0, DISPLAY, up=(0.0, 0.0, 1.0))]


@settings(max_examples=60, deadline=None)
@given(st.floats(-10, 74), st.floats(-10, 58), st.floats(0.1, 100.0), st.integers(0, 2))
def test_world_point_projects_back(px, py, z, which):
    cam = cameras()[which]
    p = cam.world_point(np.array([px]), np.array([py]), np.array([z]))
    qx, qy, qz = cam.project(p)
    np.testing.assert_allclose([qx[0], qy[0], qz[0]], [px, py, z], rtol=1e-9, atol=1e-7)


def test_ndc_corners_are_display_corners():
    cam = cameras()[0]
    # the optical axis meets the image centre, the corner of four pixels
    p = np.array([[0.0, 0.0, 5.0]]) @ cam.camera_to_world[:3, :3] + cam.camera_to_world[3, :3]
    px, py, z = cam.project(p)
    np.testing.assert_allclose([px[0], py[0], z[0]], [32.0, 24.0, 5.0], atol=1e-9)
    # camera +y is up, NDC v grows downwards
    p2 = np.array([[0.0, 1.0, 5.0]]) @ cam.camera_to_world[:3, :3] + cam.camera_to_world[3, :3]
    assert cam.project(p2)[1][0] < 24.0


@pytest.mark.parametrize("which", [0, 1, 2])
def test_plane_depth_lies_on_plane(which):
    cam = cameras()[which]
    plane = normalize_plane((0.0, 1.0, 0.0, 0.0))
    ys, xs = np.mgrid[0:48, 0:64].astype(float) + 0.5
    z = cam.plane_depth(xs, ys, plane)
    seen = np.isfinite(z)
    assert seen.any()
    pts = cam.world_point(xs[seen], ys[seen], z[seen])
    np.testing.assert_allclose(pts @ plane[:3] + plane[3], 0.0, atol=1e-9 * max(1.0, float(z[seen].max())))


def test_horizon_pixels_do_not_see_the_plane():
    # camera 1 unit above the ground looking level: the upper half sees sky
    cam = perspective_camera((0.0, 1.0, 0.0), (0.0, 1.0, 10.0), 60.0, DISPLAY)
    ys, xs = np.mgrid[0:48, 0:64].astype(float) + 0.5
    z = cam.plane_depth(xs, ys, (0.0, 1.0, 0.0, 0.0))
    assert np.all(np.isinf(z[:24])) and np.all(np.isfinite(z[24:]))
    assert np.all(z[24:] > 0)


def _layer(attrs):
    rgba = np.zeros((2, 2, 4), np.float32)
    return Layer(rgba, np.ones((2, 2), np.float32), Window(0, 0, 1, 1), Window(0, 0, 1, 1),
                 attributes=attrs, name="c.exr")


def test_missing_attributes_name_the_flags():
    with pytest.raises(InputError, match="--camera-matrix and --camera-fov"):
        Camera.of_layer(_layer({}))
    with pytest.raises(InputError, match="--camera-fov"):
        Camera.of_layer(_layer({"worldToCamera": np.eye(4)}))


def test_damaged_camera_attributes_are_input_errors():
    from rgbaz.io.metadata import RawAttribute

    # an attribute whose bytes do not decode is kept raw: it is no camera (found by tests/test_fuzz.py)
    raw = RawAttribute("m44f", b"\0" * 10)
    with pytest.raises(InputError, match="worldToCamera is not a 4x4 matrix"):
        Camera.of_layer(_layer({"worldToCamera": raw, "worldToNDC": np.eye(4)}))
    with pytest.raises(InputError, match="worldToNDC is not a 4x4 matrix"):
        Camera.of_layer(_layer({"worldToCamera": np.eye(4), "worldToNDC": np.zeros(5)}))
    with pytest.raises(InputError, match="singular"):
        Camera.of_layer(_layer({"worldToCamera": np.zeros((4, 4)), "worldToNDC": np.eye(4)}), matrix=np.eye(4))


def test_flags_give_the_camera():
    cam = Camera.of_layer(_layer({}), fov=90.0, matrix=np.eye(4))
    # 90 degrees over 2 pixels: x = z at the right edge of the display window
    px, py, z = cam.project(np.array([[1.0, 0.0, 1.0]]))
    np.testing.assert_allclose([px[0], py[0], z[0]], [2.0, 1.0, 1.0], atol=TOL)
    with pytest.raises(UsageError):
        Camera.of_layer(_layer({}), fov=190.0, matrix=np.eye(4))


def test_parse_floats():
    assert parse_floats("1, 2,3", 3, "--x").tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(UsageError, match="--light-dir"):
        parse_floats("1,2", 3, "--light-dir")
    with pytest.raises(UsageError):
        parse_floats("a,b,c", 3, "--light-dir")
    with pytest.raises(UsageError):
        normalize_plane((0, 0, 0, 1))


def test_sample_scene_camera_matches_its_json():
    d = SAMPLES / "shadow_sphere"
    if not (d / "scene.json").exists():
        pytest.skip("sample_layers/shadow_sphere not generated")
    from rgbaz.io import read_layer

    scene = json.loads((d / "scene.json").read_text())
    cam = Camera.of_layer(read_layer(str(d / "caster.exr")))
    want = scene["shadow_of_sphere_centre"]
    px, py, z = cam.project(np.array([want["world"]]))
    np.testing.assert_allclose([px[0], py[0]], want["pixel"], atol=1e-3)
    np.testing.assert_allclose(z[0], want["camera_z"], rtol=1e-5)
