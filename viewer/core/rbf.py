"""Pose-space RBF interpolation (Lewis et al. 2000), with the polynomial tail of Shape by Example (Sloan et al. 2001).

The system, for N examples at poses ``x_k`` with values ``D`` (N, M)::

    A = [ Ψ + sλI   P ]        Ψ_ij = ψ(‖x_i − x_j‖),  P_i = [1, x_i1 .. x_iD] (degree 1), [1] (degree 0)
        [ Pᵀ        0 ]        A [w; b] = [D; 0]

``s`` is the kernel's definiteness sign (``Kernel.definiteness`` in ``viewer.core.kernels``: −1 for linear and
multiquadric, +1 otherwise) so that smoothing ``λ > 0`` always regularises.

**Lagrange (cardinal) form** (Sloan, Rose, Cohen 2001; what the rig evaluates): A is factored once
(:func:`factor_rbf`, float64) and nothing is solved per value column. Per frame the cardinal weights are
``ℓ(x) = (A⁻¹ a(x))[:N]`` with ``a(x) = [ψ(‖x − x_k‖) ..., 1, x_1 .. x_D]`` (:func:`cardinal_weights`), and the
interpolant is ``d(x) = Σ_k ℓ_k(x) D_k``: the stored values are the example values themselves, exact at the examples
in float32 and never larger than ``Σ|ℓ_k| · max|D|``, whatever the condition number.

``sigma="auto"`` picks σ by leave-one-out cross-validation with Rippa's closed form, through the Gram matrix
``D Dᵀ`` only (docs/interpolation.md).
"""

from __future__ import annotations

import dataclasses
import warnings as _warnings
from dataclasses import field

import numpy as np
import scipy.linalg

from viewer.core import parallel
from viewer.core.kernels import KERNELS
from viewer.core.posespace import EXAMPLE_LIMIT, SolverSettings
from viewer.errors import PsdError

# Two examples closer than this (normalised pose units) make Ψ numerically singular: refused unless smoothing > 0.
MIN_EXAMPLE_DISTANCE = 1e-6
# A 2-norm condition number above this loses more than ~10 of float64's ~16 digits: warn.
CONDITION_WARN = 1e10
# Above this (about 1/ε of float64) the cardinal weights have no correct digits: the solve is refused.
CONDITION_REFUSE = 1e15
# The amplification of the interpolation: the largest Σ_k |ℓ_k(x)| over the pose box (the Lebesgue constant, sampled
# at the examples, midway to each one's nearest neighbour and at AMPLIFICATION_PROBES seeded random poses). The
# corrective at a pose is at most this times the largest sculpted delta. Measured: 1.8-3.3 on the bundled rigs at
# their own settings, 30-42 with kernels much wider than the example spacing; two examples 1e-5 apart gave 3.5e4
# (vertices 480 units off at a pose between the examples). Warn above the first, refuse above the second.
AMPLIFICATION_WARN = 100.0
AMPLIFICATION_REFUSE = 1000.0
AMPLIFICATION_PROBES = 256

# Errors about the pose space name their field in the pose space's own terms (``PsdError.field``); the math does not
# know the file. ``viewer.io.rig_format.field_pointer`` turns a field into a JSON pointer.
EXAMPLES_FIELD = ("examples",)


def solver_field(name: str) -> tuple[str, str]:
    """The field of a solver setting: ``solver_field("sigma") == ("solver", "sigma")``."""
    return ("solver", name)


# A relative residual ‖A A⁻¹ − I‖_F / √(N + P) above this means the factorisation did not invert its own system: warn.
RESIDUAL_WARN = 1e-6
# Per-vertex coefficients (weighted PSD, ``viewer.core.wpsd``) this many times larger than the values they reproduce
# cancel when summed in float32 on the GPU (~7 digits): fewer than ~3 digits of the displacement survive. Warn.
FLOAT32_GAIN_WARN = 1e4
# "auto" σ is searched in this range, as multiples of the median nearest-neighbour distance of the examples.
AUTO_SIGMA_RANGE = (0.05, 20.0)
# Points of the coarse log-spaced grid that brackets the bounded scalar search.
AUTO_SIGMA_GRID = 25
# A Rippa denominator (A⁻¹)_kk this small relative to max |A⁻¹| means the reduced system is singular: LOO undefined.
LOO_DENOMINATOR_EPS = 1e-13


@dataclasses.dataclass
class SolveDiagnostics:
    """What the solve found out about itself.

    condition_number : 2-norm condition number of the (augmented) system matrix
    relative_residual : ‖A A⁻¹ − I‖_F / √(N + P) of the factorisation (how well the inverse inverts A)
    sigma_chosen_by_loo : True when ``sigma="auto"`` chose σ
    loo_error : leave-one-out RMS error over all examples and all M columns (None when N < 2 or undefined)
    warnings : human-readable findings (near-duplicates with smoothing, conditioning, ill-posed kernel choice)
    nearest_pair : (name_a, name_b, distance) of the two closest examples, None when N < 2
    amplification : the largest Σ|ℓ_k(x)| found over the pose box (:func:`amplification`); None when not measured
    """

    condition_number: float
    relative_residual: float
    sigma_chosen_by_loo: bool = False
    loo_error: float | None = None
    warnings: list[str] = field(default_factory=list)
    nearest_pair: tuple[str, str, float] | None = None
    amplification: float | None = None


# --------------------------------------------------------------------------------------------------------- pieces


def polynomial_size(polynomial: int, dims: int) -> int:
    """Number P of polynomial basis functions: 0, 1 or ``dims + 1``."""
    return 0 if polynomial < 0 else (1 if polynomial == 0 else dims + 1)


def polynomial_basis(x: np.ndarray, polynomial: int) -> np.ndarray:
    """The polynomial basis ``[1, x_1 .. x_D]`` (degree 1), ``[1]`` (degree 0), ``[]`` (−1).

    Parameters
    ----------
    x : (Q, D) float

    Returns
    -------
    (Q, P) same float dtype as ``x``
    """
    x = np.asarray(x)
    ones = np.ones((len(x), 1), dtype=x.dtype)
    if polynomial < 0:
        return ones[:, :0]
    if polynomial == 0:
        return ones
    return np.concatenate([ones, x], axis=1)


def pairwise_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances ``‖a_i − b_j‖``: (Q, D), (N, D) → (Q, N), computed from differences (no cancellation)."""
    diff = np.asarray(a)[:, None, :] - np.asarray(b)[None, :, :]
    return np.sqrt(np.einsum("qnd,qnd->qn", diff, diff))


def system_matrix(centers: np.ndarray, *, kernel: str, sigma: float, smoothing: float, polynomial: int) -> np.ndarray:
    """The (augmented) interpolation matrix ``[[Ψ + sλI, P], [Pᵀ, 0]]``.

    Parameters
    ----------
    centers : (N, D) float64

    Returns
    -------
    (N + P, N + P) float64, symmetric
    """
    centers = np.asarray(centers, dtype=np.float64)
    n, d = centers.shape
    psi = KERNELS[kernel](pairwise_distances(centers, centers), sigma)
    psi[np.diag_indices(n)] += KERNELS[kernel].definiteness * smoothing
    p = polynomial_basis(centers, polynomial)
    k = p.shape[1]
    out = np.zeros((n + k, n + k))
    out[:n, :n] = psi
    out[:n, n:] = p
    out[n:, :n] = p.T
    return out


def _example_names(names, n: int) -> list[str]:
    if names is None:
        return [f"example {i}" for i in range(n)]
    names = [str(s) for s in names]
    if len(names) != n:
        raise PsdError(f"{len(names)} example names for {n} examples, expected one name per example")
    return names


def validate_pose_space(centers, *, names=None, kernel: str, sigma, smoothing: float, polynomial: int):
    """Check the examples and options shared by plain and weighted PSD.

    Raises :class:`PsdError` for non-finite poses, zero examples, too few examples for the polynomial, examples
    that do not span the polynomial's dimensions, bad options, or near-duplicate examples without smoothing.

    Returns
    -------
    centers : (N, D) float64
    names : list of N str
    nearest_pair : (name_a, name_b, distance) or None
    warnings : list of str
    """
    SolverSettings(kernel=kernel, sigma=sigma, smoothing=smoothing, polynomial=polynomial).validate()
    centers = np.asarray(centers, dtype=np.float64)
    if centers.ndim != 2:
        raise PsdError(f"example poses have shape {centers.shape}, expected (N, D)")
    n, d = centers.shape
    if n < 1:
        raise PsdError("the pose space has no examples, expected at least 1", field=EXAMPLES_FIELD)
    names = _example_names(names, n)
    bad = np.flatnonzero(~np.isfinite(centers).all(axis=1))
    if bad.size:
        raise PsdError(f"example {names[bad[0]]!r} (index {bad[0]}) has a non-finite pose {centers[bad[0]].tolist()}",
                       field=EXAMPLES_FIELD)
    far = np.flatnonzero((np.abs(centers) > EXAMPLE_LIMIT).any(axis=1))
    if far.size:
        k = int(far[0])
        raise PsdError(f"example {names[k]!r} lies {np.abs(centers[k]).max():.3g} axis ranges from the "
                       f"default pose, expected at most {EXAMPLE_LIMIT:g}: a pose value far outside its axis range "
                       "(a typo, or the wrong units)", field=EXAMPLES_FIELD + (k, "pose"))
    p = polynomial_size(polynomial, d)
    if n < p:
        raise PsdError(f"{n} examples cannot fit a degree-{polynomial} polynomial in {d} dimensions, "
                       f"expected at least {p} examples (or a lower polynomial degree)",
                       field=solver_field("polynomial"))
    if polynomial == 1 and d > 0:
        rank = np.linalg.matrix_rank(polynomial_basis(centers, 1))
        if rank < p:
            raise PsdError(f"the examples span only {rank - 1} of the {d} pose dimensions (they lie on a line or "
                           f"plane, or an axis has no example away from 0): a degree-1 polynomial is not determined, "
                           f"expected polynomial 0 or -1, or examples along every axis",
                           field=solver_field("polynomial"))
    warnings: list[str] = []
    nearest = None
    if n >= 2:
        dist = pairwise_distances(centers, centers)
        dist[np.diag_indices(n)] = np.inf
        i, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
        i, j = min(i, j), max(i, j)
        nearest = (names[i], names[j], float(dist[i, j]))
        close = int(np.count_nonzero(np.triu(dist < MIN_EXAMPLE_DISTANCE, 1)))
        if close:
            what = (f"examples {names[i]!r} and {names[j]!r} are {dist[i, j]:.3g} apart, closer than "
                    f"{MIN_EXAMPLE_DISTANCE:g} normalised units" + (f" ({close} such pairs)" if close > 1 else ""))
            if smoothing <= 0:
                raise PsdError(what + ": the interpolation matrix is singular; remove or move one of them, "
                               "or set smoothing > 0 to regularise", field=EXAMPLES_FIELD)
            warnings.append(what + f"; smoothing {smoothing:g} blends them")
    if polynomial < KERNELS[kernel].min_polynomial:
        need = KERNELS[kernel].min_polynomial
        warnings.append(f"kernel {kernel!r} is only conditionally positive definite: polynomial >= {need} is the "
                        f"well-posed choice (got {polynomial}); the solve may be singular or oscillate")
    return centers, names, nearest, warnings


def _factor_and_solve(a: np.ndarray, rhs: np.ndarray, *, spd: bool) -> np.ndarray:
    """One factorisation of ``a`` shared by all columns of ``rhs``; Cholesky where ``a`` is SPD, else LU."""
    with _warnings.catch_warnings():
        _warnings.simplefilter("error", scipy.linalg.LinAlgWarning)
        try:
            if spd:
                try:
                    return scipy.linalg.cho_solve(scipy.linalg.cho_factor(a, check_finite=False), rhs,
                                                  check_finite=False)
                except np.linalg.LinAlgError:
                    pass  # not numerically SPD (e.g. σ far too wide): LU below
            return scipy.linalg.lu_solve(scipy.linalg.lu_factor(a, check_finite=False), rhs, check_finite=False)
        except (np.linalg.LinAlgError, scipy.linalg.LinAlgWarning, ValueError):
            return np.full_like(rhs, np.nan)


def _rippa(a: np.ndarray, n: int, gram: np.ndarray, m: int) -> float:
    """Mean squared leave-one-out error from Rippa's closed form, via an SVD of ``a`` (inf where undefined).

    ``gram = D Dᵀ`` (N, N) lets the cost run in O(N³) whatever M is: ‖c_k‖² = (A⁻¹)_k,:N · G · (A⁻¹)_k,:Nᵀ.
    """
    try:
        u, s, vt = np.linalg.svd(a)
    except np.linalg.LinAlgError:
        return np.inf
    if not np.isfinite(s).all() or s[-1] <= 0 or s[0] / s[-1] > CONDITION_WARN:
        return np.inf
    inv = (vt.T / s) @ u.T
    rows = inv[:n, :n]
    denom = np.diag(inv)[:n]
    if np.any(np.abs(denom) <= LOO_DENOMINATOR_EPS * np.abs(inv).max()):
        return np.inf
    norms = np.einsum("ki,ij,kj->k", rows, gram, rows)
    return float(np.sum(norms / denom**2) / (n * m))


def _median_nearest_distance(centers: np.ndarray) -> float:
    dist = pairwise_distances(centers, centers)
    dist[np.diag_indices(len(centers))] = np.inf
    nearest = dist.min(axis=1)
    nearest = nearest[nearest >= MIN_EXAMPLE_DISTANCE]
    return float(np.median(nearest)) if nearest.size else 0.0


def choose_sigma(centers: np.ndarray, gram: np.ndarray, m: int, *, kernel: str, smoothing: float, polynomial: int):
    """σ minimising the mean squared LOO error over all M columns: coarse log grid, then a bounded search.

    Parameters
    ----------
    centers : (N, D) float64
    gram : (N, N) float64, ``D Dᵀ`` of the example values (the only thing LOO needs of them)
    m : int, the number of value columns

    Returns
    -------
    sigma : float, or None when LOO is undefined everywhere in the range
    cost : float, the mean squared LOO error at ``sigma``
    """
    n = len(centers)
    h = _median_nearest_distance(centers)
    if h <= 0:
        return None, np.inf
    gram = np.asarray(gram, np.float64)

    def cost(log_sigma: float) -> float:
        a = system_matrix(centers, kernel=kernel, sigma=float(np.exp(log_sigma)), smoothing=smoothing,
                          polynomial=polynomial)
        return _rippa(a, n, gram, m)

    grid = np.linspace(np.log(AUTO_SIGMA_RANGE[0] * h), np.log(AUTO_SIGMA_RANGE[1] * h), AUTO_SIGMA_GRID)
    costs = np.array([cost(g) for g in grid])
    if not np.isfinite(costs).any():
        return None, np.inf
    best = int(np.argmin(costs))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    # (imported here: only sigma="auto" needs it, and it costs 0.1 s to import)
    import scipy.optimize

    result = scipy.optimize.minimize_scalar(cost, bounds=(lo, hi), method="bounded",
                                            options={"xatol": 1e-3})
    if np.isfinite(result.fun) and result.fun <= costs[best]:
        return float(np.exp(result.x)), float(result.fun)
    return float(np.exp(grid[best])), float(costs[best])


# --------------------------------------------------------------------------------------------------------- solve


@dataclasses.dataclass
class RbfSystem:
    """A factored RBF system: everything the cardinal weights need, nothing per value column.

    centers : (N, D) float64 example poses (normalised units)
    inverse : (N + P, N + P) float64, ``A⁻¹`` (symmetric, as ``A`` is)
    kernel, sigma, smoothing, polynomial : as :func:`factor_rbf`, with σ resolved to a number (1.0 for kernels
        without a shape parameter)
    names : N str
    diagnostics : SolveDiagnostics (``loo_error`` only when a Gram matrix was given)
    """

    centers: np.ndarray
    inverse: np.ndarray
    kernel: str
    sigma: float
    smoothing: float
    polynomial: int
    names: list[str]
    diagnostics: SolveDiagnostics

    @property
    def matrix(self) -> np.ndarray:
        """``A`` itself, rebuilt from the settings, ``(N + P, N + P) float64``."""
        return system_matrix(self.centers, kernel=self.kernel, sigma=self.sigma, smoothing=self.smoothing,
                             polynomial=self.polynomial)

    def leave_one_out_rms(self, gram: np.ndarray, m: int) -> float | None:
        """Rippa's leave-one-out RMS error for values with Gram matrix ``gram = D Dᵀ`` over ``m`` columns (None where
        it is undefined: fewer than 2 examples, a singular reduced system)."""
        n = len(self.centers)
        if n < 2 or m < 1:
            return None
        cost = _rippa(self.matrix, n, np.asarray(gram, np.float64), m)
        return float(np.sqrt(cost)) if np.isfinite(cost) else None


def _resolve_sigma(centers, gram, m, *, kernel, sigma, smoothing, polynomial, warnings):
    """σ as a number: the given one, or leave-one-out's choice for ``"auto"``. Returns (sigma, loo_mse, by_loo)."""
    n = len(centers)
    if not isinstance(sigma, str):
        return float(sigma), None, False
    if not KERNELS[kernel].shaped:
        warnings.append(f"sigma 'auto' has no effect on kernel {kernel!r} (it has no shape parameter): sigma = 1")
        return 1.0, None, False
    if n < 2:
        warnings.append("sigma 'auto' needs at least 2 examples for leave-one-out: sigma = 1")
        return 1.0, None, False
    if gram is None:
        raise PsdError("sigma 'auto' needs the examples' values (their Gram matrix) for leave-one-out",
                       field=solver_field("sigma"))
    chosen, loo_mse = choose_sigma(centers, gram, m, kernel=kernel, smoothing=smoothing, polynomial=polynomial)
    if chosen is None:
        warnings.append("sigma 'auto': leave-one-out is undefined or ill-conditioned for every sigma in "
                        f"{AUTO_SIGMA_RANGE[0]:g}..{AUTO_SIGMA_RANGE[1]:g} x the example spacing: sigma = 1")
        return 1.0, None, False
    return chosen, loo_mse, True


def _invert(a: np.ndarray, *, spd: bool) -> np.ndarray:
    """``A⁻¹`` from one factorisation (Cholesky where A is SPD, else LU); NaN where A is numerically singular."""
    return _factor_and_solve(a, np.eye(len(a)), spd=spd)


def amplification(system: "RbfSystem", box: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[float, np.ndarray]:
    """The largest ``Σ_k |ℓ_k(x)|`` over probe poses, and the pose where it was found.

    Probes: the examples, the midpoint from each example to its nearest neighbour, and
    :data:`AMPLIFICATION_PROBES` poses drawn (fixed seed) uniformly from ``box`` (``(lo, hi)`` in normalised units,
    default the examples' bounding box). Cheap: ``O((N + probes) · N²)``, no per-vertex work.
    """
    centers = system.centers
    n, d = centers.shape
    lo, hi = (centers.min(axis=0), centers.max(axis=0)) if box is None else (np.asarray(box[0], float),
                                                                              np.asarray(box[1], float))
    rng = np.random.default_rng(20000)
    probes = [centers, rng.uniform(lo, hi, (AMPLIFICATION_PROBES, d)) if d else np.zeros((0, 0))]
    if n > 1:
        dist = pairwise_distances(centers, centers)
        dist[np.diag_indices(n)] = np.inf
        probes.append(0.5 * (centers + centers[np.argmin(dist, axis=1)]))
    x = np.vstack([p for p in probes if p.size]) if d else np.zeros((1, 0))
    total = np.abs(cardinal_weights(system, x)).sum(axis=1)
    k = int(np.argmax(total))
    return float(total[k]), x[k]


def factor_rbf(centers, *, kernel: str = "gaussian", sigma: float | str = 1.0, smoothing: float = 0.0,
               polynomial: int = -1, names=None, gram: np.ndarray | None = None, m: int = 0,
               box: tuple[np.ndarray, np.ndarray] | None = None) -> RbfSystem:
    """Validate the examples and settings and factor the (augmented) system once.

    Parameters
    ----------
    centers : (N, D) float, example poses in normalised units
    kernel : str, a key of ``viewer.core.kernels.KERNELS``
    sigma : float > 0 or ``"auto"`` (leave-one-out choice, which needs ``gram``; kernels without a shape parameter
        use 1 and warn)
    smoothing : float λ ≥ 0, added with the kernel's definiteness sign to the diagonal of Ψ
    polynomial : −1 none, 0 constant, 1 affine tail ``[1, x_1 .. x_D]``
    names : N example names for messages (default ``"example k"``)
    gram : (N, N) float, ``D Dᵀ`` of the example values, optional: needed for ``sigma="auto"``, and gives the
        leave-one-out error in the diagnostics
    m : int, the number of value columns behind ``gram``
    box : (lo, hi) of the pose space in normalised units, where the amplification is measured (default: the
        examples' bounding box)

    Returns
    -------
    RbfSystem
        The inverse and the diagnostics; the interpolant of values ``D`` (N, M) is
        ``cardinal_weights(system, x) @ D``.

    Raises
    ------
    PsdError
        As :func:`validate_pose_space`, for a numerically singular system, and for one whose result would be
        meaningless: condition above :data:`CONDITION_REFUSE`, or amplification above
        :data:`AMPLIFICATION_REFUSE` (with the nearest pair, and the advice: smoothing, σ).
    """
    with parallel.one_blas_thread():  # (N + P)-sized algebra: BLAS threads only wait for each other
        return _factor_rbf(centers, kernel=kernel, sigma=sigma, smoothing=smoothing, polynomial=polynomial,
                           names=names, gram=gram, m=m, box=box)


def _factor_rbf(centers, *, kernel, sigma, smoothing, polynomial, names, gram, m, box) -> RbfSystem:
    centers, names, nearest, warnings = validate_pose_space(centers, names=names, kernel=kernel, sigma=sigma,
                                                            smoothing=smoothing, polynomial=polynomial)
    n = len(centers)
    smoothing = float(smoothing)
    sigma, loo_mse, by_loo = _resolve_sigma(centers, gram, m, kernel=kernel, sigma=sigma, smoothing=smoothing,
                                            polynomial=polynomial, warnings=warnings)
    a = system_matrix(centers, kernel=kernel, sigma=sigma, smoothing=smoothing, polynomial=polynomial)
    p = a.shape[0] - n
    inverse = _invert(a, spd=p == 0 and KERNELS[kernel].positive_definite)
    cond = float(np.linalg.cond(a)) if np.isfinite(a).all() else float("inf")
    if not np.isfinite(inverse).all():
        raise PsdError(f"the interpolation system is singular (condition number {cond:.3g}) for kernel {kernel!r}, "
                       f"sigma {sigma:g}, polynomial {polynomial}: expected distinct examples and a well-posed kernel "
                       f"choice; set smoothing > 0 or change sigma/polynomial",
                       field=solver_field("sigma"))
    residual = float(np.linalg.norm(a @ inverse - np.eye(len(a))) / np.sqrt(len(a)))
    if cond > CONDITION_WARN:
        if KERNELS[kernel].shaped:
            advice = (f"the {kernel} kernel is too wide for the example spacing: lower sigma (now {sigma:g}) "
                      "or set smoothing > 0")
        else:
            advice = "examples are too close together for this kernel: set smoothing > 0 or move examples apart"
        if cond > CONDITION_REFUSE:
            raise _meaningless(f"condition number {cond:.3g} exceeds {CONDITION_REFUSE:g}", kernel, sigma, smoothing,
                               nearest)
        warnings.append(f"condition number {cond:.3g} exceeds {CONDITION_WARN:g}: {advice}{_nearest_text(nearest)}")
    if residual > RESIDUAL_WARN:
        warnings.append(f"relative residual {residual:.3g} exceeds {RESIDUAL_WARN:g}: the solve is inaccurate")
    system = RbfSystem(centers=centers, inverse=inverse, kernel=kernel, sigma=sigma, smoothing=smoothing,
                       polynomial=int(polynomial), names=names, diagnostics=None)
    amp, where = amplification(system, box)
    if not np.isfinite(amp) or amp > AMPLIFICATION_REFUSE:
        raise _meaningless(f"the interpolation amplifies the sculpted deltas up to {amp:.3g}x (at normalised pose "
                           f"{np.round(where, 4).tolist()}), over {AMPLIFICATION_REFUSE:g}x", kernel, sigma, smoothing,
                           nearest)
    if amp > AMPLIFICATION_WARN:
        warnings.append(f"the interpolation amplifies the sculpted deltas up to {amp:.3g}x between the examples "
                        f"(over {AMPLIFICATION_WARN:g}x): correctives may overshoot; set smoothing > 0"
                        + (f" or lower sigma (now {sigma:g})" if KERNELS[kernel].shaped else "")
                        + _nearest_text(nearest))
    if loo_mse is None and gram is not None and n >= 2 and m:
        cost = _rippa(a, n, np.asarray(gram, np.float64), m)
        loo_mse = cost if np.isfinite(cost) else None
    system.diagnostics = SolveDiagnostics(condition_number=cond, relative_residual=residual,
                                          sigma_chosen_by_loo=by_loo,
                                          loo_error=None if loo_mse is None else float(np.sqrt(loo_mse)),
                                          warnings=warnings, nearest_pair=nearest, amplification=amp)
    return system


def _nearest_text(nearest) -> str:
    return f"; nearest examples {nearest[0]!r} and {nearest[1]!r} are {nearest[2]:.3g} apart" if nearest else ""


def _meaningless(what: str, kernel: str, sigma: float, smoothing: float, nearest) -> PsdError:
    """The refusal of a solve whose result would be meaningless, with what to change."""
    advice = ["set smoothing > 0 (1e-6 and up regularises)" if smoothing <= 0 else
              f"raise smoothing (now {smoothing:g})"]
    if KERNELS[kernel].shaped:
        advice.append(f"lower sigma (now {sigma:g})")
    if nearest:
        advice.append(f"remove or merge one of the nearest examples {nearest[0]!r} and {nearest[1]!r} "
                      f"({nearest[2]:.3g} apart)")
    return PsdError(f"{what}: the interpolated correctives would be meaningless; " + ", or ".join(advice),
                    field=solver_field("smoothing"))


# ---------------------------------------------------------------------------------------------------- per frame


def rbf_activations(params, x) -> np.ndarray:
    """Activations ``[ψ(‖x − x_k‖) for k < N, 1, x_1 .. x_D]`` (the polynomial part only when polynomial ≥ 0).

    Parameters
    ----------
    params : RbfSystem, or any object with ``centers`` (N, D), ``kernel``, ``sigma``, ``polynomial``
    x : (D,) or (Q, D) float, pose(s) in normalised units

    Returns
    -------
    (N + P,) or (Q, N + P) float64
    """
    centers = np.asarray(params.centers, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    single = x.ndim == 1
    q = x.reshape(1, -1) if single else x
    if q.ndim != 2 or q.shape[1] != centers.shape[1]:
        raise PsdError(f"pose has shape {x.shape}, expected ({centers.shape[1]},) or (Q, {centers.shape[1]})")
    psi = KERNELS[params.kernel](pairwise_distances(q, centers), float(params.sigma))
    out = np.concatenate([psi, polynomial_basis(q, int(params.polynomial))], axis=1)
    return out[0] if single else out


def cardinal_weights(system: RbfSystem, x) -> np.ndarray:
    """The cardinal (Lagrange) weights ``ℓ(x) = (A⁻¹ a(x))[:N]``: 1 at its own example, 0 at the others, and
    ``d(x) = Σ_k ℓ_k(x) D_k`` for any example values ``D``.

    Parameters
    ----------
    system : RbfSystem
    x : (D,) or (Q, D) float, pose(s) in normalised units

    Returns
    -------
    (N,) or (Q, N) float64
    """
    n = len(system.centers)
    weights = rbf_activations(system, x) @ system.inverse[:, :n]  # A is symmetric: (A⁻¹ a)ᵀ = aᵀ A⁻¹
    if system.smoothing == 0 and n:
        exact_at_examples(system.centers, x, weights)
    return weights


def exact_at_examples(centers: np.ndarray, x, weights: np.ndarray) -> None:
    """Set the weights of a pose equal to an example's centre to exactly 1 there and 0 elsewhere, in place.

    Interpolation makes ``ℓ_k(x_j) = δ_kj`` mathematically; solved in floating point the other weights come out
    as round-off (1e-17), never exactly 0, so every corrective would still be blended (and read, on the GPU) at a
    pose that shows one. Only for interpolating systems: smoothing λ > 0 does not reproduce the examples.

    centers : (N, D); x : (D,) or (Q, D); weights : (N,) or (Q, N), as :func:`cardinal_weights` returns them
    """
    d = np.shape(centers)[1]
    if d == 0:  # no axes: one pose, one example (duplicates are refused without smoothing)
        return
    if np.ndim(x) == 1:  # one pose (every frame of the viewer): the fewest array operations
        hit = np.flatnonzero((centers == x).all(axis=1))
        if len(hit):
            weights[:] = 0.0
            weights[hit[0]] = 1.0
        return
    q = np.asarray(x, np.float64).reshape(-1, d)
    hit = (q[:, None, :] == np.asarray(centers, np.float64)[None]).all(axis=2)  # (Q, N); at most one per row
    rows = np.flatnonzero(hit.any(axis=1))
    if not len(rows):
        return
    w = weights.reshape(len(q), -1)
    w[rows] = 0.0
    w[rows, hit[rows].argmax(axis=1)] = 1.0
