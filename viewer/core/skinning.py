"""Linear blend skinning and rigid node transforms: the CPU twins of ``shaders/skinning.glsl``.

Conventions (CONVENTIONS.md): a bone matrix is ``S_j = World(joint_j) @ IBM_j`` for column vectors, uploaded as 4
RGBA32F texels, one per column (:func:`bone_texture_data`); the same float array fills the texture and feeds the
CPU twin (:func:`bone_matrix`). The skinning matrix of a vertex is blended once (:func:`blend_skin_matrix`) and
used for its position and its normal, on the CPU as in the shader.

Each function takes its GLSL twin's arguments first, in the same order, then what the GLSL reads from uniforms and
textures.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse


def safe_normalize(v) -> np.ndarray:
    """Unit rows; zero rows stay zero.  GLSL twin: ``safe_normalize`` in skinning.glsl."""
    v = np.asarray(v, dtype=np.float32)
    flat = v.reshape(-1, v.shape[-1])
    length = np.sqrt(np.einsum("vi,vi->v", flat, flat))
    with np.errstate(divide="ignore"):
        inverse = np.where(length > 0, np.float32(1) / length, np.float32(0)).astype(np.float32)
    return (flat * inverse[:, None]).reshape(v.shape)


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
    """The float array that fills the bone texture and that :func:`bone_matrix` reads back.

    One matrix is 4 RGBA texels, one per **column** (CONVENTIONS.md).

    Parameters
    ----------
    bone_matrices : (J, 4, 4)

    Returns
    -------
    (J * 4, 4) float32 — row ``4 j + c`` is column ``c`` of matrix ``j``.
    """
    return np.ascontiguousarray(np.asarray(bone_matrices, dtype=np.float32).transpose(0, 2, 1)).reshape(-1, 4)


def bone_matrix(joint, texels: np.ndarray) -> np.ndarray:
    """Bone matrix ``joint`` from its four column texels.  GLSL twin: ``bone_matrix`` in skinning.glsl.

    Parameters
    ----------
    joint : int or (...) int array
    texels : (J * 4, 4) float32 from :func:`bone_texture_data` (the ``u_bones`` texture)

    Returns
    -------
    (..., 4, 4) float32
    """
    bones = np.asarray(texels, dtype=np.float32).reshape(-1, 4, 4)
    return np.swapaxes(bones[np.asarray(joint)], -1, -2)


def influence_matrix(joints, weights, joint_count: int) -> scipy.sparse.csr_matrix:
    """The skin weights as a sparse ``(V, J)`` matrix (row v holds vertex v's weights at its joints' columns), so
    that the blended matrices of every vertex are one sparse product with the bone matrices. Indexed in int32 (what
    scipy keeps for these sizes anyway): int64 copies were 40 MB of fresh pages at 1M vertices, 0.1-0.2 s here."""
    joints = np.asarray(joints)
    index = np.int32 if max(joint_count, joints.size) < np.iinfo(np.int32).max else np.int64
    joints = joints.astype(index, copy=False)
    v, k = joints.shape
    return scipy.sparse.csr_matrix((np.asarray(weights, dtype=np.float32).ravel(), joints.ravel(),
                                    np.arange(0, v * k + 1, k, dtype=index)), shape=(v, joint_count))


def blend_skin_matrix(joints, weights, texels: np.ndarray, influences: scipy.sparse.csr_matrix | None = None
                      ) -> np.ndarray:
    """Per-vertex skinning matrix ``Σ_i w_i S_{j_i}`` over every influence, once per vertex.
    GLSL twin: ``blend_skin_matrix`` in skinning.glsl.

    Computed as one sparse product ``W @ S`` of the influence matrix (:func:`influence_matrix`, reusable across
    frames through ``influences``) with the bone matrices: the same sum as the shader's loop, in float32.

    Parameters
    ----------
    joints : (V, K) integer indices into the bone matrices
    weights : (V, K) float32
    texels : (J * 4, 4) float32 from :func:`bone_texture_data`

    Returns
    -------
    (V, 4, 4) float32
    """
    bones = bone_matrix(np.arange(len(np.asarray(texels)) // 4), texels).reshape(-1, 16)
    if influences is None:
        influences = influence_matrix(joints, weights, len(bones))
    if influences.shape[1] < len(bones):
        influences = scipy.sparse.csr_matrix((influences.data, influences.indices, influences.indptr),
                                             shape=(influences.shape[0], len(bones)))
    return np.asarray(influences @ np.ascontiguousarray(bones), dtype=np.float32).reshape(-1, 4, 4)


def skin_positions(positions, skin) -> np.ndarray:
    """Points by their blended skinning matrices, ``p' = M · [p, 1]``.  GLSL twin: ``skin_positions``.

    Parameters
    ----------
    positions : (V, 3) float32, rest positions (with the corrective already added)
    skin : (V, 4, 4) float32 from :func:`blend_skin_matrix`

    Returns
    -------
    (V, 3) float32
    """
    p = np.asarray(positions, dtype=np.float32)
    m = np.asarray(skin, dtype=np.float32)
    return (np.einsum("vij,vj->vi", m[:, :3, :3], p) + m[:, :3, 3]).astype(np.float32)


def skin_normals(normals, skin) -> np.ndarray:
    """Normals by the blended matrix's upper 3×3, then normalised (exact for rigid and uniformly scaled bones, as
    three.js does).  GLSL twin: ``skin_normals`` in skinning.glsl.

    Returns
    -------
    (V, 3) float32, unit length (zero vectors stay zero)
    """
    m = np.asarray(skin, dtype=np.float32)
    return safe_normalize(np.einsum("vij,vj->vi", m[:, :3, :3], np.asarray(normals, dtype=np.float32)))


def normal_matrix(model) -> np.ndarray:
    """The inverse transpose of a ``(4, 4)`` matrix's upper 3×3, up to a positive factor (normals are normalised
    after it), ``(3, 3) float32``: computed once per frame for an unskinned node (the shader's ``u_normal_matrix``),
    instead of per vertex.

    Computed as the cofactor matrix (columns ``b × c, c × a, a × b`` of the columns ``a, b, c``) times the sign of
    the determinant, which equals ``det · M⁻ᵀ`` and, unlike the inverse, exists for a singular matrix: a node scaled
    to zero along one axis (a flattened mesh) keeps the normals of its plane, one scaled to zero everywhere gets
    zero normals, instead of ``LinAlgError: Singular matrix``. Scaled to a largest entry of 1, so float32 holds it
    (a matrix that is not finite gives zeros: its points are not finite either, and refused)."""
    m = np.asarray(model, dtype=np.float64)[:3, :3]
    size = float(np.abs(m).max())
    if not np.isfinite(size) or size == 0.0:
        return np.zeros((3, 3), np.float32)
    a, b, c = (m / size).T
    cofactor = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=1)
    largest = float(np.abs(cofactor).max())
    if largest == 0.0:
        return np.zeros((3, 3), np.float32)
    return (cofactor * ((-1.0 if a @ cofactor[:, 0] < 0 else 1.0) / largest)).astype(np.float32)


def transform_points(model, positions) -> np.ndarray:
    """Points by one ``(4, 4)`` matrix (an unskinned mesh node's world matrix).  GLSL twin: ``transform_points``."""
    m = np.asarray(model, dtype=np.float64)
    return (np.asarray(positions, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]).astype(np.float32)


def transform_normals(normal_matrix, normals) -> np.ndarray:
    """Normals by a normal matrix (:func:`normal_matrix`), then normalised.  GLSL twin: ``transform_normals``."""
    m = np.asarray(normal_matrix, dtype=np.float64)
    return safe_normalize(np.asarray(normals, dtype=np.float64) @ m.T)
