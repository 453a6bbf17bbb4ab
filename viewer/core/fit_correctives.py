"""What a skinning fit leaves of a sequence, kept as correctives: per frame (SMA's rest-pose displacement field) or
over the pose space (pose-space deformation on the fitted bones).

- **The residual in the rest frame.** Frame f's residual ``a_fv − Σ_j w_vj S_fj r_v`` is taken back through the
  vertex's blended matrix ``M_fv = Σ_j w_vj S_fj`` (``viewer.core.inverse_skinning``, as ``psd example add`` does):
  ``d_fv = M_fv⁻¹ a_fv − r_v``, so that skinning ``r + d_f`` gives frame f exactly.
- **Per-frame correctives** (James & Twigg 2005): the F × 3V matrix of rest-frame residuals compressed by truncated
  SVD to C basis shapes (morph targets) and their per-frame coefficients (a morph-weight animation).
- **Pose-space correctives, one driver per bone** (:func:`fit_drivers`, rig format version 2): the fitted bones
  arranged in a tree (a maximum spanning forest of the bones' shared weight); each child bone's rotation relative to
  its parent read in the format's swing–twist chart about the bone's direction (two swing components and a twist);
  each vertex's residual split among the drivers of the joints it sits on (least squares over the frames, from the
  skin-weight split); examples per driver chosen farthest-point in that driver's own pose space — so each driver's
  corrective answers to its own bone only, and poses outside the sequence are corrected too.
- **One pose space** (:func:`fit_pose_space`, version 1): every child bone's rotation read as three joint axes (the
  twist about its local X, Y, Z), one set of examples over all of them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from viewer.core import rbf, transforms
from viewer.core.inverse_skinning import blended_skin_matrices, invert_skinning
from viewer.core.posespace import Axis, Driver, Example, PoseSpace, SolverSettings
from viewer.core.posing import swing_basis
from viewer.core.solve import IMPLICIT_DEFAULT_NAME, basis_examples
from viewer.core.ssdr import SkinningFit, blend
from viewer.errors import PsdError

AXIS_LETTERS = "xyz"
AXIS_DIRECTIONS = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
#: A driver's axes: the two swing components about the bone's direction, and the twist about it.
AXIS_PARTS = ("x", "y", "twist")
#: A joint axis whose values span less than this (degrees) over the sequence drives nothing and is left out.
AXIS_MIN_RANGE_DEG = 1.0
#: Two frames closer than this in the pose space (normalised units) are one example: the solve refuses duplicates.
EXAMPLE_MIN_DISTANCE = 1e-4
#: The pose-space solver of the fitted rigs: Gaussian RBF, σ by leave-one-out (Rippa) over the examples'
#: residuals, a little smoothing so that near-duplicate frames of a capture stay solvable.
POSE_SPACE_SMOOTHING = 1e-6
#: Where the solve warns at that smoothing (examples along a curve of a driver's box amplify their deltas hundreds
#: of times off it; nearly coincident examples make the system ill-conditioned), the next of these is tried, so that
#: posing the bones anywhere in their ranges stays within the solver's bounds and the rig loads without a warning.
POSE_SPACE_SMOOTHING_STEPS = (POSE_SPACE_SMOOTHING, 1e-5, 1e-4, 1e-3, 1e-2)
#: How each example's residual is split among the drivers (docs/fit.md measures them on held-out frames):
#: ``additive`` the drivers' shapes fitted together to every frame, from the ``joint`` split; ``joint`` the skin
#: weights of the two bones a joint connects; ``weight`` the skin weight of the driver's own bone.
SPLITS = ("additive", "joint", "weight")
DEFAULT_SPLIT = "additive"
#: The additive fit's pull towards the joint split, relative to the mean diagonal of its normal matrix: enough to
#: settle drivers that move together in the sequence (the data cannot tell them apart) and the examples no frame
#: weighs, too little to bias what the frames decide. Held out, 1e-4..1e-2 measure alike (docs/fit.md).
SPLIT_RIDGE = 1e-3
#: A driver whose cardinal weights at its default pose are all below this is exactly at its implicit default
#: example there (no smoothing to speak of): its corrective at rest needs no constraint.
REST_WEIGHT_NEGLIGIBLE = 1e-12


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
def skin_matrix(fit: SkinningFit) -> scipy.sparse.csr_matrix:
    """The skin weights as a sparse ``(V, B)`` matrix."""
    v, k = fit.joints.shape
    return scipy.sparse.csr_matrix((fit.weights.ravel(), (np.repeat(np.arange(v), k), fit.joints.ravel())),
                                   shape=(v, fit.bone_count))


def bone_centres(rest: np.ndarray, fit: SkinningFit) -> np.ndarray:
    """Each bone's weighted centroid in the rest pose ``Σ_v w_vj r_v / Σ_v w_vj``, ``(B, 3) float64``: where its
    joint sits (a bone without weight sits at the mesh's centre)."""
    rest = np.asarray(rest, np.float64)
    w = skin_matrix(fit)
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
    w = skin_matrix(fit)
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

    pose_space : drivers ``bone_J`` (:func:`fit_drivers`) or one pose space of axes ``bone_J_x|y|z``
        (:func:`fit_pose_space`); each axis's ``joint`` is the **bone index** J (the writer turns it into the bone's
        node), each example's ``target`` counts the example shapes in order
    example_frames : (N,) int64, the frame each example is
    shapes : (N, V, 3) float64, each example's rest-frame shape (its morph target)
    values : (F, A) float64, every frame's axis values (degrees), in axis order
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
    shapes = residuals[chosen]
    space, activations = solve_examples(PoseSpace(mesh_node, axes, example_list, SolverSettings()), shapes, u)
    return PoseSpaceFit(space, chosen, shapes, values, activations)


# --------------------------------------------------------------------------------------------- drivers
def bone_directions(rest: np.ndarray, fit: SkinningFit) -> np.ndarray:
    """Each bone's direction in the rest pose, the twist axis of its driver, ``(B, 3) float64`` unit rows: the
    principal axis of its vertices (weighted by their skin weight), the longest extent of the segment it moves, with
    its largest component positive; +Y for a bone without the vertices to say. The rest rotations are the identity,
    so these are also the joints' local directions.
    """
    rest = np.asarray(rest, np.float64)
    w = skin_matrix(fit).tocsc()
    centres = bone_centres(rest, fit)
    out = np.tile([0.0, 1.0, 0.0], (fit.bone_count, 1))
    for j in range(fit.bone_count):
        col = w[:, j]
        if col.nnz < 2:
            continue
        x = rest[col.indices] - centres[j]
        values, vectors = np.linalg.eigh((x * col.data[:, None]).T @ x)
        if not values[-1] > 0:
            continue
        d = vectors[:, -1]
        out[j] = d * np.sign(d[np.argmax(np.abs(d))])  # a sign of its own: the same fit gives the same file
    return out


def swing_twist_values(local: np.ndarray, bones: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Each bone's local rotation in the rig format's swing–twist chart about its direction, as ``psd`` reads swing
    and twist axes back from an animation (docs/rig-format.md): the swing's rotation vector along ``b₁``, ``b₂``
    (``viewer.core.posing.swing_basis``) and the twist about the direction, in degrees.

    Parameters
    ----------
    local : (F, B, 4) quaternions, the rest rotations being the identity
    bones : (n,) bone indices
    directions : (B, 3) twist axes (:func:`bone_directions`)

    Returns
    -------
    (F, n, 3) float64: swing x, swing y, twist
    """
    q = np.asarray(local, np.float64)[:, bones]
    out = np.empty((len(q), len(bones), 3))
    for i, j in enumerate(bones):
        t, b1, b2 = swing_basis(directions[j])
        swing, _twist = transforms.swing_twist(q[:, i], t)
        s = transforms.quat_to_rotvec(swing)
        out[:, i, 0], out[:, i, 1] = np.degrees(s @ b1), np.degrees(s @ b2)
        out[:, i, 2] = np.degrees(transforms.twist_angle(q[:, i], t))
    return out


def joint_split(fit: SkinningFit, parents: np.ndarray, bones: np.ndarray, how: str = "joint") -> np.ndarray:
    """Each vertex's share of each driver, ``(V, n) float64`` rows summing to 1 (0 where no driver's bones weigh
    the vertex).

    ``joint``: the skin weights of the two bones the joint connects, ``w_vj + w_vp(j)`` (a crease on either side of
    a joint answers to that joint). ``weight``: the driver's own bone, ``w_vj``, with the weight on a bone without a
    driver (a root) shared among its children's drivers.
    """
    w = skin_matrix(fit).tocsc()
    bones = np.asarray(bones, np.int64)
    share = w[:, bones].toarray()
    driven = {int(j) for j in bones}
    for i, j in enumerate(bones):
        p = int(parents[j])
        if p < 0:
            continue
        if how == "joint":
            share[:, i] += w[:, p].toarray().ravel()
        elif p not in driven:
            siblings = sum(1 for k in bones if parents[k] == p)
            share[:, i] += w[:, p].toarray().ravel() / siblings
    total = share.sum(axis=1, keepdims=True)
    return np.divide(share, total, out=np.zeros_like(share), where=total > 0)


def additive_shapes(residuals: np.ndarray, prior: np.ndarray, interpolants, *, ridge: float = SPLIT_RIDGE) -> list:
    """The drivers' example shapes as one additive model fitted to every frame.

    Per vertex, the shapes ``D_ik`` of its candidate drivers (those the prior gives a share) minimise
    ``Σ_f ‖Σ_i Σ_k ℓ_ik(f) D_ik − d_f‖² + μ Σ_ik ‖D_ik − prior_i d_(f_ik)‖²`` subject to each driver's corrective
    at its default pose being zero, ``Σ_k ℓ_ik(0) D_ik = 0`` (with smoothing the cardinal weights there are not
    exactly those of the implicit default example). ``μ`` is ``ridge`` times the mean diagonal of the normal
    matrix. Vertices with the same candidates share one system: one solve per candidate set.

    Parameters
    ----------
    residuals : (F, V, 3) rest-frame residuals
    prior : (V, n) the starting split (:func:`joint_split`)
    interpolants : n triples ``(ℓ_i (F, N_i), example frames (N_i,), ℓ_i at the default pose (N_i,))``

    Returns
    -------
    n arrays ``(N_i, V, 3) float64``
    """
    d = np.asarray(residuals, np.float64)
    f, v = d.shape[:2]
    out = [np.zeros((len(frames), v, 3)) for _w, frames, _rest in interpolants]
    sets, group = np.unique(prior > 0, axis=0, return_inverse=True)
    group = np.asarray(group).ravel()
    for g, members in enumerate(sets):
        drivers = [i for i in np.flatnonzero(members) if len(interpolants[i][1])]
        rows = np.flatnonzero(group == g)
        if not drivers or not len(rows):
            continue
        sizes = [len(interpolants[i][1]) for i in drivers]
        design = np.hstack([interpolants[i][0] for i in drivers])  # (F, P)
        p = design.shape[1]
        rest = np.zeros((len(drivers), p))  # one constraint row per driver: its corrective at its default pose
        for r, (i, k0) in enumerate(zip(drivers, np.cumsum([0] + sizes[:-1]))):
            rest[r, k0:k0 + sizes[r]] = interpolants[i][2]
        rest = rest[np.abs(rest).max(axis=1) > REST_WEIGHT_NEGLIGIBLE]  # (rows on disjoint blocks: independent)
        start = np.concatenate([prior[rows, i][None, :, None] * d[np.ix_(interpolants[i][1], rows)] for i in drivers])
        normal = design.T @ design
        mu = ridge * max(float(np.trace(normal)) / p, 1e-300)
        kkt = np.block([[normal + mu * np.eye(p), rest.T], [rest, np.zeros((len(rest), len(rest)))]])
        rhs = np.vstack([design.T @ d[:, rows].reshape(f, -1) + mu * start.reshape(p, -1),
                         np.zeros((len(rest), 3 * len(rows)))])
        x = np.linalg.solve(kkt, rhs)[:p].reshape(p, len(rows), 3)
        for i, k0, n_i in zip(drivers, np.cumsum([0] + sizes[:-1]), sizes):
            out[i][:, rows] = x[k0:k0 + n_i]
    return out


def fit_drivers(residuals: np.ndarray, local: np.ndarray, parents: np.ndarray, fit: SkinningFit,
                directions: np.ndarray, *, examples: int, split: str = DEFAULT_SPLIT,
                mesh_node: int = 0) -> PoseSpaceFit:
    """One driver per turning child bone (rig format version 2): its swing and twist about the bone's direction,
    its examples farthest-point in its own pose space, its share of each example's residual, its solver.

    Parameters
    ----------
    residuals : (F, V, 3) rest-frame residuals
    local : (F, B, 4) the bones' local rotations (:func:`local_rotations`)
    parents : (B,) from :func:`bone_tree`; drivers on the bones that have a parent (a root's rotation moves its piece
        rigidly, which skinning fits already), or on every bone when none has one
    fit : the skinning fit (its weights split the residual)
    directions : (B, 3) the twist axes (:func:`bone_directions`)
    examples : at most this many examples per driver
    split : one of :data:`SPLITS`
    mesh_node : the mesh node to name in the pose space

    Returns
    -------
    PoseSpaceFit
        Its pose space has drivers named ``bone_J`` with axes ``bone_J.x``, ``bone_J.y`` (swing) and
        ``bone_J.twist`` whose ``joint`` is the bone index J, examples ``bone_J.frame_F``; ``values`` holds every
        axis's value per frame in axis order; ``example_frames``, ``shapes`` and ``activations`` run over every
        driver's examples in order. Bones whose rotation turns less than :data:`AXIS_MIN_RANGE_DEG` have no driver.
    """
    if split not in SPLITS:
        raise ValueError(f"split {split!r}, expected one of {', '.join(SPLITS)}")
    residuals = np.asarray(residuals, np.float64)
    bones = np.flatnonzero(parents >= 0)
    if not len(bones):
        bones = np.arange(local.shape[1])
    values = swing_twist_values(local, bones, directions)
    planned = []  # (bone, axes, values of its axes, u, the chosen frames)
    for i, j in enumerate(bones):
        vals = values[:, i]
        lo, hi = np.minimum(vals.min(axis=0), 0.0), np.maximum(vals.max(axis=0), 0.0)
        turning = hi - lo >= AXIS_MIN_RANGE_DEG
        keep = ([0, 1] if turning[:2].any() else []) + ([2] if turning[2] else [])  # a swing is both components
        if not keep:
            continue
        # One span for the driver's axes, so that its normalised distances are angles; each axis's range is
        # centred on its values and holds 0, its rest value.
        span = float(np.max((hi - lo)[keep])) * 1.1
        mid = 0.5 * (lo + hi)
        t = tuple(float(x) for x in directions[j])
        axes = tuple(Axis(f"bone_{int(j)}.{AXIS_PARTS[c]}", float(mid[c] - span / 2), float(mid[c] + span / 2), 0.0,
                          int(j), t if c == 2 else (0.0, 0.0, 1.0), ("x", "y", None)[c], t) for c in keep)
        u = vals[:, keep] / span
        chosen = farthest_point_examples(u, examples)
        if len(chosen):
            planned.append((int(j), axes, vals[:, keep], u, chosen))
    driven = np.array([p[0] for p in planned], np.int64)
    prior = joint_split(fit, parents, driven, "weight" if split == "weight" else "joint")
    systems = [_driver_system(axes, vals, np.vstack([u, np.zeros((1, u.shape[1]))]), chosen,  # the frames, rest
                              prior[:, i, None] * residuals[chosen], mesh_node)
               for i, (_j, axes, vals, u, chosen) in enumerate(planned)]
    fitted = (additive_shapes(residuals, prior, [(weights[:-1], p[4], weights[-1])
                                                 for p, (_space, weights) in zip(planned, systems)])
              if split == "additive" else None)
    drivers, frames, shapes, activations, axis_values_ = [], [], [], [], []
    for i, ((j, axes, vals, _u, chosen), (space, weights)) in enumerate(zip(planned, systems)):
        if not prior[:, i].any():
            continue  # a bone that lost its vertices, between parents that did too
        target = sum(len(c) for c in frames)
        exs = tuple(dataclasses.replace(e, target=target + k, targets=(target + k,))
                    for k, e in enumerate(space.examples))
        drivers.append(Driver(f"bone_{j}", axes, exs, space.solver))
        frames.append(chosen)
        shapes.append(fitted[i] if fitted is not None else prior[:, i, None] * residuals[chosen])
        activations.append(weights[:-1])
        axis_values_.append(vals)
    f = len(residuals)
    if not drivers:
        return PoseSpaceFit(PoseSpace.from_drivers((mesh_node,), ()), np.zeros(0, np.int64),
                            np.zeros((0,) + residuals.shape[1:]), np.zeros((f, 0)), np.zeros((f, 0)))
    return PoseSpaceFit(PoseSpace.from_drivers((mesh_node,), drivers), np.concatenate(frames), np.concatenate(shapes),
                        np.concatenate(axis_values_, axis=1), np.concatenate(activations, axis=1))


def _driver_system(axes, values: np.ndarray, u: np.ndarray, chosen: np.ndarray, shapes: np.ndarray,
                   mesh_node: int) -> tuple[PoseSpace, np.ndarray]:
    """One driver's examples (``bone_J.frame_F``) and solver, and their cardinal weights at each row of ``u``."""
    name = axes[0].name.split(".")[0]
    example_list = tuple(Example(f"{name}.frame_{int(f)}", k, {a.name: float(values[f, c]) for c, a in enumerate(axes)})
                         for k, f in enumerate(chosen))
    return solve_examples(PoseSpace(mesh_node, axes, example_list, SolverSettings()), shapes, u)


def solve_examples(space: PoseSpace, shapes: np.ndarray, u: np.ndarray) -> tuple[PoseSpace, np.ndarray]:
    """The solver of a one-driver pose space whose examples have the rest-frame ``shapes`` ``(N, V, 3)``: Gaussian
    RBF, σ by leave-one-out, the first smoothing of :data:`POSE_SPACE_SMOOTHING_STEPS` at which the solve has nothing
    to warn about (the amplification measured over the axis box, as the runtime measures it), else the last.

    Returns
    -------
    space : the pose space with that solver (σ a number)
    weights : (F, N) float64, the examples' cardinal weights at the normalised poses ``u`` (F, A)
    """
    centers, names, _targets = basis_examples(space)
    real = np.array([n != IMPLICIT_DEFAULT_NAME for n in names], bool)  # the implicit default has no shape
    flat = np.zeros((len(centers), shapes[0].size if len(shapes) else 0))
    flat[real] = shapes.reshape(len(shapes), -1)
    lo, hi = space.box()
    box = (np.minimum(lo, centers.min(axis=0)), np.maximum(hi, centers.max(axis=0)))
    gram = flat @ flat.T
    for k, smoothing in enumerate(POSE_SPACE_SMOOTHING_STEPS):
        last = k == len(POSE_SPACE_SMOOTHING_STEPS) - 1
        try:
            system = rbf.factor_rbf(centers, kernel="gaussian", sigma="auto", smoothing=smoothing, polynomial=-1,
                                    names=names, gram=gram, m=flat.shape[1], box=box)
        except PsdError:  # refused (amplification or condition beyond the bounds): more smoothing
            if last:
                raise
            continue
        if last or not system.diagnostics.warnings:
            break
    solver = SolverSettings(sigma=float(system.sigma), smoothing=smoothing)
    return dataclasses.replace(space, solver=solver, drivers=()), rbf.cardinal_weights(system, u)[:, real]
