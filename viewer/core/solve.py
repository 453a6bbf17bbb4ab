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
    targets : N tuples, the morph targets holding each example's delta (summed); () for the implicit default
    settings : the solver settings with σ resolved to a number
    system : the factored RBF system (plain RBF; weighted PSD keeps it for the activation plots); None for Shepard
    weighted : weighted PSD's per-row kernel inputs, and its per-row coefficients ``(S, C, 3) float32``
    rows : (S,) int64, the vertices that have a row of weighted coefficients
    """

    names: list[str]
    centers: np.ndarray
    targets: list[tuple[int, ...]]
    settings: SolverSettings
    system: rbf.RbfSystem | None = None
    weighted: WeightedParams | None = None
    weighted_coefficients: np.ndarray | None = None
    weighted_normal_coefficients: np.ndarray | None = None
    rows: np.ndarray | None = None
    diagnostics: rbf.SolveDiagnostics | None = None
    warnings: list[str] = dataclasses.field(default_factory=list)

    def __post_init__(self) -> None:
        for a in (self.centers, self.weighted_coefficients, self.weighted_normal_coefficients):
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


def basis_examples(pose_space: PoseSpace) -> tuple[np.ndarray, list[str], list[tuple[int, ...]]]:
    """The examples as the solve sees them, with the implicit zero example at the default pose first when no example
    sits there.

    Returns
    -------
    centers : (N, A) float64 normalised poses
    names : N str
    targets : N tuples of the morph targets holding each example's delta (summed: one per mesh it moves); the
        implicit default has none
    """
    centers = pose_space.example_centers()
    names = [e.name for e in pose_space.examples]
    targets = [tuple(int(t) for t in e.targets) for e in pose_space.examples]
    if not len(centers) or np.min(np.linalg.norm(centers, axis=1)) > IMPLICIT_DEFAULT_TOLERANCE:
        centers = np.vstack([np.zeros((1, len(pose_space.axes))), centers])
        names = [IMPLICIT_DEFAULT_NAME] + names
        targets = [()] + targets
    return centers, names, targets


def example_deltas(geometry: MeshGeometry, targets: tuple[int, ...], vertices=slice(None), *,
                   normals: bool = False) -> np.ndarray:
    """An example's delta at ``vertices``: the sum of its targets' (position, or with ``normals`` the normal)
    deltas, ``(n, 3) float64``; zero for the implicit default (no targets)."""
    source = geometry.normal_deltas() if normals else geometry.targets
    first = source[0, vertices] if len(source) else np.zeros((0, 3))
    out = np.zeros(np.shape(first), np.float64)
    for t in targets:
        out += source[t, vertices]
    return out


def example_gram(geometry: MeshGeometry, targets) -> tuple[np.ndarray, int]:
    """``D Dᵀ`` of the examples' position deltas (``targets``: per example the tuple of its morph targets, summed;
    the implicit default's row is zero), and the column count 3V.

    Accumulated in float64 from float32 products over chunks of columns: no V-sized float64 copy.
    """
    n = len(targets)
    gram = np.zeros((n, n))
    real = [k for k, ts in enumerate(targets) if len(ts)]
    deltas = geometry.targets  # (T, V, 3)
    v = geometry.vertex_count
    step = max(1, GRAM_CHUNK // 3)
    for v0 in range(0, v, step):
        if not real:
            break
        rows = []
        for k in real:
            ts = targets[k]
            block = deltas[ts[0], v0:v0 + step]
            for t in ts[1:]:
                block = block + deltas[t, v0:v0 + step]
            rows.append(block.reshape(-1))
        block = np.stack(rows)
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
    if not pose_space.examples:  # a driver with no examples yet: the default pose alone, which moves nothing
        return Solve(names, centers, targets, settings)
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
        for k, ts in enumerate(targets):
            for t in ts:
                out[k, :, :3] += position_deltas[t, vertices]
                out[k, :, 3:] += normal_deltas[t, vertices]
        return out

    aw = np.array(np.asarray(axis_weights, np.float32)[rows])
    # A vertex the examples move but no axis's joint weighs (a neighbour of the sculpt, bound to another joint only)
    # would see every example at distance 0, a singular system: it measures the pose with every axis of the driver
    # instead, as plain PSD does.
    aw[aw.sum(axis=1) == 0] = 1.0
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
    if solve.system is None:  # no examples: the implicit default pose has all the weight (and no target)
        return np.ones(len(solve.names))
    return rbf.cardinal_weights(solve.system, u)


def target_activations(solve: Solve, u, target_count: int) -> np.ndarray:
    """The morph-target activations of PSD at ``u``: each example's weight on each of its targets, ``(T,) float32``
    (examples sharing a target add up; the implicit default's zero delta is no target)."""
    return _scatter(solve, cardinal_weights(solve, u), np.zeros(target_count, np.float64)).astype(np.float32)


def _scatter(solve: Solve, weights: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Add each basis function's weight onto each of its example's targets in ``out`` (float64), and return it."""
    for w, ts in zip(weights, solve.targets):
        for t in ts:
            out[t] += w
    return out


@dataclasses.dataclass
class RigSolve:
    """Every driver of a rig solved, each over its own axes (docs/rig-format.md: the correctives add up).

    drivers : each driver's :class:`Solve`, in driver order
    driver_names : their names
    axis_index : per driver, the positions of its axes in the pose space's axes (``PoseSpace.driver_axes``)
    weighted, weighted_coefficients, weighted_normal_coefficients, rows : weighted PSD of the whole rig (every driver's
        per-vertex systems in one set of rows, :func:`combine_weighted`), None otherwise
    """

    drivers: list[Solve]
    driver_names: list[str]
    axis_index: list[np.ndarray]
    weighted: WeightedParams | None = None
    weighted_coefficients: np.ndarray | None = None
    weighted_normal_coefficients: np.ndarray | None = None
    rows: np.ndarray | None = None
    # the last pose's cardinal_weights (not an init field: dataclasses.replace starts a new solve without it)
    _last_weights: tuple[bytes, list[np.ndarray]] | None = dataclasses.field(default=None, init=False, repr=False,
                                                                             compare=False)

    @property
    def names(self) -> list[str]:
        """Every basis function's example name (each driver's implicit default pose included), in driver order."""
        return [n for s in self.drivers for n in s.names]

    @property
    def settings(self) -> SolverSettings:
        """The first driver's resolved settings (a rig of one driver: its only ones)."""
        return self.drivers[0].settings

    def only(self) -> Solve:
        """The solve of a rig of one driver (the version-1 view: ``centers``, ``system``, ``targets``, ``method``)."""
        if len(self.drivers) != 1:
            raise PsdError(f"the rig has {len(self.drivers)} drivers ({', '.join(self.driver_names)}): expected one "
                           "here; each driver's solve is in RigSolve.drivers")
        return self.drivers[0]

    @property
    def centers(self) -> np.ndarray:
        return self.only().centers

    @property
    def system(self) -> rbf.RbfSystem | None:
        return self.only().system

    @property
    def targets(self) -> list[tuple[int, ...]]:
        return self.only().targets

    @property
    def method(self) -> str:
        """"shepard", "wpsd" or "rbf" of the first driver (every driver's: ``drivers[d].method``)."""
        return self.drivers[0].method if self.weighted is None else "wpsd"

    @property
    def diagnostics(self) -> rbf.SolveDiagnostics | None:
        """The diagnostics of a one-driver rig (each driver's are in :attr:`drivers`)."""
        return self.drivers[0].diagnostics if len(self.drivers) == 1 else None

    @property
    def warnings(self) -> list[str]:
        """The drivers' warnings, each naming its driver when there are several."""
        if len(self.drivers) == 1:
            return list(self.drivers[0].warnings)
        return [f"driver {name}: {w}" for name, s in zip(self.driver_names, self.drivers) for w in s.warnings]

    def cardinal_weights(self, u) -> list[np.ndarray]:
        """Each driver's basis weights at the full normalised pose ``u`` (``(A,)``), one read-only array per
        driver. The last pose's are kept: a frame of the viewer asks for them several times (the draw, the plots,
        the bars), each the same."""
        u = np.asarray(u, np.float64)
        key = u.tobytes()
        last = self._last_weights
        if last is not None and last[0] == key:
            return last[1]
        weights = [cardinal_weights(s, u[index]) for s, index in zip(self.drivers, self.axis_index)]
        for w in weights:
            w.flags.writeable = False
        self._last_weights = (key, weights)  # one assignment: a reader on another thread sees the old or the new
        return weights

    def target_activations(self, u, target_count: int) -> np.ndarray:
        """The morph-target activations of PSD at ``u``, every driver's added: ``(T,) float32``."""
        out = np.zeros(target_count, np.float64)
        for s, w in zip(self.drivers, self.cardinal_weights(u)):
            _scatter(s, w, out)
        return out.astype(np.float32)


def solve_rig(pose_space: PoseSpace, geometry: MeshGeometry, solvers: Sequence[SolverSettings], *,
              axis_weights: np.ndarray | None = None, rows_of: Callable[[int], np.ndarray | None] | None = None,
              progress: Callable[[float], None] | None = None) -> RigSolve:
    """Solve every driver of ``pose_space`` (``solvers``: one setting per driver) on ``geometry``.

    ``axis_weights`` (V, A) over every axis and ``rows_of(driver)`` (the vertices its examples move, None: all) are
    needed for weighted PSD, which then is the whole rig's (:func:`combine_weighted`). Errors name the driver's
    fields as the file has them (``("drivers", d, "examples", k)``, or version 1's ``("examples", k)``).
    """
    drivers, indices = [], []
    count = len(pose_space.drivers)
    for d in range(count):
        space = pose_space.driver_space(d)
        index = pose_space.driver_axes(d)
        aw = None if axis_weights is None else np.ascontiguousarray(np.asarray(axis_weights)[:, index])

        def step(fraction: float, d=d) -> None:
            if progress is not None:
                progress((d + fraction) / count)

        try:
            drivers.append(solve_pose_space(space, geometry, solvers[d], axis_weights=aw,
                                            rows=rows_of(d) if rows_of is not None else None,
                                            progress=step if progress is not None else None))
        except PsdError as e:
            if pose_space.version < 2 or not e.field:
                raise
            field = ("drivers", d, *e.field)
            out = type(e)(e.message if count == 1 else f"driver {space.drivers[0].name!r}: {e.message}",
                          file=e.file, pointer=e.pointer, field=field)
            raise out from None
        indices.append(index)
    result = RigSolve(drivers, [d.name for d in pose_space.drivers], indices)
    weighted = [s for s in drivers if s.weighted is not None]
    if weighted:
        combine_weighted(result, geometry.vertex_count, len(pose_space.axes))
    return result


def combine_weighted(result: RigSolve, vertex_count: int, axis_count: int) -> None:
    """Every driver's weighted per-vertex coefficients as one set of rows over one basis (in place on ``result``).

    The basis is every driver's kernel functions (each masked to its own axes, with its own σ), then one constant and
    one linear term per axis when the drivers' polynomial degree asks for them: the drivers' constants add up, and
    their linear terms are over disjoint axes. A vertex no driver stores has no row. One driver: its own solve as
    is. Drivers must agree on the kernel and the polynomial degree (the shader evaluates one of each); a driver
    without per-vertex weights cannot be combined (Shepard).
    """
    alive = [k for k, s in enumerate(result.drivers) if any(len(t) for t in s.targets)]  # no examples: adds nothing
    solves = [result.drivers[k] for k in alive]
    indices = [result.axis_index[k] for k in alive]
    names = [result.driver_names[k] for k in alive]
    if not solves:
        return
    if len(solves) == 1:
        s = solves[0]
        result.weighted, result.rows = s.weighted, s.rows
        result.weighted_coefficients, result.weighted_normal_coefficients = (s.weighted_coefficients,
                                                                             s.weighted_normal_coefficients)
        return
    plain = [n for n, s in zip(names, solves) if s.weighted is None]
    if plain:
        raise PsdError(f"weighted PSD needs every driver weighted (rbf with weighted: true); driver(s) "
                       f"{', '.join(plain)} are not: set weighted on every driver, or none",
                       field=("solver", "weighted"))
    kernels = {s.weighted.kernel for s in solves}
    degrees = {s.weighted.polynomial for s in solves}
    if len(kernels) > 1 or len(degrees) > 1:
        raise PsdError(f"weighted PSD across drivers needs one kernel and one polynomial degree; the drivers have "
                       f"kernels {', '.join(sorted(kernels))} and degrees {', '.join(map(str, sorted(degrees)))}",
                       field=("solver", "kernel"))
    degree = degrees.pop()
    n_total = sum(len(s.weighted.centers) for s in solves)
    p_total = (1 if degree >= 0 else 0) + (axis_count if degree == 1 else 0)
    rows = np.unique(np.concatenate([s.rows for s in solves])).astype(np.int64)
    slot = np.full(vertex_count, -1, np.int64)
    slot[rows] = np.arange(len(rows))
    coefficients = np.zeros((len(rows), n_total + p_total, 3), np.float32)
    normal_coefficients = np.zeros_like(coefficients)
    centers = np.zeros((n_total, axis_count), np.float32)
    masks = np.zeros((n_total, axis_count), np.float32)
    sigmas = np.zeros(n_total, np.float32)
    axis_weights = np.ones((len(rows), axis_count), np.float32)
    k0 = 0
    for s, index in zip(solves, indices):
        wp, n = s.weighted, len(s.weighted.centers)
        at = slot[s.rows]
        centers[k0:k0 + n][:, index] = wp.centers
        masks[k0:k0 + n][:, index] = 1.0
        sigmas[k0:k0 + n] = wp.sigma
        axis_weights[np.ix_(at, index)] = wp.axis_weights
        for out, own in ((coefficients, s.weighted_coefficients), (normal_coefficients, s.weighted_normal_coefficients)):
            out[at, k0:k0 + n] = own[:, :n]
            if degree >= 0:
                out[at, n_total] += own[:, n]
            if degree == 1:
                out[np.ix_(at, n_total + 1 + index)] = own[:, n + 1:]
        k0 += n
    result.weighted = WeightedParams(centers, axis_weights, solves[0].weighted.kernel, sigmas, degree, masks)
    result.rows = rows
    result.weighted_coefficients, result.weighted_normal_coefficients = coefficients, normal_coefficients


def leave_one_out_error(solve: Solve, geometry: MeshGeometry) -> float | None:
    """Rippa's leave-one-out RMS error over every vertex coordinate (None for Shepard, or where undefined); computed
    on demand through the Gram matrix of the deltas (``psd info``, the viewer)."""
    if solve.system is None:
        return None
    if solve.diagnostics is not None and solve.diagnostics.loo_error is not None:
        return solve.diagnostics.loo_error
    gram, m = example_gram(geometry, solve.targets)
    return solve.system.leave_one_out_rms(gram, m)
