"""The pose-space solve: a pose space, the mesh's example deltas and solver settings in, a :class:`Solve` out.

:func:`solve_pose_space` is the whole load-time computation of PSD: gather the example displacements (and their
normal deltas), add the implicit zero example at the default pose, and interpolate them over the pose space —
plain RBF (one factorisation for every column), weighted PSD (one small system per distinct vertex weighting,
``viewer.core.wpsd``) or Shepard (no solve). A :class:`~viewer.core.rig.Rig` calls it once per solver setting and
caches the result.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from viewer.core import rbf, wpsd
from viewer.core.frame import WeightedParams
from viewer.core.mesh_geometry import MeshGeometry
from viewer.core.posespace import PoseSpace, SolverSettings
from viewer.errors import PsdError

#: An example closer than this to the default pose (normalised units) *is* the default pose, so the implicit
#: zero-displacement example is not added (it would duplicate it).
IMPLICIT_DEFAULT_TOLERANCE = 1e-9

IMPLICIT_DEFAULT_NAME = "(default pose)"


@dataclasses.dataclass
class Solve:
    """Result of solving the pose space once."""

    coefficients: np.ndarray  # (V, C, 3) float32
    normal_coefficients: np.ndarray | None  # (V, C, 3) float32
    names: list[str]  # one per kernel basis function (examples, maybe the implicit default)
    centers: np.ndarray  # (N, A) float64 normalised example poses (after adding the implicit default)
    settings: SolverSettings  # with sigma resolved to a number
    rbf_solution: rbf.RbfSolution | None = None  # plain RBF (also used for the activation plot of weighted PSD)
    weighted: WeightedParams | None = None
    diagnostics: rbf.SolveDiagnostics | None = None
    warnings: list[str] = dataclasses.field(default_factory=list)

    def __post_init__(self) -> None:
        for a in (self.coefficients, self.normal_coefficients, self.centers):
            if isinstance(a, np.ndarray):
                a.flags.writeable = False


def vertex_major(per_shape: np.ndarray) -> np.ndarray:
    """``(K, V, 3)`` per-shape deltas as ``(V, K, 3) float32`` coefficients, vertex-major (CONVENTIONS.md)."""
    return np.ascontiguousarray(np.asarray(per_shape, np.float32).transpose(1, 0, 2))


def pose_axis_weights(pose_space: PoseSpace, geometry: MeshGeometry, skin_joints: Sequence[int] | None) -> np.ndarray:
    """Per-vertex weight of each axis for weighted PSD, ``(V, A) float32`` (docs/interpolation.md).

    A joint axis weighs a vertex by its skin weight on that joint (0 when the joint is not in the skin); an
    abstract axis, or any axis of an unskinned mesh, weighs every vertex 1.
    """
    v = geometry.vertex_count
    if skin_joints is None or geometry.joints is None:
        return np.ones((v, len(pose_space.axes)), np.float32)
    skin_joints = list(skin_joints)
    indices = [None if a.joint is None else (skin_joints.index(a.joint) if a.joint in skin_joints else -1)
               for a in pose_space.axes]
    aw = wpsd.axis_weights(geometry.joints, geometry.weights, [None if i in (None, -1) else i for i in indices])
    for a, i in enumerate(indices):
        if i == -1:
            aw[:, a] = 0.0
    return aw


def example_data(pose_space: PoseSpace, geometry: MeshGeometry):
    """The examples as the solve sees them, with the implicit zero example at the default pose prepended when no
    example sits there.

    Returns
    -------
    centers : (N, A) float64 normalised poses
    names : list of N str
    displacements, normal_displacements : (N, V, 3) float32
    """
    g = geometry
    centers = pose_space.example_centers()
    names = [e.name for e in pose_space.examples]
    disp = np.stack([g.targets[e.target] for e in pose_space.examples]) if pose_space.examples else g.targets[:0]
    ndisp = (np.stack([g.target_normals[e.target] for e in pose_space.examples]) if pose_space.examples
             else g.targets[:0])
    if not len(centers) or np.min(np.linalg.norm(centers, axis=1)) > IMPLICIT_DEFAULT_TOLERANCE:
        centers = np.vstack([np.zeros((1, len(pose_space.axes))), centers])
        names = [IMPLICIT_DEFAULT_NAME] + names
        zero = np.zeros((1,) + g.positions.shape, np.float32)
        disp = np.concatenate([zero, disp])
        ndisp = np.concatenate([zero, ndisp])
    return centers, names, disp, ndisp


def solve_pose_space(pose_space: PoseSpace, geometry: MeshGeometry, settings: SolverSettings, *,
                     axis_weights: np.ndarray | None = None,
                     progress: Callable[[float], None] | None = None) -> Solve:
    """Interpolate the examples of ``pose_space`` over it.

    Parameters
    ----------
    pose_space : PoseSpace
    geometry : MeshGeometry, whose morph targets hold the examples' correctives
    settings : SolverSettings (validated here)
    axis_weights : (V, A) float32, required for weighted PSD (:func:`pose_axis_weights`)
    progress : callable, optional; fractions in [0, 1] from the per-vertex weighted solve

    Raises
    ------
    PsdError
        For a degenerate pose space or bad settings, with ``field`` naming where (no file: the caller knows it).
    """
    settings.validate()
    centers, names, disp, ndisp = example_data(pose_space, geometry)
    v = geometry.vertex_count
    n = len(centers)

    if settings.method == "shepard":
        return Solve(vertex_major(disp), vertex_major(ndisp), names, centers, settings)

    # One factorisation for positions and normals together: 6V right-hand sides.
    values = np.concatenate([disp.reshape(n, -1), ndisp.reshape(n, -1)], axis=1).astype(np.float64)
    solution = rbf.solve_rbf(centers, values, kernel=settings.kernel, sigma=settings.sigma,
                             smoothing=settings.smoothing, polynomial=settings.polynomial, names=names)
    resolved = settings.replace(sigma=float(solution.sigma))
    warnings = list(solution.diagnostics.warnings)
    both = solution.vertex_coefficients()  # (2V, N + P, 3): the V position rows, then the V normal rows
    coeffs, ncoeffs = both[:v], both[v:]
    if not settings.weighted:
        return Solve(coeffs, ncoeffs, names, centers, resolved, solution, None, solution.diagnostics, warnings)

    if axis_weights is None:
        raise PsdError("weighted PSD needs per-vertex axis weights (pose_axis_weights)")
    both = np.concatenate([disp, ndisp], axis=2)  # (N, V, 6): one per-vertex solve for positions and normals
    wc = wpsd.solve_weighted(centers, both, axis_weights, kernel=settings.kernel, sigma=resolved.sigma,
                             smoothing=settings.smoothing, polynomial=settings.polynomial, names=names,
                             report=warnings, progress=progress)
    params = WeightedParams(centers.astype(np.float32), axis_weights, settings.kernel, float(resolved.sigma),
                            settings.polynomial)
    return Solve(np.ascontiguousarray(wc[:, :, :3]), np.ascontiguousarray(wc[:, :, 3:]), names, centers,
                 resolved, solution, params, solution.diagnostics, warnings)


def cardinal_basis(solve: Solve) -> rbf.RbfSolution:
    """The RBF interpolant of the identity: its value at ``x`` is each example's cardinal weight ``ℓ_k(x)``."""
    s = solve.settings
    return rbf.solve_rbf(solve.centers, np.eye(len(solve.centers)), kernel=s.kernel, sigma=s.sigma,
                         smoothing=s.smoothing, polynomial=s.polynomial, names=solve.names)
