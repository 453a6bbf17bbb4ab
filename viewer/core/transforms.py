"""Quaternions, rotation matrices, TRS matrices and swing–twist decomposition.

Conventions (CONVENTIONS.md): quaternions are ``[x, y, z, w]``; matrices act on **column vectors**
(``p' = M @ p``, translation in ``M[:3, 3]``); rotations are right-handed; angles are radians.

Every function accepts a single value or a batch: quaternion arguments are ``(..., 4)``, vectors ``(..., 3)``,
matrices ``(..., 3, 3)`` or ``(..., 4, 4)``; leading dimensions broadcast. Results are float64.
"""

from __future__ import annotations

import numpy as np

# Below this |q|, a quaternion is treated as zero (normalising it would amplify rounding noise to a random rotation).
QUAT_ZERO_NORM = 1e-12
# When cos(angle between keys) exceeds this, slerp falls back to normalised lerp: sin(θ) ≈ θ loses precision
# below θ ≈ 1e-4 rad (1 − cos θ ≈ 5e-9) and the two formulas agree there to ~1e-12.
SLERP_LERP_THRESHOLD = 1.0 - 5e-9

IDENTITY_QUAT = np.array([0.0, 0.0, 0.0, 1.0])
# decompose_matrix: normalised columns whose determinant is this small span no rotation (identity instead).
ROTATION_DETERMINANT_MIN = 1e-6


def _as_float(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64)


def _components(a: np.ndarray) -> tuple[np.ndarray, ...]:
    """The last axis's entries, as views (what ``np.moveaxis(a, -1, 0)`` unpacks to, without its axis checks: a
    bake calls the quaternion functions some 100,000 times on single quaternions)."""
    return tuple(a[..., i] for i in range(a.shape[-1]))


def _stack_last(parts) -> np.ndarray:
    """``np.stack(parts, axis=-1)``; for scalars, the same array made directly."""
    if np.ndim(parts[0]) == 0:
        return np.array(parts, dtype=np.float64)
    return np.stack(parts, axis=-1)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b``: the rotation that applies ``b`` first, then ``a``.

    Parameters
    ----------
    a, b : (..., 4) float, xyzw

    Returns
    -------
    (..., 4) float64
    """
    a, b = _as_float(a), _as_float(b)
    ax, ay, az, aw = _components(a)
    bx, by, bz, bw = _components(b)
    return _stack_last([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate ``[-x, -y, -z, w]`` (the inverse of a unit quaternion).

    Parameters
    ----------
    q : (..., 4) float

    Returns
    -------
    (..., 4) float64
    """
    q = _as_float(q)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions; a (near-)zero quaternion becomes the identity ``[0, 0, 0, 1]``.

    Parameters
    ----------
    q : (..., 4) float

    Returns
    -------
    (..., 4) float64
    """
    q = _as_float(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    ok = n > QUAT_ZERO_NORM
    return np.where(ok, q / np.where(ok, n, 1.0), IDENTITY_QUAT)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (normalised first).

    Parameters
    ----------
    q : (..., 4) float, xyzw

    Returns
    -------
    (..., 3, 3) float64, for column vectors
    """
    x, y, z, w = _components(quat_normalize(q))
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    rows = [
        [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)],
        [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)],
        [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation matrix, by ``scipy.spatial.transform.Rotation`` (also the tests' oracle).

    Parameters
    ----------
    m : (..., 3, 3) or (..., 4, 4) float, a rotation (the upper 3×3 is used)

    Returns
    -------
    (..., 4) float64, unit, xyzw, ``w >= 0``
    """
    # (imported here: importing scipy.spatial costs 0.2-0.4 s, which every psd command paid at start-up)
    from scipy.spatial.transform import Rotation

    m = _as_float(m)[..., :3, :3]
    shape = m.shape[:-2]
    q = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat().reshape(shape + (4,))
    return np.where(q[..., 3:] < 0, -q, q)


def quat_from_axis_angle(axis: np.ndarray, angle) -> np.ndarray:
    """Rotation by ``angle`` radians about ``axis`` (right-handed; the axis is normalised).

    Parameters
    ----------
    axis : (..., 3) float, nonzero
    angle : float or (...,) float, radians

    Returns
    -------
    (..., 4) float64
    """
    axis = _as_float(axis)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = 0.5 * _as_float(angle)[..., None]
    return np.concatenate([axis * np.sin(half), np.cos(half)], axis=-1)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors by quaternions.

    Parameters
    ----------
    q : (..., 4) float
    v : (..., 3) float

    Returns
    -------
    (..., 3) float64
    """
    return np.einsum("...ij,...j->...i", quat_to_matrix(q), _as_float(v))


def slerp(q0: np.ndarray, q1: np.ndarray, t) -> np.ndarray:
    """Shortest-path spherical linear interpolation.

    ``q1`` is negated when ``q0 · q1 < 0`` so the path is the short one (glTF spec). ``t = 0`` gives ``q0``;
    ``t = 1`` gives ``±q1`` (the same rotation).

    Parameters
    ----------
    q0, q1 : (..., 4) float, unit
    t : float or (...,) float in [0, 1]

    Returns
    -------
    (..., 4) float64, unit
    """
    q0, q1 = _as_float(q0), _as_float(q1)
    t = _as_float(t)[..., None]
    d = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.minimum(np.abs(d), 1.0)
    near = d > SLERP_LERP_THRESHOLD
    theta = np.arccos(d)
    sin_theta = np.where(near, 1.0, np.sin(theta))
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / sin_theta)
    w1 = np.where(near, t, np.sin(t * theta) / sin_theta)
    return quat_normalize(w0 * q0 + w1 * q1)


def trs_matrix(translation: np.ndarray, rotation: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Local matrix ``T @ R @ S`` (glTF node order).

    Parameters
    ----------
    translation : (..., 3) float
    rotation : (..., 4) float, xyzw
    scale : (..., 3) float

    Returns
    -------
    (..., 4, 4) float64, for column vectors
    """
    t, s = _as_float(translation), _as_float(scale)
    r = quat_to_matrix(rotation)
    shape = np.broadcast_shapes(t.shape[:-1], r.shape[:-2], s.shape[:-1])
    m = np.zeros(shape + (4, 4))
    m[..., :3, :3] = r * s[..., None, :]  # R @ diag(s): scale column c by s_c
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def decompose_matrix(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split an affine ``T @ R @ S`` matrix into translation, rotation and scale.

    Scale is the length of each column of the upper 3×3; a negative determinant (mirroring) is given to the
    x scale. The matrix is assumed to be TRS: shear, if present, is not separated out (the rotation is then
    the normalised columns, re-orthogonalised by scipy's nearest rotation). A zero scale, or normalised columns
    that are (nearly) dependent, leave no rotation to recover: the rotation is then the identity.

    Parameters
    ----------
    m : (..., 4, 4) float, for column vectors

    Returns
    -------
    translation : (..., 3) float64
    rotation : (..., 4) float64, xyzw, unit
    scale : (..., 3) float64
    """
    m = _as_float(m)
    t = m[..., :3, 3].copy()
    a = m[..., :3, :3]
    s = np.linalg.norm(a, axis=-2)  # column lengths
    mirror = np.linalg.det(a) < 0
    s[..., 0] = np.where(mirror, -s[..., 0], s[..., 0])
    safe = np.where(np.abs(s) > 0, s, 1.0)
    r = a / safe[..., None, :]
    # No rotation to recover from a zero scale, or from columns that are not independent (a degenerate or sheared
    # flat matrix): the identity, as for a zero scale.
    degenerate = np.any(s == 0, axis=-1, keepdims=True) | (np.linalg.det(r) <= ROTATION_DETERMINANT_MIN)[..., None]
    r = np.where(degenerate[..., None], np.eye(3), r)
    return t, np.where(degenerate, IDENTITY_QUAT, matrix_to_quat(r)), s


def swing_twist(q: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Decompose ``q = swing ⊗ twist`` with ``twist`` a rotation about ``axis`` and ``swing`` about an axis ⊥ ``axis``.

    The twist is the normalised projection of ``q`` onto the rotations about ``axis``: ``[(v · a) a, w]``.
    When that projection vanishes (a 180° swing, where the twist is undefined) the twist is the identity.

    Parameters
    ----------
    q : (..., 4) float, unit, xyzw
    axis : (..., 3) float, nonzero (normalised here)

    Returns
    -------
    swing : (..., 4) float64
    twist : (..., 4) float64
    """
    q = _as_float(q)
    a = _as_float(axis)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    proj = np.sum(q[..., :3] * a, axis=-1, keepdims=True)
    twist = quat_normalize(np.concatenate([proj * a, q[..., 3:]], axis=-1))
    swing = quat_multiply(q, quat_conjugate(twist))
    return swing, twist


def twist_angle(q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed twist angle of ``q`` about ``axis``, in radians in ``(-π, π]``.

    Consistent with :func:`quat_from_axis_angle`: ``twist_angle(quat_from_axis_angle(a, θ), a) == θ`` for
    ``θ ∈ (-π, π]``, and the swing part does not change it.

    Parameters
    ----------
    q : (..., 4) float, xyzw
    axis : (..., 3) float, nonzero

    Returns
    -------
    float64 array of shape (...,)
    """
    q = _as_float(q)
    a = _as_float(axis)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    proj = np.sum(q[..., :3] * a, axis=-1)
    w = q[..., 3]
    # q and -q are the same rotation: pick w >= 0, so atan2 lies in [-π/2, π/2] and the angle in [-π, π].
    flip = w < 0
    angle = 2.0 * np.arctan2(np.where(flip, -proj, proj), np.where(flip, -w, w))
    return np.where(angle <= -np.pi, angle + 2.0 * np.pi, angle)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """The rotation vector (axis × angle, radians) of ``q``, with ``q`` and ``−q`` giving the same one (the angle in
    [0, π]). ``(..., 4)`` xyzw → ``(..., 3) float64``."""
    q = _as_float(q)
    q = np.where(q[..., 3:] < 0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:])
    # angle / s → 2 / w as s → 0 (the small-angle limit, exact to float64 below 1e-8)
    factor = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0 / np.maximum(q[..., 3:], 1e-300))
    return v * factor


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """The unit quaternion (xyzw) of the rotation vector ``v`` (axis × angle, radians). ``(..., 3)`` → ``(..., 4)``."""
    v = _as_float(v)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(θ/2)/θ → 1/2 as θ → 0
    k = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([v * k, np.cos(half)], axis=-1)
