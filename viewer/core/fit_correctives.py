"""What a skinning fit leaves of a sequence, kept as correctives: per frame (SMA's rest-pose displacement field) or
over the pose space (pose-space deformation on the fitted bones).

- **The residual in the rest frame.** Frame f's residual ``a_fv − Σ_j w_vj S_fj r_v`` is taken back through the
  vertex's blended matrix ``M_fv = Σ_j w_vj S_fj`` (``viewer.core.inverse_skinning``, as ``psd example add`` does):
  ``d_fv = M_fv⁻¹ a_fv − r_v``, so that skinning ``r + d_f`` gives frame f exactly.
- **Per-frame correctives** (James & Twigg 2005): the F × 3V matrix of rest-frame residuals compressed by truncated
  SVD to C basis shapes (morph targets) and their per-frame coefficients (a morph-weight animation).
- **Pose-space correctives**: the fitted bones arranged in a tree (a maximum spanning forest of the bones' shared
  weight), each bone's rotation relative to its parent read as three joint axes (the twist about its local X, Y,
  Z, as ``psd`` reads joint axes back from an animation), and a farthest-point choice of frames as examples whose
  residuals PSD interpolates over those axes — so poses outside the sequence are corrected too.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from viewer.core import rbf, transforms
from viewer.core.inverse_skinning import blended_skin_matrices, invert_skinning
from viewer.core.posespace import Axis, Example, PoseSpace, SolverSettings
from viewer.core.solve import IMPLICIT_DEFAULT_NAME, basis_examples
from viewer.core.ssdr import SkinningFit, blend

AXIS_LETTERS = "xyz"
AXIS_DIRECTIONS = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
#: A joint axis whose values span less than this (degrees) over the sequence drives nothing and is left out.
AXIS_MIN_RANGE_DEG = 1.0
#: Two frames closer than this in the pose space (normalised units) are one example: the solve refuses duplicates.
EXAMPLE_MIN_DISTANCE = 1e-4
#: The pose-space solver of the fitted rigs: Gaussian RBF, σ by leave-one-out (Rippa) over the examples'
#: residuals, a little smoothing so that near-duplicate frames of a capture stay solvable.
POSE_SPACE_SMOOTHING = 1e-6


# --------------------------------------------------------------------------------------------- the residual
@dataclasses.dataclass(frozen=True)
class Residuals:
    """Rest-frame residuals ``(F, V, 3) float64`` of a fit, and how many (frame, vertex) inversions were
    ill-conditioned (solved by least squares)."""

    deltas: np.ndarray
    ill_conditioned: int


def rest_residuals(rest: np.ndarray, frames: np.ndarray, fit: SkinningFit) -> Residuals:
    """The residual of every frame taken back to the rest frame through the fit's blended matrices.

    Parameters
    ----------
    rest : (V, 3) float
    frames : (F, V, 3) float
    fit : SkinningFit

    Returns
    -------
    Residuals
    """
    rest = np.asarray(rest, np.float64)
    bones = fit.matrices()
    out = np.empty((fit.frame_count, len(rest), 3))
    bad = 0
    for f in range(fit.frame_count):
        matrices = blended_skin_matrices(fit.joints, fit.weights, bones[f])
        corrected, report = invert_skinning(frames[f], rest, matrices)
        out[f] = corrected - rest
        bad += report.ill_conditioned
    return Residuals(out, bad)


def skinned_with(rest: np.ndarray, fit: SkinningFit, displacements: np.ndarray) -> np.ndarray:
    """Skin ``rest + displacements[f]`` by frame f's bones, ``(F, V, 3) float64`` (rest-space correctives applied
    before skinning, as the runtime does)."""
    rest = np.asarray(rest, np.float64)
    out = np.empty((fit.frame_count, len(rest), 3))
    for f in range(fit.frame_count):
        out[f] = blend(rest + displacements[f], fit.joints, fit.weights, fit.rotations[f:f + 1],
                       fit.translations[f:f + 1])[0]
    return out


# --------------------------------------------------------------------------------------------- per frame
@dataclasses.dataclass(frozen=True)
class Correctives:
    """Truncated-SVD correctives: ``d_f ≈ Σ_c coefficients[f, c] · basis[c]``.

    basis : (C, V, 3) float64 rest-space shapes, scaled so each coefficient column peaks at magnitude 1
    coefficients : (F, C) float64, the morph weights of each frame
    energy : fraction of the residuals' squared norm the C shapes keep
    """

    basis: np.ndarray
    coefficients: np.ndarray
    energy: float

    def displacements(self) -> np.ndarray:
        """``(F, V, 3) float64``."""
        return np.einsum("fc,cvi->fvi", self.coefficients, self.basis)


def compress(deltas: np.ndarray, count: int) -> Correctives:
    """The best rank-``count`` approximation of the residuals (Eckart–Young), by the eigenvectors of their F × F Gram
    matrix (no 3V × 3V product, no V-sized SVD workspace).

    Parameters
    ----------
    deltas : (F, V, 3) float
    count : C ≥ 1; more than F (or than the residuals' rank) keeps what there is
    """
    d = np.asarray(deltas, np.float64)
    f = len(d)
    flat = d.reshape(f, -1)
    gram = flat @ flat.T
    values, vectors = np.linalg.eigh(gram)
    order = np.argsort(-values, kind="stable")
    values, vectors = np.clip(values[order], 0.0, None), vectors[:, order]
    total = float(values.sum())
    keep = int(min(count, np.count_nonzero(values > values[0] * 1e-20) if total > 0 else 0))
    u = vectors[:, :keep]  # (F, C), orthonormal columns
    basis = u.T @ flat  # (C, 3V): Sᵀ Vᵀ rows
    peak = np.abs(u).max(axis=0) if keep else np.ones(0)
    peak = np.where(peak > 0, peak, 1.0)
    coefficients = u / peak
    basis = basis * peak[:, None]
    energy = float(values[:keep].sum() / total) if total > 0 else 1.0
    return Correctives(basis.reshape(keep, *d.shape[1:]), coefficients, energy)


# --------------------------------------------------------------------------------------------- bone tree
def bone_centres(rest: np.ndarray, fit: SkinningFit) -> np.ndarray:
    """Each bone's weighted centroid in the rest pose ``Σ_v w_vj r_v / Σ_v w_vj``, ``(B, 3) float64``: where its
    joint sits (a bone without weight sits at the mesh's centre)."""
    rest = np.asarray(rest, np.float64)
    b = fit.bone_count
    w = scipy.sparse.csr_matrix((fit.weights.ravel(), (np.repeat(np.arange(len(rest)), fit.joints.shape[1]),
                                                        fit.joints.ravel())), shape=(len(rest), b))
    mass = np.asarray(w.sum(axis=0)).ravel()
    centre = np.asarray(w.T @ rest)
    mid = 0.5 * (rest.min(axis=0) + rest.max(axis=0))
    return np.where(mass[:, None] > 0, centre / np.where(mass > 0, mass, 1.0)[:, None], mid)


def bone_tree(fit: SkinningFit) -> np.ndarray:
    """Each bone's parent (−1 for a root): a maximum spanning forest of the bones' shared weight ``Σ_v w_vj w_vk``,
    each tree rooted at its heaviest bone. Bones that share no vertex with any other (separate pieces) are roots.

    Returns
    -------
    (B,) int64
    """
    b = fit.bone_count
    v, k = fit.joints.shape
    w = scipy.sparse.csr_matrix((fit.weights.ravel(), (np.repeat(np.arange(v), k), fit.joints.ravel())), shape=(v, b))
    shared = (w.T @ w).toarray()
    mass = np.diag(shared).copy()
    np.fill_diagonal(shared, 0.0)
    parents = -np.ones(b, np.int64)
    if b == 1 or not shared.any():
        return parents
    # minimum spanning tree of (top − shared) over the edges that exist = maximum spanning tree of shared.
    top = shared.max() * 2.0
    cost = np.where(shared > 0, top - shared, 0.0)
    tree = scipy.sparse.csgraph.minimum_spanning_tree(scipy.sparse.csr_matrix(cost))
    tree = tree + tree.T
    n, labels = scipy.sparse.csgraph.connected_components(tree, directed=False)
    for c in range(n):
        members = np.flatnonzero(labels == c)
        root = int(members[np.argmax(mass[members])])
        _, pred = scipy.sparse.csgraph.breadth_first_order(tree, root, directed=False, return_predecessors=True)
        for j in members:
            if j != root:
                parents[j] = pred[j]
    return parents


def local_rotations(rotations: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Each bone's rotation relative to its parent's (its own for a root), as ``(F, B, 4) float64`` quaternions
    (xyzw), sign-continuous over the frames."""
    q = transforms.matrix_to_quat(np.asarray(rotations, np.float64))  # (F, B, 4)
    out = q.copy()
    child = np.flatnonzero(parents >= 0)
    if len(child):
        out[:, child] = transforms.quat_multiply(transforms.quat_conjugate(q[:, parents[child]]), q[:, child])
    return continuous_quaternions(out)


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so consecutive quaternions have a non-negative dot product (``(F, ..., 4)``)."""
    out = np.array(q, np.float64)
    for f in range(1, len(out)):
        flip = np.einsum("...i,...i->...", out[f], out[f - 1]) < 0
        out[f][flip] *= -1.0
    return out


# --------------------------------------------------------------------------------------------- pose space
@dataclasses.dataclass(frozen=True)
class PoseSpaceFit:
    """The pose space of a fitted rig.

    pose_space : axes named ``bone_J_x|y|z`` whose ``joint`` is the **bone index** J (the writer turns it into the
        bone's node), examples whose ``target`` counts the example shapes in order
    example_frames : (N,) int64, the frame each example is
    shapes : (N, V, 3) float64, each example's rest-frame residual (its morph target)
    values : (F, A) float64, every frame's axis values (degrees)
    activations : (F, N) float64, the cardinal weights of the examples at each frame's pose (the morph-weight
        animation, so plain glTF viewers show what psd shows)
    """

    pose_space: PoseSpace
    example_frames: np.ndarray
    shapes: np.ndarray
    values: np.ndarray
    activations: np.ndarray


def axis_values(local: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """The twist (degrees) of each bone's local rotation about its local X, Y and Z: how psd reads a joint axis
    back from an animation (``transforms.twist_angle`` of ``q_rest⁻¹ · q``, the rest rotation being the identity).

    Parameters
    ----------
    local : (F, B, 4) quaternions
    bones : (n,) bone indices

    Returns
    -------
    (F, 3n) float64, bone-major (``bone_J_x``, ``bone_J_y``, ``bone_J_z``, ...)
    """
    q = np.asarray(local, np.float64)[:, bones]  # (F, n, 4)
    out = np.stack([np.degrees(transforms.twist_angle(q, np.eye(3)[a])) for a in range(3)], axis=-1)
    return out.reshape(len(q), -1)


def farthest_point_examples(u: np.ndarray, count: int, *, min_distance: float = EXAMPLE_MIN_DISTANCE) -> np.ndarray:
    """``count`` rows of ``u`` spread over the pose space: each next one the farthest from those chosen and from the
    origin (the default pose, an implicit example). Stops early when every row is within ``min_distance`` of a
    chosen one. Deterministic (ties go to the earliest frame). Returns ``(N,) int64`` in the order chosen."""
    u = np.asarray(u, np.float64)
    nearest = np.linalg.norm(u, axis=1)
    chosen: list[int] = []
    while len(chosen) < min(count, len(u)):
        k = int(np.argmax(nearest))
        if nearest[k] < min_distance:
            break
        chosen.append(k)
        nearest = np.minimum(nearest, np.linalg.norm(u - u[k], axis=1))
    return np.array(chosen, np.int64)


def fit_pose_space(residuals: np.ndarray, local: np.ndarray, parents: np.ndarray, *, examples: int,
                   mesh_node: int = 0) -> PoseSpaceFit:
    """Axes on the fitted bones, examples chosen by farthest point, and the solver that interpolates them.

    Parameters
    ----------
    residuals : (F, V, 3) rest-frame residuals
    local : (F, B, 4) the bones' local rotations (:func:`local_rotations`)
    parents : (B,) from :func:`bone_tree`; the axes are on the bones that have a parent (a root's rotation moves the
        whole piece rigidly, which skinning fits already), or on every bone when none has one
    examples : at most this many examples
    mesh_node : the mesh node to name in the pose space
    """
    residuals = np.asarray(residuals, np.float64)
    b = local.shape[1]
    bones = np.flatnonzero(parents >= 0)
    if not len(bones):
        bones = np.arange(b)
    values = axis_values(local, bones)
    names = [f"bone_{j}_{AXIS_LETTERS[a]}" for j in bones for a in range(3)]
    joint_of = [int(j) for j in bones for _ in range(3)]
    lo = np.minimum(values.min(axis=0), 0.0)
    hi = np.maximum(values.max(axis=0), 0.0)
    keep = np.flatnonzero(hi - lo >= AXIS_MIN_RANGE_DEG)
    if not len(keep):
        keep = np.array([int(np.argmax(hi - lo))])
    values = values[:, keep]
    lo, hi = lo[keep], hi[keep]
    # One span for every axis, so that normalised distances are angles: a bone that barely turns does not weigh as
    # much as an elbow. Each axis's range is centred on its values and holds 0, its rest value.
    span = float(max(np.max(hi - lo), AXIS_MIN_RANGE_DEG)) * 1.1
    mid = 0.5 * (lo + hi)
    axes = tuple(Axis(names[i], float(m - span / 2), float(m + span / 2), 0.0, joint_of[i],
                      AXIS_DIRECTIONS[names[i][-1]])
                 for i, m in zip(keep, mid))
    u = values / span
    chosen = farthest_point_examples(u, examples)
    example_list = tuple(Example(f"frame_{int(f)}", k, {a.name: float(values[f, i]) for i, a in enumerate(axes)})
                         for k, f in enumerate(chosen))
    space = PoseSpace(mesh_node, axes, example_list, SolverSettings())
    centers, basis_names, _targets = basis_examples(space)
    real = np.array([name != IMPLICIT_DEFAULT_NAME for name in basis_names], bool)  # the implicit default has none
    shapes = residuals[chosen]
    flat = np.zeros((len(centers), shapes[0].size if len(shapes) else 0))
    flat[real] = shapes.reshape(len(shapes), -1)
    gram = flat @ flat.T
    system = rbf.factor_rbf(centers, kernel="gaussian", sigma="auto", smoothing=POSE_SPACE_SMOOTHING, polynomial=-1,
                            gram=gram, m=flat.shape[1])
    settings = SolverSettings(sigma=float(system.sigma), smoothing=POSE_SPACE_SMOOTHING)
    space = dataclasses.replace(space, solver=settings)
    weights = rbf.cardinal_weights(system, u)  # (F, N + implicit)
    activations = weights[:, real]
    return PoseSpaceFit(space, chosen, shapes, values, activations)
