"""The whole vertex program on the CPU: the twin of ``main`` of ``shaders/mesh.vert``.

The deformation of one vertex, CPU and GPU alike (CONVENTIONS.md)::

    rest ──► rest + pose_space_displacement (viewer.core.corrective) ──► skinning (viewer.core.skinning) ──► projection

The result is the reference the GPU readback is tested against, and the fallback when GL is missing.
"""

from __future__ import annotations

import numpy as np

from viewer.core.corrective import ALL_VERTICES, pose_space_displacement
from viewer.core.frame import ACTIVATION_WEIGHTED
from viewer.core.skinning import (
    blend_skin_matrix,
    normal_matrix,
    skin_normals,
    skin_positions,
    transform_normals,
    transform_points,
)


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
    if static.coefficients.shape[1]:
        weighted = static.weighted if frame.activation_mode == ACTIVATION_WEIGHTED else None
        position_delta, normal_delta = pose_space_displacement(ALL_VERTICES, frame.activations, static.coefficients,
                                                               static.normal_coefficients, weighted)
        position = position + position_delta
        if normal_delta is not None:
            normal = normal + normal_delta
    if static.joints is not None and frame.bone_texels is not None:
        skin = blend_skin_matrix(static.joints, static.weights, frame.bone_texels)
        return skin_positions(position, skin), skin_normals(normal, skin)
    return (transform_points(frame.model_matrix, position),
            transform_normals(normal_matrix(frame.model_matrix), normal))
