"""GPU vertex readback (transform feedback of shaders/mesh.vert, the program that draws) against
``viewer.core.deform.deform_cpu``, for every deformation path: SSD, blend shapes, RBF PSD with each kernel, weighted
PSD (per-vertex kernel in the shader), Shepard, normal deltas, several influence sets, wrapped and split textures.
The GLSL kernels are also checked against their analytic formulas directly."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import random_bones, random_frame, random_static

from viewer.core import kernels
from viewer.core.kernels import KERNELS
from viewer.core.deform import deform_cpu
from viewer.core.frame import ACTIVATION_UNIFORM, ACTIVATION_WEIGHTED, FrameInputs, StaticInputs, WeightedParams
from viewer.core.shepard import shepard_activations
from viewer.gpu.renderer import MeshRenderer
from viewer.gpu.shaders import build_program
from viewer.paths import shaders_dir

pytestmark = pytest.mark.gl

# float32 on both sides, different summation order and fused multiply-adds: 1e-5 of the bounding-box diagonal.
READBACK_TOLERANCE = 1e-5
# Normals are unit vectors; after blending deltas and normalising, a few float32 ulps of each input add up.
NORMAL_TOLERANCE = 1e-4


def diagonal(positions: np.ndarray) -> float:
    return float(np.linalg.norm(positions.max(axis=0) - positions.min(axis=0)))


def gpu_deform(ctx, static: StaticInputs, frame: FrameInputs, **kwargs):
    renderer = MeshRenderer(ctx, static, **kwargs)
    try:
        renderer.update(frame)
        return renderer.read_positions(), renderer.read_normals(), renderer
    finally:
        renderer.release()


def assert_matches_cpu(ctx, static, frame, **kwargs):
    positions, normals, renderer = gpu_deform(ctx, static, frame, **kwargs)
    cpu_positions, cpu_normals = deform_cpu(static, frame)
    tolerance = READBACK_TOLERANCE * diagonal(cpu_positions)
    np.testing.assert_allclose(positions, cpu_positions, rtol=0, atol=tolerance)
    np.testing.assert_allclose(normals, cpu_normals, rtol=0, atol=NORMAL_TOLERANCE)
    return renderer


def test_ssd_matches_cpu(gl):
    rng = np.random.default_rng(1)
    static = random_static(rng, 2000, 0)
    assert_matches_cpu(gl, static, random_frame(rng, static))


def test_eight_influences_use_two_attribute_sets(gl):
    rng = np.random.default_rng(2)
    static = random_static(rng, 1500, 3, influences=7, joints=9)
    assert_matches_cpu(gl, static, random_frame(rng, static, joints=9))


def test_blend_shapes_on_an_unskinned_node_with_a_model_matrix(gl):
    rng = np.random.default_rng(3)
    static = random_static(rng, 1200, 6, normal_deltas=True)
    static.joints = static.weights = None
    model = random_bones(rng, 1)[0] @ np.diag([1.5, 0.5, 2.0, 1.0])  # non-uniform scale: inverse-transpose normals
    weights = np.array([0.0, 0.7, 0.0, 0.0, 1.0, 0.25], np.float32)  # zero groups are skipped in the shader
    assert_matches_cpu(gl, static, FrameInputs(weights, ACTIVATION_UNIFORM, None, model.astype(np.float32)))


def test_a_skinned_mesh_without_bone_matrices_uses_the_model_matrix_like_the_cpu(gl):
    rng = np.random.default_rng(4)
    static = random_static(rng, 500, 2)
    model = random_bones(rng, 1)[0].astype(np.float32)
    assert_matches_cpu(gl, static, FrameInputs(np.ones(2, np.float32), ACTIVATION_UNIFORM, None, model))


@pytest.mark.parametrize("active", [[], [0], [5], [1, 2, 9], list(range(12))])
def test_only_the_active_groups_are_read(gl, active):
    """The corrective loop runs over the groups with a nonzero activation (``u_active_groups``, a uniform trip
    count): the inactive groups take no part (their coefficients here are NaN), and the result is the CPU's without
    them."""
    from viewer.core.texels import active_groups

    rng = np.random.default_rng(40 + len(active))
    static = random_static(rng, 700, 45, normal_deltas=True)  # 12 groups, the last one partly padding
    frame = random_frame(rng, static)
    groups = np.arange(45) // 4
    frame.activations = np.where(np.isin(groups, active), frame.activations, 0.0).astype(np.float32)
    frame.activations[4 * 9 + 1:4 * 9 + 3] = 0.0  # a group is active if any of its four is
    np.testing.assert_array_equal(active_groups(frame.activations), [g for g in active])
    clean = static
    poisoned = dataclasses.replace(static, coefficients=static.coefficients.copy(),
                                   normal_coefficients=static.normal_coefficients.copy())
    unread = ~np.isin(groups, active)
    poisoned.coefficients[:, unread] = np.nan
    poisoned.normal_coefficients[:, unread] = np.nan
    positions, normals, renderer = gpu_deform(gl, poisoned, frame)
    assert renderer._active[1] == len(active)
    cpu_positions, cpu_normals = deform_cpu(clean, frame)
    np.testing.assert_allclose(positions, cpu_positions, rtol=0, atol=READBACK_TOLERANCE * diagonal(cpu_positions))
    np.testing.assert_allclose(normals, cpu_normals, rtol=0, atol=NORMAL_TOLERANCE)


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_rbf_psd_with_each_kernel(gl, kernel):
    """Plain PSD: the kernel values are computed once per frame on the CPU and passed as the activations."""
    rng = np.random.default_rng(10 + KERNELS[kernel].id)
    centers = rng.uniform(-1, 1, size=(9, 2))
    pose = rng.uniform(-1, 1, size=2)
    activations = kernels.kernel_value(kernel, np.linalg.norm(pose - centers, axis=1), 0.7).astype(np.float32)
    activations = np.concatenate([activations, [1.0, *pose]]).astype(np.float32)  # linear polynomial tail
    static = random_static(rng, 1000, len(activations), normal_deltas=kernel == "gaussian", scale=0.02)
    frame = random_frame(rng, static)
    frame.activations = activations
    assert_matches_cpu(gl, static, frame)


def test_shepard_activations(gl):
    rng = np.random.default_rng(20)
    centers = rng.uniform(-1, 1, size=(6, 3))
    static = random_static(rng, 800, 6)
    frame = random_frame(rng, static)
    frame.activations = shepard_activations(centers, rng.uniform(-1, 1, size=3), power=2.0).astype(np.float32)
    assert abs(float(frame.activations.sum()) - 1.0) < 1e-6
    assert_matches_cpu(gl, static, frame)


WEIGHTED_CASES = [("gaussian", -1), ("linear", 0), ("cubic", 1), ("thin_plate", 1), ("multiquadric", 0),
                  ("inverse_multiquadric", -1), ("gaussian", 1)]


@pytest.mark.parametrize(("kernel", "polynomial"), WEIGHTED_CASES)
def test_weighted_psd_per_vertex_kernel_in_the_shader(gl, kernel, polynomial):
    rng = np.random.default_rng(30 + KERNELS[kernel].id + 7 * polynomial)
    n, a, v = 7, 5, 900  # 5 axes: the axis weights take two texels per vertex
    basis = n + (1 if polynomial >= 0 else 0) + (a if polynomial == 1 else 0)
    static = random_static(rng, v, basis, normal_deltas=polynomial == 1, scale=0.02)
    axis_weights = rng.random((v, a)).astype(np.float32)
    axis_weights[rng.random((v, a)) < 0.3] = 0.0
    static.weighted = WeightedParams(rng.uniform(-1, 1, size=(n, a)).astype(np.float32), axis_weights, kernel, 0.6,
                                     polynomial)
    frame = random_frame(rng, static)
    frame.activation_mode = ACTIVATION_WEIGHTED
    frame.activations = rng.uniform(-1, 1, size=a).astype(np.float32)
    assert_matches_cpu(gl, static, frame)


def test_coefficients_wrap_into_rows_and_split_across_textures(gl):
    """6000 vertices x 9 coefficients (3 vec4 groups = 9 texels each): with a 600 kB texture limit the data needs
    two textures, the first 37 494 texels long, so wider than the 16 384 limit and wrapped into three rows."""
    rng = np.random.default_rng(40)
    static = random_static(rng, 6000, 9, normal_deltas=True)
    renderer = assert_matches_cpu(gl, static, random_frame(rng, static), byte_limit=600_000)
    layout = renderer.coefficient_layout
    assert layout.texture_count == 2
    assert layout.texture_size(0)[1] > 1 and layout.width == renderer.limits.max_texture_size


def test_weighted_psd_with_split_coefficients(gl):
    rng = np.random.default_rng(41)
    n, a, v = 4, 2, 3000
    static = random_static(rng, v, n + 1, scale=0.02)
    static.weighted = WeightedParams(rng.uniform(-1, 1, size=(n, a)).astype(np.float32),
                                     rng.random((v, a)).astype(np.float32), "gaussian", 0.5, 0)
    frame = random_frame(rng, static)
    frame.activation_mode, frame.activations = ACTIVATION_WEIGHTED, np.array([0.3, -0.2], np.float32)
    renderer = assert_matches_cpu(gl, static, frame, byte_limit=80_000)
    assert renderer.coefficient_layout.texture_count == 4


def test_new_pose_new_readback(gl):
    rng = np.random.default_rng(50)
    static = random_static(rng, 300, 4)
    renderer = MeshRenderer(gl, static)
    try:
        for _ in range(3):
            frame = random_frame(rng, static)
            renderer.update(frame)
            np.testing.assert_allclose(renderer.read_positions(), deform_cpu(static, frame)[0],
                                       atol=READBACK_TOLERANCE * 4)
    finally:
        renderer.release()


KERNEL_TEST_SHADER = """#version 330
#include "{kernels}"
in float a_r;
uniform float u_sigma;
out float f_values[6];
void main() {{
    for (int k = 0; k < 6; ++k) f_values[k] = kernel_value(k, a_r, u_sigma);
    gl_Position = vec4(0.0);
}}
"""

# float32 transcendental functions on llvmpipe: a few ulps relative.
KERNEL_RELATIVE_TOLERANCE = 1e-5


def test_glsl_kernels_match_their_formulas(gl, tmp_path):
    """kernels.glsl against the textbook formulas (float64) and against the numpy twins in viewer/core/kernels.py."""
    (tmp_path / "kernel_test.vert").write_text(KERNEL_TEST_SHADER.format(kernels=shaders_dir() / "kernels.glsl"))
    program = build_program(gl, "kernel_test.vert", varyings=[f"f_values[{k}]" for k in range(6)], root=tmp_path)
    r = np.concatenate([[0.0, 1e-3, 0.5, 1.0, 2.5], np.linspace(0.01, 3.0, 57)]).astype(np.float32)
    sigma = 0.7
    program["u_sigma"].value = sigma
    buffer = gl.buffer(r.tobytes())
    out = gl.buffer(reserve=len(r) * 6 * 4)
    vao = gl.vertex_array(program, [(buffer, "f", "a_r")])
    from viewer.gpu.context import parking_framebuffer

    parking_framebuffer(gl).use()
    vao.transform(out, mode=__import__("moderngl").POINTS, vertices=len(r))
    got = np.frombuffer(out.read(), np.float32).reshape(len(r), 6)
    x = r.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        formulas = {
            "gaussian": np.exp(-x ** 2 / (2 * sigma ** 2)),
            "linear": x,
            "cubic": x ** 3,
            "thin_plate": np.where(x > 0, x ** 2 * np.log(np.where(x > 0, x, 1)), 0.0),
            "multiquadric": np.sqrt(x ** 2 + sigma ** 2),
            "inverse_multiquadric": 1 / np.sqrt(x ** 2 + sigma ** 2),
        }
    for name, k in ((name, kern.id) for name, kern in KERNELS.items()):
        scale = np.maximum(np.abs(formulas[name]), 1.0)
        np.testing.assert_allclose(got[:, k] / scale, formulas[name] / scale, atol=KERNEL_RELATIVE_TOLERANCE, err_msg=name)
        twin = kernels.kernel_value(name, r, np.float32(sigma))
        np.testing.assert_allclose(got[:, k] / scale, twin / scale, atol=KERNEL_RELATIVE_TOLERANCE, err_msg=name)
    for obj in (vao, out, buffer, program):
        obj.release()
