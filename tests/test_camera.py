"""viewer/core/camera.py (pure numpy) against pyrr's look-at and perspective (row-vector matrices: transposed)."""

from __future__ import annotations

import numpy as np
import pyrr
import pytest
from hypothesis import given
from hypothesis import strategies as st

from viewer.core.camera import ELEVATION_LIMIT_DEG, Camera, fit_distance

EXACT = 1e-9  # float64 arithmetic on values of order 1


@given(st.floats(-180, 180), st.floats(-80, 80), st.floats(0.1, 50), st.floats(0.2, 3.0))
def test_view_and_projection_match_pyrr(azimuth, elevation, distance, aspect):
    camera = Camera(azimuth, elevation, distance, np.array([0.3, -1.0, 2.0]))
    eye = camera.eye()
    np.testing.assert_allclose(camera.view_matrix(), pyrr.matrix44.create_look_at(eye, camera.target, [0, 1, 0]).T,
                               atol=EXACT * max(1.0, distance))
    near, far = camera.near_far()
    expected = pyrr.matrix44.create_perspective_projection(camera.fov_deg, aspect, near, far).T
    np.testing.assert_allclose(camera.projection_matrix(aspect), expected, rtol=1e-9, atol=EXACT)


def test_default_camera_looks_down_minus_z_from_plus_z():
    camera = Camera(0.0, 0.0, 5.0, np.zeros(3))
    np.testing.assert_allclose(camera.eye(), [0, 0, 5], atol=EXACT)
    np.testing.assert_allclose(camera.view_matrix() @ [0, 0, 0, 1], [0, 0, -5, 1], atol=EXACT)
    right, up, back = camera.basis()
    np.testing.assert_allclose([right, up, back], np.eye(3), atol=EXACT)


def test_framing_sees_the_whole_box():
    lo, hi = np.array([-1.0, 0.0, -0.5]), np.array([2.0, 3.0, 0.5])
    camera = Camera.framing(lo, hi, azimuth_deg=37.0, elevation_deg=21.0)
    corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    clip = corners @ camera.view_projection(1.0).T
    ndc = clip[:, :3] / clip[:, 3:]
    assert np.all(np.abs(ndc) < 1.0)


@given(st.floats(-180, 180), st.floats(-80, 80), st.floats(0.3, 3.0))
def test_fit_distance_puts_the_binding_point_on_the_frame_edge(azimuth, elevation, aspect):
    """Checked with the camera's own projection: the binding point lands on the NDC border, the rest inside."""
    rng = np.random.default_rng(7)
    points = rng.normal(size=(40, 3))
    camera = Camera(azimuth, elevation, 1.0, np.zeros(3))
    rel = points @ np.stack(camera.basis()).T
    tan_y = np.tan(np.radians(camera.fov_deg) / 2.0)
    camera.distance = fit_distance(rel[:, 0], rel[:, 1], rel[:, 2], tan_y * aspect, tan_y)
    assert camera.distance > rel[:, 2].max()  # these points are spread wide enough that the eye stays in front
    clip = np.c_[points, np.ones(len(points))] @ camera.view_projection(aspect).T
    ndc = np.abs(clip[:, :2] / clip[:, 3:])
    assert ndc.max() == pytest.approx(1.0, abs=EXACT)


def test_orbit_pan_zoom():
    camera = Camera(170.0, 80.0, 4.0, np.zeros(3))
    camera.orbit(20.0, 30.0)
    assert camera.azimuth_deg == -170.0 and camera.elevation_deg == ELEVATION_LIMIT_DEG
    camera = Camera(0.0, 0.0, 4.0, np.zeros(3)).pan(0.25, -0.5).zoom(2.0)
    np.testing.assert_allclose(camera.target, [1.0, -2.0, 0.0], atol=EXACT)
    assert camera.distance == 2.0
