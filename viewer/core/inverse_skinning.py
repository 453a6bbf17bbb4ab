"""Inverse linear blend skinning: a sculpt made at a pose, brought back to the rest (pre-skinning) frame.

At a pose each vertex is ``p = M_v · r`` with the blended skin matrix ``M_v = Σ_j w_vj S_j`` (``S_j`` the joint's
world matrix times its inverse bind matrix; an unskinned mesh has one ``M`` for all, its node's world matrix). A
sculpt ``s`` at that pose corresponds to the rest position ``r' = M_v⁻¹ · s``; the example's corrective is
``r' − r``. Because the Lagrange form makes every example's cardinal weight 1 at its own pose and 0 at the others,
PSD then reproduces the sculpt exactly at that pose, whatever other examples exist (layered refinement).

Where ``M_v``'s 3×3 part is singular or badly conditioned (weights that cancel, a zero-scale joint) the inverse
would amplify the sculpt's noise: those vertices are solved in the least-squares sense for the smallest change of
the rest position (the pseudo-inverse with a relative cut-off), and reported.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse

#: 3x3 blended matrices with a 2-norm condition number above this are solved by least squares.
CONDITION_LIMIT = 1e6
#: Singular values below this fraction of the largest are dropped in the least-squares solve.
PINV_RCOND = 1e-6
WORST_REPORTED = 5


@dataclasses.dataclass
class InverseReport:
    """What inverting the skinning met."""

    vertex_count: int
    ill_conditioned: int  # vertices solved by least squares
    worst: list[tuple[int, float]]  # (vertex, condition number) of the worst ones

    def describe(self) -> str:
        if not self.ill_conditioned:
            return f"{self.vertex_count} vertices inverted exactly"
        worst = ", ".join(f"vertex {v} (condition {c:.3g})" for v, c in self.worst)
        return (f"{self.ill_conditioned} of {self.vertex_count} vertices have a singular or ill-conditioned blended "
                f"skin matrix and were solved by least squares (the smallest change of their rest position): {worst}")


def blended_skin_matrices(joints: np.ndarray, weights: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """``Σ_j w_vj S_j`` per vertex in float64, ``(V, 4, 4)`` (``bones`` ``(J, 4, 4)`` float64)."""
    joints = np.asarray(joints, np.int64)
    weights = np.asarray(weights, np.float64)
    v, k = joints.shape
    rows = np.repeat(np.arange(v), k)
    w = scipy.sparse.csr_matrix((weights.reshape(-1), (rows, joints.reshape(-1))), shape=(v, len(bones)))
    return np.asarray(w @ np.asarray(bones, np.float64).reshape(len(bones), 16)).reshape(v, 4, 4)


#: A sculpted vertex within this many float32 epsilons (relative to its coordinates) of where skinning puts its rest
#: position was not moved by the artist: the posed mesh is deformed in float32 (a few roundings per coordinate),
#: written and read back. 32 ε is 3.8e-6 of the coordinates: micrometres on a human-sized rig.
UNTOUCHED_TOLERANCE = 32 * float(np.finfo(np.float32).eps)


def invert_skinning(sculpt: np.ndarray, rest: np.ndarray, matrices: np.ndarray) -> tuple[np.ndarray, InverseReport]:
    """Rest positions whose skinning is ``sculpt``.

    Parameters
    ----------
    sculpt : (V, 3) world positions at the pose
    rest : (V, 3) the current rest positions (the least-squares fallback stays as close to them as it can)
    matrices : (V, 4, 4) blended skin matrices at the pose, or one (4, 4) matrix for every vertex

    Returns
    -------
    rest' : (V, 3) float64
    report : InverseReport
    """
    s = np.asarray(sculpt, np.float64)
    r = np.asarray(rest, np.float64)
    m = np.asarray(matrices, np.float64)
    if m.ndim == 2:
        m = np.broadcast_to(m, (len(s), 4, 4))
    a, t = m[:, :3, :3], m[:, :3, 3]
    b = s - t
    sv = np.linalg.svd(a, compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], np.inf)
    good = np.isfinite(cond) & (cond <= CONDITION_LIMIT)
    out = np.empty_like(s)
    if good.any():
        out[good] = np.linalg.solve(a[good], b[good][..., None])[..., 0]
    bad = np.flatnonzero(~good)
    if len(bad):
        pinv = np.linalg.pinv(a[bad], rcond=PINV_RCOND)
        residual = b[bad] - np.einsum("vij,vj->vi", a[bad], r[bad])
        out[bad] = r[bad] + np.einsum("vij,vj->vi", pinv, residual)
    # A vertex the sculpt did not move (where skinning puts its rest position, to float32 precision: the posed mesh the
    # artist started from) keeps its rest position exactly; solving would leave rounding noise as a delta, and a
    # corrective that seems to move every vertex (weighted PSD then solves every vertex, psd info counts them).
    skinned = np.einsum("vij,vj->vi", a, r) + t
    scale = np.maximum(np.abs(skinned).max(axis=1), np.abs(t).max(axis=1))
    untouched = np.all(np.abs(s - skinned) <= UNTOUCHED_TOLERANCE * np.maximum(scale, np.finfo(np.float32).tiny)[:, None],
                       axis=1)
    out[untouched] = r[untouched]
    order = bad[np.argsort(-np.nan_to_num(cond[bad], posinf=np.finfo(float).max))][:WORST_REPORTED]
    return out, InverseReport(len(s), int(len(bad)), [(int(v), float(cond[v])) for v in order])
