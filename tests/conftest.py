"""The single GL context fixture, and synthetic meshes for the GPU tests.

``gl`` gives a headless EGL context (one per session); a test using it is skipped, with the reason printed, when
no context can be created. Every test starts from clean GL state and checks ``ctx.error == "GL_NO_ERROR"`` before
and after it runs.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import settings as hypothesis_settings

from viewer.core.frame import ACTIVATION_UNIFORM, FrameInputs, StaticInputs
from viewer.errors import GLBackendError

# CI must not fail at random: property tests run the same examples on every CI run (locally they stay random).
hypothesis_settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    hypothesis_settings.load_profile("ci")

_CONTEXT: dict = {}


def _session_context():
    if "ctx" not in _CONTEXT:
        try:
            from viewer.gpu.context import create_headless_context

            _CONTEXT["ctx"] = create_headless_context()
        except (GLBackendError, ImportError) as error:
            _CONTEXT["ctx"] = None
            _CONTEXT["reason"] = str(error)
    return _CONTEXT["ctx"], _CONTEXT.get("reason", "")


@pytest.fixture
def gl():
    """A moderngl context with no GL error pending and default state; skipped when EGL is unavailable."""
    ctx, reason = _session_context()
    if ctx is None:
        pytest.skip(f"no OpenGL context: {reason}")
    import moderngl

    from viewer.gpu.context import make_current

    make_current(ctx)  # a test that made and released its own context (psd render) left none current
    for _ in range(16):  # drain what an earlier failure left (sticky, docs/performance.md trap 5)
        if ctx.error == "GL_NO_ERROR":
            break
    ctx.enable_only(moderngl.NOTHING)
    ctx.scissor = None
    assert ctx.error == "GL_NO_ERROR"
    yield ctx
    error = ctx.error
    ctx.gc()
    assert error == "GL_NO_ERROR", f"test left GL error {error}"


def pytest_sessionfinish(session, exitstatus):
    ctx = _CONTEXT.get("ctx")
    if ctx is not None:
        ctx.release()


# ---- synthetic meshes ------------------------------------------------------------------------------------------
def tube(rings: int = 24, segments: int = 24, radius: float = 0.1, length: float = 1.0):
    """A capped-free cylinder along +X from 0 to ``length``: positions, unit normals, CCW-outward triangles.

    Returns
    -------
    positions (V, 3) float32, normals (V, 3) float32, indices (T, 3) uint32, with V = (rings + 1) * segments
    """
    x = np.linspace(0.0, length, rings + 1)
    a = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
    xx, aa = np.meshgrid(x, a, indexing="ij")
    normals = np.stack([np.zeros_like(aa), np.cos(aa), np.sin(aa)], axis=-1).reshape(-1, 3)
    positions = np.stack([xx, radius * np.cos(aa), radius * np.sin(aa)], axis=-1).reshape(-1, 3)
    tris = []
    for r in range(rings):
        for s in range(segments):
            i0, i1 = r * segments + s, r * segments + (s + 1) % segments
            j0, j1 = i0 + segments, i1 + segments
            tris += [(i0, i1, j1), (i0, j1, j0)]
    return positions.astype(np.float32), normals.astype(np.float32), np.asarray(tris, dtype=np.uint32)


def two_bone_weights(positions: np.ndarray, joint_x: float = 0.5, blend: float = 0.15):
    """Joints (V, 4) and weights (V, 4): bone 0 below ``joint_x``, bone 1 above, a smooth blend between."""
    t = np.clip((positions[:, 0] - (joint_x - blend)) / (2 * blend), 0.0, 1.0)
    t = t * t * (3 - 2 * t)
    joints = np.zeros((len(positions), 4), dtype=np.uint16)
    joints[:, 1] = 1
    weights = np.zeros((len(positions), 4), dtype=np.float32)
    weights[:, 0], weights[:, 1] = 1 - t, t
    return joints, weights


def random_bones(rng: np.random.Generator, count: int, *, spread: float = 0.3) -> np.ndarray:
    """(count, 4, 4) rigid transforms with random rotations and translations."""
    from scipy.spatial.transform import Rotation

    m = np.tile(np.eye(4), (count, 1, 1))
    m[:, :3, :3] = Rotation.random(count, random_state=rng.integers(1 << 31)).as_matrix()
    m[:, :3, 3] = rng.normal(scale=spread, size=(count, 3))
    return m


def random_static(rng: np.random.Generator, vertices: int, basis: int, *, joints: int = 6, influences: int = 4,
                  scale: float = 0.05, normal_deltas: bool = False) -> StaticInputs:
    """A random skinned point cloud with random triangles and random coefficients (magnitude ~``scale``)."""
    positions = rng.uniform(-1, 1, size=(vertices, 3)).astype(np.float32)
    normals = rng.normal(size=(vertices, 3))
    normals = (normals / np.linalg.norm(normals, axis=1, keepdims=True)).astype(np.float32)
    indices = rng.integers(0, vertices, size=(max(1, vertices // 2), 3)).astype(np.uint32)
    joint_ids = rng.integers(0, joints, size=(vertices, influences)).astype(np.uint16)
    weights = rng.random((vertices, influences)).astype(np.float32)
    weights[:, influences // 2:] *= rng.random((vertices, 1)) < 0.5  # some zero weights
    weights /= weights.sum(axis=1, keepdims=True)
    coefficients = (scale * rng.normal(size=(vertices, basis, 3))).astype(np.float32)
    normal_coefficients = (0.2 * rng.normal(size=(vertices, basis, 3))).astype(np.float32) if normal_deltas else None
    return StaticInputs(positions, normals, indices, joint_ids, weights, coefficients, normal_coefficients)


def random_frame(rng: np.random.Generator, static: StaticInputs, *, joints: int = 6) -> FrameInputs:
    from viewer.core.skinning import bone_texture_data

    basis = static.coefficients.shape[1]
    return FrameInputs(rng.normal(size=basis).astype(np.float32), ACTIVATION_UNIFORM,
                       bone_texture_data(random_bones(rng, joints)) if static.joints is not None else None,
                       np.eye(4, dtype=np.float32))
