"""The pose-space corrective in rest space: the CPU twins of ``shaders/corrective.glsl``.

Pose-space displacement has one form for every method (RBF, weighted RBF, Shepard, plain shape interpolation)::

    d_v = Σ_k  a_k · C[v, k]          C : (V, K, 3) coefficients, vertex-major
                                        a : (K,) activations (pose-only methods) or (V, K) (weighted PSD)

- RBF PSD, Lagrange (cardinal) form: ``C`` = the examples' own deltas (the morph targets); ``a`` = the cardinal
  weights ℓ(x) of the examples, ``Ψ⁻¹``-weighted kernel values, computed once per frame on the CPU in float64
  (``viewer.core.solve.cardinal_weights``).
- Shepard: ``C`` = the example deltas too; ``a`` = normalised inverse-distance weights.
- Shape interpolation: ``C`` = morph target deltas; ``a`` = the user's weights.
- Weighted PSD: ``a`` differs per vertex (:func:`weighted_activations`), computed in the shader from the pose.

Each function takes its GLSL twin's arguments first, in the same order, then what the GLSL reads from uniforms and
textures; ``out`` parameters are returned. Coefficients are *rows* (``viewer.core.frame``): ``slot`` selects them
(a vertex's row, or every row), and float16 rows are blended in float32, as the GPU's half-float fetch does.
"""

from __future__ import annotations

import numpy as np

from viewer.core.kernels import KERNELS
from viewer.core.texels import activation_groups

#: ``slot`` argument meaning every row (numpy's ``[:]``).
ALL_VERTICES = slice(None)
#: Rows blended per step when the coefficients are float16 (converted to float32 a chunk at a time).
HALF_CHUNK = 65536


def _basis_count(params) -> int:
    n, a = np.shape(params.centers)
    return n + (1 if params.polynomial >= 0 else 0) + (a if params.polynomial == 1 else 0)


def pose_offsets(params, u) -> np.ndarray:
    """``D[k, a] = M[k, a] (u_a − c_ka)²``: what each example's kernel distance needs of the pose, the same at every
    vertex, so found once per frame (the shader's ``u_offsets``, laid out by ``MeshRenderer.update``); then
    ``r_vk² = Σ_a W[v, a] D[k, a]``. In float32, the shader's precision; the mask is 0 or 1, so ``W (M d²)`` is the
    same product as the ``(W M) d²`` the shader computed per vertex before.

    Returns
    -------
    (N, A) float32
    """
    u = np.asarray(u, dtype=np.float32).reshape(-1)
    d = u[None, :] - np.asarray(params.centers, dtype=np.float32)
    d2 = d * d
    return d2 if params.masks is None else d2 * params.mask()


def weighted_activation(axis_weights, k: int, params, u) -> np.ndarray:
    """Basis function ``k`` of weighted PSD at vertices with these axis weights.  GLSL twin: ``weighted_activation``.

    ``ψ(r_v; σ_k)`` with ``r_v² = Σ_a M[k, a] W[v, a] (u_a − c_ka)²`` for ``k < N`` (``M`` the basis function's
    axis mask: its driver's axes); then the polynomial basis ``1``, ``u_1 .. u_A`` (only for ``params.polynomial``
    ≥ 0 and 1); 0 past the last basis function (the shader's padding).

    Parameters
    ----------
    axis_weights : (V, A) float32
    k : int
    params : viewer.core.frame.WeightedParams (its centres and masks make the shader's ``u_offsets``
        (:func:`pose_offsets`); ``u_sigmas``, KERNEL, POLYNOMIAL)
    u : (A,) float, the normalised pose (``u_pose``)

    Returns
    -------
    (V,) float32
    """
    w = np.asarray(axis_weights, dtype=np.float32)
    u = np.asarray(u, dtype=np.float32).reshape(-1)
    n, a_dims = np.shape(params.centers)
    if k < n:
        return KERNELS[params.kernel](np.sqrt(w @ pose_offsets(params, u)[k]), params.sigmas()[k]).astype(np.float32)
    if params.polynomial >= 0 and k == n:
        return np.ones(len(w), np.float32)
    a = k - n - 1
    if params.polynomial == 1 and 0 <= a < a_dims:
        return np.full(len(w), u[a], np.float32)
    return np.zeros(len(w), np.float32)


def weighted_activations(axis_weights, group: int, params, u) -> np.ndarray:
    """Basis functions ``4 group .. 4 group + 3`` at each vertex.  GLSL twin: ``weighted_activations``.

    The kernel values of a group are computed together (one ``(V, A) @ (A, 4)`` product), the same sums as
    :func:`weighted_activation`.

    Returns
    -------
    (V, 4) float32
    """
    w = np.asarray(axis_weights, dtype=np.float32)
    u = np.asarray(u, dtype=np.float32).reshape(-1)
    n = len(params.centers)
    ks = range(4 * group, 4 * group + 4)
    out = np.empty((len(w), 4), np.float32)
    kernel_ks = [k for k in ks if k < n]
    if kernel_ks:
        r = np.sqrt(w @ pose_offsets(params, u)[kernel_ks].T)  # (V, k)
        out[:, :len(kernel_ks)] = KERNELS[params.kernel](r, params.sigmas()[kernel_ks]).astype(np.float32)
    for i, k in enumerate(ks):
        if k >= n:  # polynomial basis and padding
            out[:, i] = weighted_activation(w, k, params, u)
    return out


def blend_group(a, t0, t1, t2) -> np.ndarray:
    """``Σ_j a_j C_j`` over 4 coefficients packed in 3 texels.  GLSL twin: ``blend_group`` in corrective.glsl.

    Parameters
    ----------
    a : (..., 4) activations
    t0, t1, t2 : (..., 4) the texels holding the 12 floats of 4 coefficients ``C_0 .. C_3``

    Returns
    -------
    (..., 3) float32
    """
    a, t0, t1, t2 = (np.asarray(x, dtype=np.float32) for x in (a, t0, t1, t2))
    c1 = np.concatenate([t0[..., 3:], t1[..., :2]], axis=-1)
    c2 = np.concatenate([t1[..., 2:], t2[..., :1]], axis=-1)
    return (a[..., 0:1] * t0[..., :3] + a[..., 1:2] * c1 + a[..., 2:3] * c2 + a[..., 3:4] * t2[..., 1:]).astype(
        np.float32)


def _blend(coefficients: np.ndarray, activations: np.ndarray) -> np.ndarray:
    """``Σ_k a_k C[v, k]`` for pose-only activations: one GEMM over the vertex-major block without copying it,
    ``(V, 3K) @ (3K, 3)`` with the right factor ``a ⊗ I₃`` (the memory-bandwidth floor, docs/performance.md).
    Zero activations are skipped (their columns are not read), as the shader skips zero groups."""
    v, k, _ = coefficients.shape
    active = np.flatnonzero(activations)
    if len(active) < k // 2:  # Shepard at an example, blend shapes: read only the shapes that act
        out = np.zeros((v, 3), np.float32)
        for j in active:
            out += np.float32(activations[j]) * coefficients[:, j].astype(np.float32)
        return out
    shapes = coefficients.transpose(1, 0, 2)  # (K, V, 3)
    if coefficients.dtype == np.float32 and k and shapes[0].flags.c_contiguous and not coefficients.flags.c_contiguous:
        # Rows that are a view of target-major deltas (the file's layout): one GEMV a @ D over (K, 3V), reading
        # every delta once, with no transposed copy.
        flat = np.lib.stride_tricks.as_strided(shapes, shape=(k, 3 * v), strides=(shapes.strides[0], 4),
                                               writeable=False)
        return np.asarray(activations @ flat, dtype=np.float32).reshape(v, 3)
    expanded = np.kron(activations[:, None], np.eye(3, dtype=np.float32))
    flat = coefficients.reshape(v, 3 * k)
    if flat.dtype == np.float32:
        return np.asarray(flat @ expanded, dtype=np.float32)
    out = np.empty((v, 3), np.float32)
    for r0 in range(0, v, HALF_CHUNK):
        out[r0:r0 + HALF_CHUNK] = flat[r0:r0 + HALF_CHUNK].astype(np.float32) @ expanded
    return out


def pose_space_displacement(slot, activations, coefficients, normal_coefficients=None, weighted=None):
    """``d_v = Σ_k a_k C[slot, k]`` and the normal deltas with the same activations.
    GLSL twin: ``pose_space_displacement`` in corrective.glsl.

    Parameters
    ----------
    slot : int array or slice, the rows to blend (a vertex's row; :data:`ALL_VERTICES` for every row)
    activations : (C,) float, the frame's activations (``u_activations``); for weighted PSD the normalised pose
        ``u`` (``u_pose``)
    coefficients : (S, C, 3) float32 or float16 rows
    normal_coefficients : (S, C, 3), optional
    weighted : viewer.core.frame.WeightedParams, optional; given for weighted PSD (``WEIGHTED``), its axis weights
        per row

    Returns
    -------
    position_delta : (n, 3) float32
    normal_delta : (n, 3) float32, or None without normal coefficients
    """
    full = isinstance(slot, slice) and slot == ALL_VERTICES
    coefficients = np.asarray(coefficients) if full else np.asarray(coefficients)[slot]
    ncoeff = None if normal_coefficients is None else (
        np.asarray(normal_coefficients) if full else np.asarray(normal_coefficients)[slot])
    c = coefficients.shape[1]
    if weighted is None:
        a = np.asarray(activations, dtype=np.float32)
        return _blend(coefficients, a), (None if ncoeff is None else _blend(ncoeff, a))
    axis_weights = np.asarray(weighted.axis_weights)[slot]
    position = np.zeros((len(coefficients), 3), np.float32)
    normal = None if ncoeff is None else np.zeros((len(coefficients), 3), np.float32)
    for g in range(activation_groups(c)):  # the shader's loop over vec4 groups of basis functions
        a = weighted_activations(axis_weights, g, weighted, activations)[:, :max(0, min(4, c - 4 * g))]
        position += np.einsum("vk,vkc->vc", a, coefficients[:, 4 * g:4 * g + 4].astype(np.float32))
        if normal is not None:
            normal += np.einsum("vk,vkc->vc", a, ncoeff[:, 4 * g:4 * g + 4].astype(np.float32))
    return position, normal


def all_weighted_activations(params, u) -> np.ndarray:
    """Every basis function of weighted PSD at every vertex, ``(V, C) float32`` (the groups of
    :func:`weighted_activations` side by side, the padding dropped): for plots and the heat-map scale."""
    c = _basis_count(params)
    w = np.asarray(params.axis_weights, dtype=np.float32)
    groups = [weighted_activations(w, g, params, u) for g in range(activation_groups(c))]
    return np.concatenate(groups, axis=1)[:, :c] if groups else np.zeros((len(w), 0), np.float32)
