"""The pose-space solve: a pose space, the mesh's example deltas and solver settings in, a :class:`Solve` out.

Plain RBF and Shepard are evaluated in **Lagrange (cardinal) form** (Sloan, Rose, Cohen 2001): the load-time work is
factoring the N × N (plus polynomial) system once, and per frame the cardinal weights ``ℓ(x)`` of the examples are
computed on the CPU in float64 (:func:`cardinal_weights`) and scattered onto the morph targets that hold the
examples' deltas (:func:`target_activations`). The per-vertex data are the deltas themselves, shared with plain
shape interpolation: nothing is solved per vertex, float32 evaluation is exact at the examples and bounded by
``ε₃₂ · Σ|ℓ_k| · max|D|`` between them.

Weighted PSD has a different system per vertex and keeps per-vertex coefficients (``viewer.core.wpsd``), solved in
bounded chunks over the stored rows.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from viewer.core import rbf, shepard, wpsd
from viewer.core.frame import WeightedParams
from viewer.core.mesh_geometry import MeshGeometry
from viewer.core.posespace import PoseSpace, SolverSettings
from viewer.errors import PsdError

#: An example closer than this to the default pose (normalised units) *is* the default pose, so the implicit
#: zero-displacement example is not added (it would duplicate it).
IMPLICIT_DEFAULT_TOLERANCE = 1e-9

IMPLICIT_DEFAULT_NAME = "(default pose)"

#: Columns of the example deltas multiplied per step when accumulating their Gram matrix (float32, bounded memory).
GRAM_CHUNK = 1 << 18


@dataclasses.dataclass
class Solve:
    """The result of solving the pose space once.

    names, centers : the basis functions' examples (maybe the implicit default first) and their normalised poses
    targets : (N,) int64, the morph target holding each example's delta; −1 for the implicit default (zero delta)
    settings : the solver settings with σ resolved to a number
    system : the factored RBF system (plain RBF; weighted PSD keeps it for the activation plots); None for Shepard
    weighted : weighted PSD's per-row kernel inputs, and its per-row coefficients ``(S, C, 3) float32``
    rows : (S,) int64, the vertices that have a row of weighted coefficients
    """

    names: list[str]
    centers: np.ndarray
    targets: np.ndarray
    settings: SolverSettings
    system: rbf.RbfSystem | None = None
    weighted: WeightedParams | None = None
    weighted_coefficients: np.ndarray | None = None
    weighted_normal_coefficients: np.ndarray | None = None
    rows: np.ndarray | None = None
    diagnostics: rbf.SolveDiagnostics | None = None
    warnings: list[str] = dataclasses.field(default_factory=list)

    def __post_init__(self) -> None:
        for a in (self.centers, self.targets, self.weighted_coefficients, self.weighted_normal_coefficients):
            if isinstance(a, np.ndarray):
                a.flags.writeable = False

    @property
    def method(self) -> str:
        """"shepard", "wpsd" or "rbf"."""
        if self.settings.method == "shepard":
            return "shepard"
        return "wpsd" if self.weighted is not None else "rbf"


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


def basis_examples(pose_space: PoseSpace) -> tuple[np.ndarray, list[str], np.ndarray]:
    """The examples as the solve sees them, with the implicit zero example at the default pose first when no example
    sits there.

    Returns
    -------
    centers : (N, A) float64 normalised poses
    names : N str
    targets : (N,) int64, morph target of each (−1: the implicit default)
    """
    centers = pose_space.example_centers()
    names = [e.name for e in pose_space.examples]
    targets = np.array([e.target for e in pose_space.examples], dtype=np.int64)
    if not len(centers) or np.min(np.linalg.norm(centers, axis=1)) > IMPLICIT_DEFAULT_TOLERANCE:
        centers = np.vstack([np.zeros((1, len(pose_space.axes))), centers])
        names = [IMPLICIT_DEFAULT_NAME] + names
        targets = np.concatenate([[-1], targets]).astype(np.int64)
    return centers, names, targets


def example_gram(geometry: MeshGeometry, targets: np.ndarray) -> tuple[np.ndarray, int]:
    """``D Dᵀ`` of the examples' position deltas (the implicit default's row is zero), and the column count 3V.

    Accumulated in float64 from float32 products over chunks of columns: no V-sized float64 copy.
    """
    n = len(targets)
    gram = np.zeros((n, n))
    real = np.flatnonzero(targets >= 0)
    deltas = geometry.targets  # (T, V, 3)
    v = geometry.vertex_count
    step = max(1, GRAM_CHUNK // 3)
    for v0 in range(0, v, step):
        block = np.stack([deltas[t, v0:v0 + step].reshape(-1) for t in targets[real]]) if len(real) else None
        if block is not None:
            gram[np.ix_(real, real)] += (block @ block.T).astype(np.float64)
    return gram, 3 * v


def _example_field(error: PsdError, names: list[str], pose_space: PoseSpace) -> PsdError:
    """``error`` with a field ``("examples", k, ...)`` that counts the basis (the implicit default pose first)
    turned into the index of the file's example of that name, so the pointer names the right entry."""
    field = error.field
    if not (field and len(field) >= 2 and field[0] == "examples" and isinstance(field[1], int)):
        return error
    file_names = [e.name for e in pose_space.examples]
    name = names[field[1]] if field[1] < len(names) else None
    rest = field[2:] if name in file_names else ()
    fixed = ("examples", file_names.index(name), *rest) if name in file_names else ("examples",)
    out = type(error)(error.message, file=error.file, pointer=error.pointer, field=fixed)
    out.__cause__ = error.__cause__
    return out


def solve_pose_space(pose_space: PoseSpace, geometry: MeshGeometry, settings: SolverSettings, *,
                     axis_weights: np.ndarray | None = None, rows: np.ndarray | None = None,
                     progress: Callable[[float], None] | None = None) -> Solve:
    """Solve the pose space of ``geometry``'s examples.

    Parameters
    ----------
    pose_space : PoseSpace
    geometry : MeshGeometry, whose morph targets hold the examples' correctives
    settings : SolverSettings (validated here)
    axis_weights : (V, A) float32, required for weighted PSD (:func:`pose_axis_weights`)
    rows : (S,) int, the vertices weighted PSD solves (the others have no corrective); None: every vertex
    progress : callable, optional; fractions in [0, 1] from the per-vertex weighted solve

    Raises
    ------
    PsdError
        For a degenerate pose space or bad settings, with ``field`` naming where (no file: the caller knows it).
    """
    settings.validate()
    centers, names, targets = basis_examples(pose_space)
    if settings.method == "shepard":
        shepard.check_examples(centers, names)
        return Solve(names, centers, targets, settings)

    gram = m = None
    if isinstance(settings.sigma, str):  # leave-one-out needs the deltas' Gram matrix (only for "auto")
        gram, m = example_gram(geometry, targets)
    lo, hi = pose_space.box()  # where the amplification is measured: the axis ranges, and every example
    box = (np.minimum(lo, centers.min(axis=0)), np.maximum(hi, centers.max(axis=0))) if len(centers) else None
    try:
        system = rbf.factor_rbf(centers, kernel=settings.kernel, sigma=settings.sigma, smoothing=settings.smoothing,
                                polynomial=settings.polynomial, names=names, gram=gram, m=m or 0, box=box)
    except PsdError as e:
        raise _example_field(e, names, pose_space) from None
    resolved = settings.replace(sigma=float(system.sigma))
    warnings = list(system.diagnostics.warnings)
    if not settings.weighted:
        return Solve(names, centers, targets, resolved, system, diagnostics=system.diagnostics, warnings=warnings)

    if axis_weights is None:
        raise PsdError("weighted PSD needs per-vertex axis weights (pose_axis_weights)")
    rows = np.arange(geometry.vertex_count) if rows is None else np.asarray(rows, dtype=np.int64)
    position_deltas = geometry.targets
    normal_deltas = geometry.normal_deltas()

    def take(index: np.ndarray) -> np.ndarray:
        """(N, n, 6) float64: position and normal deltas of the examples at vertices ``rows[index]``."""
        vertices = rows[index]
        out = np.zeros((len(targets), len(vertices), 6))
        for k, t in enumerate(targets):
            if t >= 0:
                out[k, :, :3] = position_deltas[t, vertices]
                out[k, :, 3:] = normal_deltas[t, vertices]
        return out

    aw = np.asarray(axis_weights, np.float32)[rows]
    coefficients = wpsd.solve_weighted(centers, take, aw, kernel=settings.kernel, sigma=resolved.sigma,
                                       smoothing=settings.smoothing, polynomial=settings.polynomial, names=names,
                                       report=warnings, progress=progress, channels=6)
    params = WeightedParams(centers.astype(np.float32), aw, settings.kernel, float(resolved.sigma), settings.polynomial)
    return Solve(names, centers, targets, resolved, system, params, np.ascontiguousarray(coefficients[:, :, :3]),
                 np.ascontiguousarray(coefficients[:, :, 3:]), rows, system.diagnostics, warnings)


def cardinal_weights(solve: Solve, u) -> np.ndarray:
    """Each basis function's weight at the normalised pose ``u``, ``(N,) float64``: the cardinal weights ``ℓ(u)``
    (RBF, and the plots of weighted PSD) or the normalised inverse-distance weights (Shepard)."""
    if solve.settings.method == "shepard":
        return shepard.shepard_activations(solve.centers, u, power=solve.settings.power)
    return rbf.cardinal_weights(solve.system, u)


def target_activations(solve: Solve, u, target_count: int) -> np.ndarray:
    """The morph-target activations of PSD at ``u``: each example's weight on its target, ``(T,) float32``
    (examples sharing a target add up; the implicit default's zero delta is no target)."""
    weights = cardinal_weights(solve, u)
    out = np.zeros(target_count, np.float64)
    real = solve.targets >= 0
    np.add.at(out, solve.targets[real], weights[real])
    return out.astype(np.float32)


def leave_one_out_error(solve: Solve, geometry: MeshGeometry) -> float | None:
    """Rippa's leave-one-out RMS error over every vertex coordinate (None for Shepard, or where undefined); computed
    on demand through the Gram matrix of the deltas (``psd info``, the viewer)."""
    if solve.system is None:
        return None
    if solve.diagnostics is not None and solve.diagnostics.loo_error is not None:
        return solve.diagnostics.loo_error
    gram, m = example_gram(geometry, solve.targets)
    return solve.system.leave_one_out_rms(gram, m)
