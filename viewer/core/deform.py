"""Per-vertex deformation: the CPU twins of ``shaders/deform.glsl``.

Every function here has a GLSL function of the same name and argument order; the order of operations is the same,
so the CPU result is the reference the GPU readback is tested against (and the fallback when GL is missing).

The deformation of one vertex, CPU and GPU alike::

    rest ──► rest + pose_space_displacement ──► skin (linear blend skinning) ──► projection

Pose-space displacement has one form for every method (RBF, weighted RBF, Shepard, plain shape interpolation)::

    d_v = Σ_k  a_k · C[v, k]          C : (V, K, 3) coefficients, vertex-major
                                        a : (K,) activations (pose-only methods) or (V, K) (weighted PSD)

- RBF PSD: ``C`` = solved RBF weights (and polynomial-tail coefficients); ``a`` = kernel values ψ(‖x − x_k‖) and the
  polynomial basis ``[1, u_1, ..., u_A]``, computed once per frame on the CPU.
- Shepard: ``C`` = the example displacements; ``a`` = normalised inverse-distance weights.
- Shape interpolation: ``C`` = morph target deltas; ``a`` = the user's weights.
- Weighted PSD: ``a`` differs per vertex (``viewer.core.wpsd.weighted_activations``), computed in the shader.
"""

from __future__ import annotations

import numpy as np


def pose_space_displacement(coefficients: np.ndarray, activations: np.ndarray) -> np.ndarray:
    """Blend per-vertex coefficients by activations.  GLSL twin: ``pose_space_displacement`` in deform.glsl.

    Parameters
    ----------
    coefficients : (V, K, 3) float32
    activations : (K,) or (V, K) float

    Returns
    -------
    (V, 3) float32
    """
    coefficients = np.asarray(coefficients)
    activations = np.asarray(activations, dtype=np.float32)
    if activations.ndim == 1:
        # One GEMM over the vertex-major block without copying it: (V, 3K) @ (3K, 3), where the right factor is
        # a ⊗ I₃ (row 3k + c has a_k in column c). Runs at the memory-bandwidth floor (benchmarks/bench_deform.py).
        v, k, _ = coefficients.shape
        expanded = np.kron(activations[:, None], np.eye(3, dtype=np.float32))
        return np.asarray(coefficients.reshape(v, 3 * k) @ expanded, dtype=np.float32)
    return np.einsum("vk,vkc->vc", activations, coefficients).astype(np.float32)


def skin_matrices(joint_world: np.ndarray, inverse_bind: np.ndarray) -> np.ndarray:
    """Bone matrices ``S_j = World(joint_j) @ IBM_j``.

    Parameters
    ----------
    joint_world : (J, 4, 4) float64
    inverse_bind : (J, 4, 4) float64

    Returns
    -------
    (J, 4, 4) float64
    """
    return np.matmul(joint_world, inverse_bind)


def bone_texture_data(bone_matrices: np.ndarray) -> np.ndarray:
    """The float array that fills the bone texture and that :func:`skin_positions` reads back.

    One matrix is 4 RGBA texels, one per **column** (CONVENTIONS.md).

    Parameters
    ----------
    bone_matrices : (J, 4, 4)

    Returns
    -------
    (J * 4, 4) float32 — row ``4 j + c`` is column ``c`` of matrix ``j``.
    """
    return np.ascontiguousarray(np.asarray(bone_matrices, dtype=np.float32).transpose(0, 2, 1)).reshape(-1, 4)


def bone_matrices_from_texture(texels: np.ndarray) -> np.ndarray:
    """Inverse of :func:`bone_texture_data`: ``(J * 4, 4)`` texels to ``(J, 4, 4)`` matrices.

    GLSL twin: ``bone_matrix`` in deform.glsl (``mat4(c0, c1, c2, c3)`` from four ``texelFetch``).
    """
    return np.asarray(texels, dtype=np.float32).reshape(-1, 4, 4).transpose(0, 2, 1)


def blend_skin_matrix(joints: np.ndarray, weights: np.ndarray, texels: np.ndarray) -> np.ndarray:
    """Per-vertex skinning matrix ``Σ_i w_i S_{j_i}``.  GLSL twin: ``blend_skin_matrix`` in deform.glsl.

    Parameters
    ----------
    joints : (V, K) integer indices into the bone matrices
    weights : (V, K) float32
    texels : (J * 4, 4) float32 from :func:`bone_texture_data`

    Returns
    -------
    (V, 4, 4) float32
    """
    bones = bone_matrices_from_texture(texels)
    weights = np.asarray(weights, dtype=np.float32)
    out = np.zeros((len(joints), 4, 4), dtype=np.float32)
    for i in range(joints.shape[1]):
        out += weights[:, i, None, None] * bones[joints[:, i]]
    return out


def skin_positions(positions: np.ndarray, joints: np.ndarray, weights: np.ndarray, texels: np.ndarray) -> np.ndarray:
    """Linear blend skinning of points.  GLSL twin: ``skin_positions`` in deform.glsl.

    ``p' = (Σ_i w_i S_{j_i}) · [p, 1]``

    Parameters
    ----------
    positions : (V, 3) float32, rest positions (with corrective already added)
    joints, weights : (V, K)
    texels : (J * 4, 4) float32 bone texture data

    Returns
    -------
    (V, 3) float32
    """
    m = blend_skin_matrix(joints, weights, texels)
    p = np.asarray(positions, dtype=np.float32)
    return (np.einsum("vij,vj->vi", m[:, :3, :3], p) + m[:, :3, 3]).astype(np.float32)


def skin_normals(normals: np.ndarray, joints: np.ndarray, weights: np.ndarray, texels: np.ndarray) -> np.ndarray:
    """Skin normals with the blended matrix's upper 3×3, then normalise.  GLSL twin: ``skin_normals``.

    Like three.js, the upper 3×3 is used directly (exact for rigid and uniformly scaled bones).

    Returns
    -------
    (V, 3) float32, unit length (zero vectors stay zero)
    """
    m = blend_skin_matrix(joints, weights, texels)
    n = np.einsum("vij,vj->vi", m[:, :3, :3], np.asarray(normals, dtype=np.float32))
    return safe_normalize(n)


def safe_normalize(vectors: np.ndarray) -> np.ndarray:
    """Unit rows; zero rows stay zero.  GLSL twin: ``safe_normalize``."""
    vectors = np.asarray(vectors, dtype=np.float32)
    length = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return np.where(length > 0, vectors / np.where(length > 0, length, 1), 0).astype(np.float32)


def transform_points(matrix: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Apply one ``(4, 4)`` matrix to ``(V, 3)`` points (an unskinned mesh node's world matrix)."""
    m = np.asarray(matrix, dtype=np.float64)
    return (np.asarray(positions, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]).astype(np.float32)


def transform_normals(matrix: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Apply the inverse transpose of a ``(4, 4)`` matrix's upper 3×3 to normals, then normalise."""
    m = np.linalg.inv(np.asarray(matrix, dtype=np.float64)[:3, :3]).T
    return safe_normalize(np.asarray(normals, dtype=np.float64) @ m.T)


def deform_cpu(static, frame) -> tuple[np.ndarray, np.ndarray]:
    """The whole vertex program on the CPU: the reference the GPU readback is compared with.

    GLSL twin: ``main`` of ``shaders/mesh.vert`` (and the transform-feedback program).

    Parameters
    ----------
    static : viewer.core.frame.StaticInputs
    frame : viewer.core.frame.FrameInputs

    Returns
    -------
    positions : (V, 3) float32 world space
    normals : (V, 3) float32 world space, unit
    """
    from viewer.core.frame import ACTIVATION_WEIGHTED

    rest = np.asarray(static.rest_positions, dtype=np.float32)
    normals = np.asarray(static.rest_normals, dtype=np.float32)
    if static.coefficients.shape[1]:
        if frame.activation_mode == ACTIVATION_WEIGHTED:
            from viewer.core.wpsd import weighted_activations

            activations = weighted_activations(static.weighted, frame.activations)
        else:
            activations = frame.activations
        rest = rest + pose_space_displacement(static.coefficients, activations)
        if static.normal_coefficients is not None:
            normals = normals + pose_space_displacement(static.normal_coefficients, activations)
    if static.joints is not None and frame.bone_texels is not None:
        return (skin_positions(rest, static.joints, static.weights, frame.bone_texels),
                skin_normals(normals, static.joints, static.weights, frame.bone_texels))
    return transform_points(frame.model_matrix, rest), transform_normals(frame.model_matrix, normals)
