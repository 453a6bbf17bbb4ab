"""Weighted pose-space deformation (Kurihara & Miyata 2004): a per-vertex pose distance.

Each vertex v measures pose distance with its own axis weights ``W[v, a]`` (its skin weight on axis a's joint)::

    r_v(x, c)² = Σ_a W[v, a] (x_a − c_a)²  =  ‖√W_v ⊙ (x − c)‖²

so vertex v solves an ordinary RBF problem in the weighted coordinates ``y = √W_v ⊙ x``, with the polynomial tail
``[1, √W_v1 x_1 .. √W_vA x_A]`` in those coordinates. The ``√W`` factors are folded into the stored linear
coefficients, so evaluation uses the plain, pose-only basis ``[1, u_1 .. u_A]``
(``viewer.core.corrective.weighted_activations``, the twin of the shader's per-vertex kernel).

A vertex with zero weight on an axis sees two examples that differ only in that axis as one point: its system is
singular. Each per-vertex system is solved with an eigendecomposition pseudo-inverse (relative cutoff
:data:`PINV_RCOND`), which gives the least-squares, minimum-norm answer: coincident examples get the average of
their values, and a zero-weight axis gets a zero linear coefficient (the vertex ignores that axis).
Vertices with identical weight rows (rigidly bound ones) share one decomposition.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from viewer.core.kernels import KERNELS
from viewer.core.rbf import (
    EXAMPLES_FIELD,
    FLOAT32_GAIN_WARN,
    MIN_EXAMPLE_DISTANCE,
    polynomial_size,
    solver_field,
    validate_pose_space,
)
from viewer.errors import PsdError

# Per-vertex systems are evaluated in float32 (the shader, and deform_cpu): a condition number near 1/eps32 (1.7e7)
# turns rounding into visible error (7.8 mm on the bundled arm at 1e10, where a vertex with elbow weight 0.0014
# sees the three elbow examples almost on top of each other). Systems above this limit are solved by pseudo-inverse
# with eigenvalues below 1/limit of the largest dropped: near-coincident examples get their least-squares average.
PER_VERTEX_CONDITION_LIMIT = 1e7
PINV_RCOND = 1.0 / PER_VERTEX_CONDITION_LIMIT
# Distinct weight rows decomposed per batch (memory ~ GROUP_CHUNK · (N+P)² · 8 bytes · a few).
GROUP_CHUNK = 2048
# Vertices whose coefficients are formed per batch.
VERTEX_CHUNK = 8192


def axis_weights(joints, weights, axis_joint_indices) -> np.ndarray:
    """Per-vertex weight of each pose-space axis: the vertex's total skin weight on the axis's joint.

    Parameters
    ----------
    joints : (V, K) int, indices into the skin's joint list
    weights : (V, K) float, the matching skin weights
    axis_joint_indices : list of A entries, int (index into the skin's joint list) or None (an abstract axis,
        not driven by a joint: weight 1 on every vertex)

    Returns
    -------
    (V, A) float32
    """
    joints = np.asarray(joints)
    weights = np.asarray(weights, dtype=np.float32)
    if joints.shape != weights.shape or joints.ndim != 2:
        raise PsdError(f"skin joints {joints.shape} and weights {weights.shape}, expected the same (V, K) shape")
    out = np.empty((len(joints), len(axis_joint_indices)), dtype=np.float32)
    for a, j in enumerate(axis_joint_indices):
        if j is None:
            out[:, a] = 1.0
        elif isinstance(j, (int, np.integer)) and j >= 0:
            out[:, a] = np.where(joints == j, weights, np.float32(0)).sum(axis=1)
        else:
            raise PsdError(f"axis {a} names joint index {j!r}, expected an index >= 0 into the skin's joints or None")
    return out


def _group_systems(centers: np.ndarray, diff2: np.ndarray, w: np.ndarray, *, kernel: str, sigma: float,
                   smoothing: float, polynomial: int) -> np.ndarray:
    """Per-group system matrices in weighted coordinates.

    Returns
    -------
    systems : (G, N+P, N+P) float64 for the (G, A) weight rows ``w``
    min_distance : (G,) float64, the smallest weighted distance between two examples
    """
    n, a_dims = centers.shape
    g = len(w)
    p = polynomial_size(polynomial, a_dims)
    r = np.sqrt(np.maximum(np.einsum("ija,ga->gij", diff2, w), 0.0))
    min_distance = (r + np.diag(np.full(n, np.inf))).min(axis=(1, 2)) if n > 1 else np.full(g, np.inf)
    out = np.zeros((g, n + p, n + p))
    psi = KERNELS[kernel](r, sigma)
    psi[:, np.arange(n), np.arange(n)] += KERNELS[kernel].definiteness * smoothing
    out[:, :n, :n] = psi
    if p:
        out[:, :n, n] = 1.0
        out[:, n, :n] = 1.0
        if p > 1:
            weighted = np.sqrt(w)[:, None, :] * centers[None, :, :]  # (G, N, A)
            out[:, :n, n + 1:] = weighted
            out[:, n + 1:, :n] = weighted.transpose(0, 2, 1)
    return out, min_distance


def _pseudo_inverse(systems: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric pseudo-inverses by eigh with relative cutoff :data:`PINV_RCOND`; also which were rank-deficient."""
    lam, vec = np.linalg.eigh(systems)
    cutoff = PINV_RCOND * np.abs(lam).max(axis=1, keepdims=True)
    keep = np.abs(lam) > cutoff
    inv_lam = np.divide(1.0, lam, out=np.zeros_like(lam), where=keep)
    return (vec * inv_lam[:, None, :]) @ vec.transpose(0, 2, 1), ~keep.all(axis=1)


def _group_inverses(systems: np.ndarray, singular: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses of the per-group systems: LU inverse where regular, the pseudo-inverse where singular.

    ``singular`` flags the groups known to be singular (coincident examples, zero polynomial column); any other
    group whose LU inverse is non-finite or whose 1-norm condition number exceeds :data:`PER_VERTEX_CONDITION_LIMIT` is
    redone with :func:`_pseudo_inverse` too (eigh costs ~5x an LU inverse, so it is used only where needed).

    Returns
    -------
    inverses : (G, n, n) float64
    rank_deficient : (G,) bool, groups where the pseudo-inverse dropped directions
    """
    inverses = np.empty_like(systems)
    use_pinv = np.asarray(singular, dtype=bool).copy()
    regular = np.flatnonzero(~use_pinv)
    if regular.size:
        try:
            with np.errstate(all="ignore"):
                inv = np.linalg.inv(systems[regular])
                cond = np.abs(systems[regular]).sum(axis=1).max(axis=1) * np.abs(inv).sum(axis=1).max(axis=1)
            inverses[regular] = inv
            use_pinv[regular[~(np.isfinite(cond) & (cond <= PER_VERTEX_CONDITION_LIMIT))]] = True
        except np.linalg.LinAlgError:  # an exactly singular matrix in the batch: decompose them all
            use_pinv[regular] = True
    rank_deficient = np.zeros(len(systems), dtype=bool)
    if use_pinv.any():
        inverses[use_pinv], rank_deficient[use_pinv] = _pseudo_inverse(systems[use_pinv])
    return inverses, rank_deficient


def solve_weighted(centers, displacements, axis_weights, *, kernel: str = "gaussian", sigma: float = 1.0,
                   smoothing: float = 0.0, polynomial: int = -1, names=None, report: list | None = None,
                   progress: Callable[[float], None] | None = None, channels: int | None = None) -> np.ndarray:
    """Solve weighted PSD: one small system per distinct weight row, batched, in bounded memory.

    Parameters
    ----------
    centers : (N, A) float, example poses in normalised units
    displacements : (N, V, 3) float, corrective displacement of every vertex at every example; (N, V, C) for any
        C works the same (e.g. C = 6: position and normal deltas side by side share one solve). Or a callable
        ``take(vertex_indices) -> (N, n, C)`` that gathers them for a chunk of vertices, so that no (N, V, C)
        float64 copy of a large mesh is ever made (then ``channels`` gives C).
    axis_weights : (V, A) float ≥ 0, from :func:`axis_weights`
    kernel, sigma, smoothing, polynomial : as ``viewer.core.rbf.factor_rbf`` (sigma must be a number here; pick it
        with ``factor_rbf(..., sigma="auto")`` on the unweighted problem if wanted, as ``viewer.core.solve`` does)
    names : N example names for messages
    report : list, optional; findings are appended as str (e.g. how many vertices had singular systems)
    progress : callable, optional
        Called with the fraction of distinct weight rows (groups) solved so far, a float in [0, 1], after each batch
        of :data:`GROUP_CHUNK` groups; the last call is 1.0. Called from the solving thread.

    Returns
    -------
    (V, N + P, 3) (or (V, N + P, C)) float32 coefficients, vertex-major; the linear ones already carry the √W factors, so
    ``d_v = Σ_k a_vk · C[v, k]`` with ``a`` from ``viewer.core.corrective.weighted_activations``.

    Raises
    ------
    PsdError
        as ``viewer.core.rbf.validate_pose_space`` for the examples (non-finite, duplicates without smoothing, too
        few for the polynomial), and for mismatched shapes, non-finite displacements or negative / non-finite
        weights.
    """
    if isinstance(sigma, str):
        raise PsdError(f"sigma {sigma!r} for weighted PSD, expected a number > 0 (choose it first with "
                       "viewer.core.rbf.factor_rbf(..., sigma='auto') on the unweighted examples)",
                       field=solver_field("sigma"))
    centers, names, _nearest, warnings = validate_pose_space(centers, names=names, kernel=kernel, sigma=sigma,
                                                             smoothing=smoothing, polynomial=polynomial)
    n, a_dims = centers.shape
    w = np.asarray(axis_weights, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != a_dims:
        raise PsdError(f"axis weights have shape {w.shape}, expected (V, {a_dims})")
    v_count = len(w)
    if callable(displacements):
        take = displacements
        channels = int(channels or 3)
    else:
        disp = np.asarray(displacements)
        if disp.ndim != 3 or disp.shape[:2] != (n, v_count) or disp.shape[2] < 1:
            raise PsdError(f"displacements have shape {disp.shape}, expected ({n}, {v_count}, 3)")
        channels = disp.shape[2]

        def take(index):
            return np.asarray(disp[:, index, :], dtype=np.float64)
    if not (np.isfinite(w).all() and (w >= 0).all()):
        v = int(np.flatnonzero(~(np.isfinite(w) & (w >= 0)).all(axis=1))[0])
        raise PsdError(f"axis weights of vertex {v} are {w[v].tolist()}, expected finite numbers >= 0")
    sigma, smoothing = float(sigma), float(smoothing)
    p = polynomial_size(polynomial, a_dims)

    groups, inverse = np.unique(w, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(inverse, kind="stable")
    starts = np.searchsorted(inverse[order], np.arange(len(groups) + 1))
    diff2 = (centers[:, None, :] - centers[None, :, :]) ** 2
    out = np.empty((v_count, n + p, channels), dtype=np.float32)
    deficient_vertices = 0
    deficient_groups = 0
    gains = np.zeros(len(groups))  # per distinct weighting: max |coefficient| / max |value| of its vertices
    for g0 in range(0, len(groups), GROUP_CHUNK):
        g1 = min(g0 + GROUP_CHUNK, len(groups))
        chunk = groups[g0:g1]
        systems, min_distance = _group_systems(centers, diff2, chunk, kernel=kernel, sigma=sigma,
                                               smoothing=smoothing, polynomial=polynomial)
        singular = min_distance < MIN_EXAMPLE_DISTANCE
        if p > 1:
            singular |= (chunk == 0).any(axis=1)  # a zero column in the weighted polynomial basis
        pinv, deficient = _group_inverses(systems, singular)
        pinv = np.ascontiguousarray(pinv[:, :, :n])  # the right-hand side is zero in the polynomial rows
        deficient_groups += int(deficient.sum())
        deficient_vertices += int((starts[g0 + 1:g1 + 1] - starts[g0:g1])[deficient].sum())
        for s0 in range(starts[g0], starts[g1], VERTEX_CHUNK):
            idx = order[s0:min(s0 + VERTEX_CHUNK, starts[g1])]
            rhs = np.asarray(take(idx), dtype=np.float64).transpose(1, 0, 2)  # (Vc, N, C), float64 per chunk
            if not np.isfinite(rhs).all():
                k = int(np.flatnonzero(~np.isfinite(rhs).all(axis=(0, 2)))[0])
                raise PsdError(f"example {names[k]!r} (index {k}) has non-finite displacements",
                               field=EXAMPLES_FIELD)
            coef = np.matmul(pinv[inverse[idx] - g0], rhs)  # (Vc, N+P, C)
            if p > 1:
                coef[:, n + 1:, :] *= np.sqrt(w[idx])[:, :, None]  # fold √W into the linear coefficients
            out[idx] = coef
            group = inverse[idx]
            top_value = np.abs(rhs).max(axis=(1, 2))
            top_coef = np.abs(coef).max(axis=(1, 2))
            gain = np.divide(top_coef, top_value, out=np.zeros_like(top_coef), where=top_value > 0)
            np.maximum.at(gains, group, gain)
        if progress is not None:
            progress(g1 / len(groups))
    if progress is not None and not len(groups):
        progress(1.0)
    if deficient_vertices:
        warnings.append(f"{deficient_vertices} vertices ({deficient_groups} distinct weightings) have singular "
                        "or ill-conditioned per-vertex systems (zero or tiny weight on an axis makes examples "
                        "(nearly) coincide): solved by least squares, coincident examples get their average")
    high = gains > FLOAT32_GAIN_WARN
    if high.any():
        affected = int(np.isin(inverse, np.flatnonzero(high)).sum())
        worst = float(gains.max())
        warnings.append(f"per-vertex coefficients reach {worst:.3g} x the largest example value in {int(high.sum())} "
                        f"of {len(groups)} distinct weightings ({affected} vertices): float32 evaluation keeps only "
                        f"about {max(0.0, 7 - np.log10(worst)):.0f} significant digits there; lower sigma or set "
                        "smoothing > 0")
    if report is not None:
        report.extend(warnings)
    return out
