"""A deformed elbow is lit correctly: the normals the vertex shader produces (rest normal + blended per-example
normal deltas, skinned) agree with the normals of the deformed surface itself, recomputed from the read-back
positions by area-weighted face normals (``viewer.core.geometry.vertex_normals``) — an oracle that never sees
the normal deltas. Without the deltas (rest normals only) the same surface is lit visibly wrong, so the check can
fail. The image of the elbow lit with the shader's normals also matches the image lit with the recomputed ones."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from viewer import paths
from viewer.core.camera import Camera
from viewer.core.geometry import vertex_normals
from viewer.io.rigs import load_rig
from viewer.gpu.offscreen import render_positions_image
from viewer.gpu.renderer import MeshRenderer

pytestmark = pytest.mark.gl

MOVING = 1e-3  # metres of corrective: the vertices the PSD moves (the elbow region)
# Measured on the bundled arm at 90..135 degrees: blended normals are 0.6..1.4 degrees off the recomputed surface
# normals on average (vertex normals of a faceted mesh are an estimate themselves), the rest normals 7..10.
MEAN_ANGLE_LIMIT_DEG = 2.5
P95_ANGLE_LIMIT_DEG = 8.0
RATIO_TO_REST_NORMALS = 4.0  # the deltas make the mean error at least this much smaller
# Lit images: fraction of the arm's pixels whose colour differs by more than 8/255 between the shader's normals
# and the recomputed ones. Between examples the normal deltas are blended linearly in rest space while the true
# normals turn, so the error peaks midway: measured 2.6 % / 6.2 % / 5.1 % at 90 / 105 / 120 degrees with the arm's
# examples at 70 and 140 (0.1 % at 135, next to an example), against 25 % / 32 % / 37 % with rest normals only.
PIXEL_TOLERANCE = 8
LIT_BUDGET = 0.08
REST_NORMALS_RATIO = 4.0  # rest normals alone must be at least this much worse at every pose


@pytest.fixture(scope="module")
def arm():
    return load_rig(paths.bundled_rig("arm"))


def gpu_readback(ctx, static, frame):
    renderer = MeshRenderer(ctx, static)
    try:
        renderer.update(frame)
        return renderer.read_positions(), renderer.read_normals()
    finally:
        renderer.release()


def angles_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)))


@pytest.mark.parametrize("elbow", [90.0, 135.0])
def test_blended_normals_follow_the_deformed_surface(gl, arm, elbow):
    static = arm.static_inputs("psd")
    assert static.normal_coefficients is not None, "the rig derives normal deltas per example"
    frame = arm.frame_inputs({"elbow": elbow}, mode="psd")
    positions, normals = gpu_readback(gl, static, frame)
    _, rest_only = gpu_readback(gl, dataclasses.replace(static, normal_coefficients=None), frame)
    truth = vertex_normals(positions, static.indices)
    moving = np.linalg.norm(positions - arm.deform({"elbow": elbow}, mode="ssd"), axis=1) > MOVING
    assert moving.sum() > 100, "the corrective moves the elbow"
    error, error_rest = angles_deg(normals, truth)[moving], angles_deg(rest_only, truth)[moving]
    assert error.mean() < MEAN_ANGLE_LIMIT_DEG, error.mean()
    assert np.percentile(error, 95) < P95_ANGLE_LIMIT_DEG, np.percentile(error, 95)
    assert error_rest.mean() > RATIO_TO_REST_NORMALS * error.mean(), (error.mean(), error_rest.mean())


@pytest.mark.parametrize("elbow", [90.0, 105.0, 120.0])
def test_lit_elbow_matches_the_surface_normals_image(gl, arm, elbow):
    static = arm.static_inputs("psd")
    frame = arm.frame_inputs({"elbow": elbow}, mode="psd")
    positions, normals = gpu_readback(gl, static, frame)
    _, rest_only = gpu_readback(gl, dataclasses.replace(static, normal_coefficients=None), frame)
    truth = vertex_normals(positions, static.indices)
    camera = Camera.framing(positions.min(axis=0), positions.max(axis=0), azimuth_deg=20.0, elevation_deg=12.0)
    images = {name: render_positions_image(gl, positions, n, static.indices, camera, (192, 192))
              for name, n in (("shader", normals), ("truth", truth), ("rest", rest_only))}
    covered = (images["truth"][..., :3] != images["truth"][0, 0, :3]).any(axis=2)

    def failing(name):
        diff = np.abs(images[name].astype(int) - images["truth"].astype(int)).max(axis=2)
        return float((diff[covered] > PIXEL_TOLERANCE).mean())

    assert failing("shader") < LIT_BUDGET, failing("shader")
    assert failing("rest") > REST_NORMALS_RATIO * failing("shader"), (failing("rest"), failing("shader"))
