"""Rendered pixels equal the CPU twin of the shading model (viewer/core/shading.py ↔ shaders/shading.glsl)."""

from __future__ import annotations

import numpy as np
import pytest

from viewer.core import shading
from viewer.core.camera import Camera
from viewer.gpu.offscreen import render_positions_image
from viewer.gpu.renderer import DrawStyle, light_directions

SIZE = (65, 65)  # odd: the centre pixel's centre is the image centre
#: 8-bit output: half a step of rounding, plus float32 vs float64 arithmetic and the interpolated normal's
#: renormalisation: one step (measured: every case within it on llvmpipe).
PIXEL_ATOL = 1
BASE = (0.80, 0.66, 0.58, 1.0)


def quad(normal):
    """A 4 x 4 square in the z = 0 plane, with the same (unit) normal at every vertex: the normal is exactly that."""
    p = np.array([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], np.float32)
    n = np.tile(np.asarray(normal, np.float32) / np.linalg.norm(normal), (4, 1))
    return p, n.astype(np.float32), np.array([[0, 1, 2], [0, 2, 3]], np.uint32)


@pytest.mark.parametrize("lighting", ["studio", "headlight", "normals"])
@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (0.3, 0.4, 1.0), (-0.6, 0.2, 0.7), (0.1, -0.8, 0.5)])
@pytest.mark.parametrize("azimuth", [0.0, 25.0])
def test_centre_pixel_equals_the_cpu_shading(gl, lighting, normal, azimuth):
    camera = Camera(azimuth, 0.0, 3.0, (0.0, 0.0, 0.0))
    p, n, tri = quad(normal)
    image = render_positions_image(gl, p, n, tri, camera, SIZE, base_color=np.tile(BASE, (4, 1)).astype(np.float32),
                                   style=DrawStyle(lighting=lighting), samples=0)
    got = image[SIZE[1] // 2, SIZE[0] // 2, :3].astype(int)
    v = camera.eye() / np.linalg.norm(camera.eye())  # the centre pixel sees the origin
    flip = -1.0 if np.dot(n[0], camera.eye()) < 0 else 1.0  # two-sided: a back face is lit with the flipped normal
    dirs = light_directions(camera)
    expected = shading.shade(flip * n[0], v, BASE[:3], lighting=lighting, key_dir=dirs["u_key_dir"],
                             fill_dir=dirs["u_fill_dir"], rim_dir=dirs["u_rim_dir"])
    np.testing.assert_allclose(got, np.round(expected * 255), atol=PIXEL_ATOL)


def test_heat_ramp_ends_and_midpoints():
    np.testing.assert_allclose(shading.heat_ramp([0.0, 0.25, 1.0]),
                               [[0.05, 0.05, 0.35], [0.00, 0.45, 0.90], [0.85, 0.10, 0.05]])
    np.testing.assert_allclose(shading.heat_ramp(0.125), [0.025, 0.25, 0.625])


def test_tone_map_and_gamma_round_trip():
    c = np.linspace(0, 1, 11)
    np.testing.assert_allclose(shading.linear_to_srgb(shading.srgb_to_linear(c)), c, atol=1e-12)
    assert shading.tone_map(4.0) == pytest.approx(2.0)


def test_a_mesh_without_triangles_still_clears_its_viewport(gl):
    camera = Camera(0.0, 0.0, 3.0, (0.0, 0.0, 0.0))
    p, n, _ = quad((0, 0, 1))
    background = (0.2, 0.4, 0.6)
    image = render_positions_image(gl, p, n, np.zeros((0, 3), np.uint32), camera, SIZE,
                                   style=DrawStyle(background=background), samples=0)
    np.testing.assert_allclose(image[..., :3].reshape(-1, 3).mean(0), np.round(np.array(background) * 255), atol=1)
