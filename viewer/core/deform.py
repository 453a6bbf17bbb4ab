"""The whole vertex program on the CPU: the twin of ``main`` of ``shaders/mesh.vert``.

The deformation of one vertex, CPU and GPU alike (CONVENTIONS.md)::

    rest ──► rest + pose_space_displacement (viewer.core.corrective) ──► skinning (viewer.core.skinning) ──► projection

The result is the reference the GPU readback is tested against, and the fallback when GL is missing.
"""

from __future__ import annotations

import numpy as np

from viewer.core.corrective import pose_space_displacement
from viewer.core.frame import ACTIVATION_WEIGHTED
from viewer.core.skinning import (
    blend_skin_matrix,
    normal_matrix,
    skin_normals,
    skin_positions,
    transform_normals,
    transform_points,
)


def corrective_displacement(static, frame, vertices=None):
    """The pose-space corrective of ``vertices`` (all when None) in rest space: what ``main`` of mesh.vert adds to
    each rest position before skinning (``slot = a_slot``, no corrective for slot −1).

    Returns
    -------
    vertices : the vertices that have a row (an index array, or a slice for all)
    position_delta, normal_delta : (n, 3) float32 (normal_delta None without normal coefficients)
    """
    weighted = static.weighted if frame.activation_mode == ACTIVATION_WEIGHTED else None
    if static.slots is None:
        chosen = slice(None) if vertices is None else np.asarray(vertices)
        slot = chosen
    else:
        candidates = np.arange(static.vertex_count) if vertices is None else np.asarray(vertices)
        slot = np.asarray(static.slots)[candidates]
        chosen = candidates[slot >= 0]
        slot = slot[slot >= 0]
    position_delta, normal_delta = pose_space_displacement(slot, frame.activations, static.coefficients,
                                                           static.normal_coefficients, weighted)
    return chosen, position_delta, normal_delta


def deform_cpu(static, frame) -> tuple[np.ndarray, np.ndarray]:
    """Deformed world positions and normals.  GLSL twin: ``main`` of ``shaders/mesh.vert``.

    Parameters
    ----------
    static : viewer.core.frame.StaticInputs
    frame : viewer.core.frame.FrameInputs

    Returns
    -------
    positions : (V, 3) float32 world space
    normals : (V, 3) float32 world space, unit
    """
    position = np.asarray(static.rest_positions, dtype=np.float32)
    normal = np.asarray(static.rest_normals, dtype=np.float32)
    if static.coefficients.shape[1] and len(static.coefficients):
        vertices, position_delta, normal_delta = corrective_displacement(static, frame)
        position = position.copy()
        position[vertices] += position_delta
        if normal_delta is not None:
            normal = normal.copy()
            normal[vertices] += normal_delta
    if static.joints is not None and frame.bone_texels is not None:
        skin = blend_skin_matrix(static.joints, static.weights, frame.bone_texels)
        return skin_positions(position, skin), skin_normals(normal, skin)
    return (transform_points(frame.model_matrix, position),
            transform_normals(normal_matrix(frame.model_matrix), normal))
