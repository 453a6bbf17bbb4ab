"""GPU readback on real rigs, through ``load_rig``: the bundled arm and face at every example pose, random poses,
other solvers (weighted PSD, Shepard, thin-plate with a linear tail), and the Khronos sample models at animation
frames and random morph weights. The oracle is ``Rig.deform_with_normals`` (``deform_cpu``)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from viewer import paths
from viewer.core.frame import ACTIVATION_WEIGHTED
from viewer.core.rig import load_rig
from viewer.core.wpsd import weighted_activations
from viewer.gpu.readback import deform_gpu_with_normals

pytestmark = pytest.mark.gl

READBACK_TOLERANCE = 1e-5  # of the bounding-box diagonal; float32, different summation order (as test_gpu_deform)
NORMAL_TOLERANCE = 1e-4
# Solved correctives can be large and cancel (weighted PSD on the arm has normal coefficients near 700 whose blend
# is ~0.02): any float32 evaluation of sum_k a_k C_k may then differ by about C * eps * sum_k |a_k C_k|, whoever
# computes it. That bound, with a factor 4 of slack, is added per vertex.
FLOAT32_EPS = float(np.finfo(np.float32).eps)
CANCELLATION_SLACK = 4.0

SAMPLES = sorted(p for p in (paths.assets_dir() / "samples").rglob("*") if p.suffix in (".glb", ".gltf"))


@functools.cache
def rig(path):
    return load_rig(path)


def cancellation_bound(static, frame, coefficients):
    """Per-vertex float32 rounding bound of the blend ``sum_k a_k C[v, k]``: ``(V, 1)``."""
    if coefficients is None or coefficients.shape[1] == 0:
        return np.zeros((static.vertex_count, 1))
    if frame.activation_mode == ACTIVATION_WEIGHTED:
        activations = weighted_activations(static.weighted, frame.activations)
    else:
        activations = np.broadcast_to(frame.activations, coefficients.shape[:2])
    magnitude = np.einsum("vk,vk->v", np.abs(activations), np.abs(coefficients).max(axis=2))
    return (CANCELLATION_SLACK * coefficients.shape[1] * FLOAT32_EPS * magnitude)[:, None]


def assert_gpu_matches(ctx, r, **request):
    positions, normals = deform_gpu_with_normals(r, ctx=ctx, **request)
    cpu_positions, cpu_normals = r.deform_with_normals(**request)
    static = r.static_inputs(request.get("mode"))
    frame = r.frame_inputs(**request)
    extent = cpu_positions.max(axis=0) - cpu_positions.min(axis=0) if len(cpu_positions) else np.ones(3)
    # Skin matrices here are rigid or near-rigid, so the rest-space bound carries over to world space.
    position_tolerance = READBACK_TOLERANCE * float(np.linalg.norm(extent)) + cancellation_bound(
        static, frame, static.coefficients)
    normal_tolerance = NORMAL_TOLERANCE + cancellation_bound(static, frame, static.normal_coefficients)
    assert np.all(np.abs(positions - cpu_positions) <= position_tolerance), np.abs(positions - cpu_positions).max()
    assert np.all(np.abs(normals - cpu_normals) <= normal_tolerance), np.abs(normals - cpu_normals).max()


def random_pose(r, rng):
    return {a.name: float(rng.uniform(a.min, a.max)) for a in r.pose_space.axes}


@pytest.mark.parametrize("name", ["arm", "face"])
def test_bundled_rig_at_every_example_and_random_poses(gl, name):
    r = rig(paths.bundled_rig(name))
    rng = np.random.default_rng(len(name))
    for example in r.example_names:
        assert_gpu_matches(gl, r, pose=r.example_pose(example), mode="psd")
    for _ in range(2):
        assert_gpu_matches(gl, r, pose=random_pose(r, rng), mode="psd")
    assert_gpu_matches(gl, r, pose=random_pose(r, rng), mode="ssd" if r.is_skinned else "blend")


@pytest.mark.parametrize("solver", [dict(weighted=True), dict(method="shepard"),
                                    dict(kernel="thin_plate", polynomial=1, sigma=1.0),
                                    dict(weighted=True, kernel="multiquadric", polynomial=0)],
                         ids=["weighted", "shepard", "thin_plate_linear", "weighted_multiquadric"])
def test_arm_with_other_solvers(gl, solver):
    r = rig(paths.bundled_rig("arm")).with_solver(**solver)
    rng = np.random.default_rng(7)
    assert_gpu_matches(gl, r, pose=r.example_pose(r.example_names[0]), mode="psd")
    assert_gpu_matches(gl, r, pose=random_pose(r, rng), mode="psd")


@pytest.mark.parametrize("path", SAMPLES, ids=[f"{p.parent.name}/{p.name}" for p in SAMPLES])
def test_sample_models_at_animation_frames_and_random_weights(gl, path):
    r = rig(path)
    rng = np.random.default_rng(3)
    for index, animation in enumerate(r.scene.animations[:2]):
        for t in np.linspace(0.0, animation.duration, 3):
            assert_gpu_matches(gl, r, animation=index, time=float(t))
    targets = len(r.geometry.targets)
    if targets:
        assert_gpu_matches(gl, r, mode="blend", weights=[float(w) for w in rng.uniform(0, 1, size=targets)])
    assert_gpu_matches(gl, r)
