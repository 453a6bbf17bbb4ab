"""The whole vertex program on the CPU: the twin of ``main`` of ``shaders/mesh.vert``.

The deformation of one vertex, CPU and GPU alike (CONVENTIONS.md)::

    rest ──► rest + pose_space_displacement (viewer.core.corrective) ──► skinning (viewer.core.skinning) ──► projection

The result is the reference the GPU readback is tested against, and the fallback when GL is missing.

Every vertex is independent, so large meshes are deformed in vertex ranges on the CPU's cores (numpy and scipy
release the GIL for these array operations), with BLAS held to one thread inside each range: OpenBLAS's own
threads busy-wait after a product and would otherwise take the second core from the skinning that follows
(docs/performance.md). The split does not change any vertex's arithmetic.
"""

from __future__ import annotations

import numpy as np

from viewer.core import parallel
from viewer.core.corrective import pose_space_displacement
from viewer.core.frame import ACTIVATION_WEIGHTED
from viewer.core.skinning import (
    blend_skin_matrix,
    influence_matrix,
    normal_matrix,
    skin_normals,
    skin_positions,
    transform_normals,
    transform_points,
)

#: Meshes below this many vertices are deformed on one thread (the threads' overhead would dominate).
PARALLEL_MIN_VERTICES = 32768
#: Larger meshes are deformed in ranges of at most this many vertices, shared out over the threads: each range's
#: temporaries (its blended skin matrices: 4 MiB) are reused from cache instead of 64 MiB of fresh pages per
#: thread for a 1M-vertex mesh (0.25 s instead of 0.34 s for its first deformation on two loaded cores;
#: docs/performance.md trap 9).
RANGE_VERTICES = 65536

def _rows(static, vertices):
    """The rows of ``vertices`` (a vertex range or an index array) and the vertices that have one."""
    if static.slots is None:
        return vertices, vertices
    slots = np.asarray(static.slots)
    if isinstance(vertices, slice):
        candidates = np.arange(static.vertex_count)[vertices]
        s = slots[vertices]
    else:
        candidates = np.asarray(vertices)
        s = slots[candidates]
    have = s >= 0
    rows = s[have]
    chosen = candidates[have]
    if len(rows) and rows[-1] - rows[0] == len(rows) - 1:  # rows follow vertex order: a contiguous range, a view
        rows = slice(int(rows[0]), int(rows[-1]) + 1)
    return chosen, rows


def corrective_displacement(static, frame, vertices=None):
    """The pose-space corrective of ``vertices`` (all when None; a slice or an index array) in rest space: what
    ``main`` of mesh.vert adds to each rest position before skinning (``slot = a_slot``, none for slot −1).

    Returns
    -------
    vertices : the vertices that have a row (a slice or an index array)
    position_delta, normal_delta : (n, 3) float32 (normal_delta None without normal coefficients)
    """
    weighted = static.weighted if frame.activation_mode == ACTIVATION_WEIGHTED else None
    chosen, rows = _rows(static, slice(None) if vertices is None else vertices)
    position_delta, normal_delta = pose_space_displacement(rows, frame.activations, static.coefficients,
                                                           static.normal_coefficients, weighted)
    return chosen, position_delta, normal_delta


def _joint_count(static, frame) -> int:
    """Columns of the skin-weight matrix: the bone texture's joints (or one past the largest joint a vertex names,
    found once per StaticInputs and kept on it)."""
    top = getattr(static, "_top_joint", None)
    if top is None:
        top = static._top_joint = int(np.max(static.joints, initial=0))
    return max(len(frame.bone_texels) // 4, top + 1)


def _deform_range(static, frame, a: int, b: int, out_p: np.ndarray, out_n: np.ndarray | None) -> None:
    """``main`` of mesh.vert for vertices ``a .. b - 1``, written into ``out_p`` / ``out_n`` (no normals when
    ``out_n`` is None)."""
    position = np.asarray(static.rest_positions[a:b], dtype=np.float32)
    normal = np.asarray(static.rest_normals[a:b], dtype=np.float32)
    if static.coefficients.shape[1] and len(static.coefficients):
        vertices, position_delta, normal_delta = corrective_displacement(static, frame, slice(a, b))
        if isinstance(vertices, slice):
            position = position + position_delta
            normal = normal + normal_delta if normal_delta is not None else normal
        elif len(vertices):
            local = vertices - a
            position = position.copy()
            position[local] += position_delta
            if normal_delta is not None:
                normal = normal.copy()
                normal[local] += normal_delta
    if static.joints is not None and frame.bone_texels is not None:
        # The range's own skin-weight matrix, made here from its rows (4x faster than slicing rows out of a whole
        # one, and no whole one: 36 MB of fresh pages at 1M vertices; docs/performance.md).
        joints, weights = static.joints[a:b], static.weights[a:b]
        skin = blend_skin_matrix(joints, weights, frame.bone_texels,
                                 influence_matrix(joints, weights, _joint_count(static, frame)))
        out_p[a:b] = skin_positions(position, skin)
        if out_n is not None:
            out_n[a:b] = skin_normals(normal, skin)
    else:
        out_p[a:b] = transform_points(frame.model_matrix, position)
        if out_n is not None:
            out_n[a:b] = transform_normals(normal_matrix(frame.model_matrix), normal)


def deform_cpu(static, frame, *, normals: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Deformed world positions and normals.  GLSL twin: ``main`` of ``shaders/mesh.vert``.

    Parameters
    ----------
    static : viewer.core.frame.StaticInputs
    frame : viewer.core.frame.FrameInputs
    normals : False: positions only (``psd pose``), the normals None

    Returns
    -------
    positions : (V, 3) float32 world space
    normals : (V, 3) float32 world space, unit (None with ``normals=False``)
    """
    v = static.vertex_count
    out_p = np.empty((v, 3), np.float32)
    out_n = np.empty((v, 3), np.float32) if normals else None
    workers = parallel.workers() if v >= PARALLEL_MIN_VERTICES else 1
    if workers == 1:
        _deform_range(static, frame, 0, v, out_p, out_n)
        return out_p, out_n
    ranges = parallel.split(v, max(workers, -(-v // RANGE_VERTICES)))
    if static.joints is not None and frame.bone_texels is not None:
        _joint_count(static, frame)  # found once, before the threads
    with parallel.one_blas_thread():
        list(parallel.pool().map(lambda ab: _deform_range(static, frame, ab[0], ab[1], out_p, out_n), ranges))
    return out_p, out_n
