"""The RBF interpolation the rig evaluates, the cardinal (Lagrange) form ``rbf.factor_rbf`` + ``cardinal_weights``,
against scipy.interpolate.RBFInterpolator, brute-force leave-one-out refits by scipy, and analytic truths.

The interpolant of example values ``D`` is ``ℓ(x) @ D`` (docs/interpolation.md); nothing here is solved by the
project's code twice: every reference is scipy's.
"""

import warnings

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator

from viewer.core import rbf
from viewer.core.corrective import ALL_VERTICES, pose_space_displacement
from viewer.core.kernels import KERNELS
from viewer.core.posespace import EXAMPLE_LIMIT, SolverSettings
from viewer.core.rbf import MIN_EXAMPLE_DISTANCE, cardinal_weights, factor_rbf, rbf_activations
from viewer.core.solve import Solve, target_activations
from viewer.errors import PsdError

# Agreement with scipy, relative to the largest value: float32 precision (what the GPU evaluates in). The two
# float64 solves of these well-conditioned (cond < 1e4) systems agree to ~1e-13, so this can still fail.
RTOL_VS_SCIPY = 1e-6
# Reproduction of the examples by a float64 factorisation with condition number < 1e5: ~cond · 1e-16.
ATOL_REPRODUCE = 1e-10
# Rippa's closed form vs refitting N times with scipy: both float64, cond < 1e4.
RTOL_LOO = 1e-8
# The corrective blends float32 weights and float32 deltas: (N + 4) ε32 Σ|ℓ| max|D| at most; N = 20, Σ|ℓ| < 10 here.
RTOL_FLOAT32_BLEND = 1e-4

SIGMA = 0.7
N, D, M = 20, 3, 300


def scipy_equivalent(kernel: str, sigma: float, smoothing: float):
    """scipy's kernel name, epsilon and smoothing giving the same interpolant as ours.

    scipy evaluates φ(ε r); ours ψ(r) = c · φ(ε r) for a constant c, and we add sign(ψ)·λ to the diagonal:
    (cΦ + sλI) w = c (Φ + (sλ/c) I) w, so scipy's smoothing is sλ/c (always ≥ 0, since s = sign c).
      gaussian      exp(-r²/2σ²) = exp(-(εr)²), ε = 1/(√2 σ), c = 1, s = 1
      multiquadric  √(r²+σ²) = -σ · (-√(1+(εr)²)), ε = 1/σ, c = -σ, s = -1 → λ/σ
      inverse_mq    1/√(r²+σ²) = (1/σ) · 1/√(1+(εr)²), ε = 1/σ, c = 1/σ → λσ
      thin_plate    r² ln r, same as scipy's thin_plate_spline (ε = 1)
      linear        r = -1 · (-r), c = -1, s = -1 → λ
      cubic         r³, same
    """
    return {
        "gaussian": ("gaussian", 1 / (np.sqrt(2) * sigma), smoothing),
        "multiquadric": ("multiquadric", 1 / sigma, smoothing / sigma),
        "inverse_multiquadric": ("inverse_multiquadric", 1 / sigma, smoothing * sigma),
        "thin_plate": ("thin_plate_spline", 1.0, smoothing),
        "linear": ("linear", 1.0, smoothing),
        "cubic": ("cubic", 1.0, smoothing),
    }[kernel]


def scipy_interpolant(centers, values, *, kernel="gaussian", sigma=1.0, smoothing=0.0, polynomial=-1):
    """The oracle: scipy's RBFInterpolator with our kernel, σ, λ and polynomial mapped onto its own."""
    name, epsilon, scipy_smoothing = scipy_equivalent(kernel, sigma, smoothing)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's own "degree below minimum" warning
        return RBFInterpolator(centers, values, kernel=name, epsilon=epsilon, smoothing=scipy_smoothing,
                               degree=polynomial)


def factor(centers, values, **options) -> rbf.RbfSystem:
    """The product's factorisation, given the values' Gram matrix as the pose-space solve gives it."""
    values = np.asarray(values, np.float64)
    return factor_rbf(centers, gram=values @ values.T, m=values.shape[1], **options)


def interpolate(system: rbf.RbfSystem, values, x) -> np.ndarray:
    """The product's interpolant: d(x) = Σ_k ℓ_k(x) D_k."""
    return cardinal_weights(system, x) @ values


@pytest.fixture(scope="module")
def rig():
    rng = np.random.default_rng(2024)
    centers = rng.uniform(-1, 1, (N, D))
    values = rng.normal(size=(N, M))
    queries = rng.uniform(-1.2, 1.2, (40, D))
    return centers, values, queries


@pytest.mark.parametrize("smoothing", [0.0, 0.05])
@pytest.mark.parametrize("polynomial", [-1, 0, 1])
@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_matches_scipy(rig, kernel, polynomial, smoothing):
    centers, values, queries = rig
    options = dict(kernel=kernel, sigma=SIGMA, smoothing=smoothing, polynomial=polynomial)
    system = factor(centers, values, **options)
    points = np.vstack([queries, centers])
    expected = scipy_interpolant(centers, values, **options)(points)
    weights = cardinal_weights(system, points)
    assert weights.shape == (len(points), N) and weights.dtype == np.float64
    got = weights @ values
    np.testing.assert_allclose(got, expected, rtol=0, atol=RTOL_VS_SCIPY * np.abs(expected).max())


def test_smoothing_sign_matters(rig):
    """Guard the sign convention: with scipy's smoothing negated the interpolants must differ."""
    centers, values, queries = rig
    system = factor(centers, values, kernel="linear", smoothing=0.05, polynomial=1)
    reference = RBFInterpolator(centers, values, kernel="linear", smoothing=-0.05, degree=1)
    assert np.abs(interpolate(system, values, queries) - reference(queries)).max() > 1e-3


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_examples_are_reproduced(rig, kernel):
    """Without smoothing the cardinal weights are one-hot at the examples: each example gets its own value back."""
    centers, values, _ = rig
    system = factor(centers, values, kernel=kernel, sigma=SIGMA, polynomial=max(KERNELS[kernel].min_polynomial, 0))
    np.testing.assert_allclose(cardinal_weights(system, centers), np.eye(N), rtol=0, atol=ATOL_REPRODUCE)
    np.testing.assert_allclose(interpolate(system, values, centers), values, rtol=0,
                               atol=ATOL_REPRODUCE * np.abs(values).max())
    assert system.diagnostics.relative_residual < ATOL_REPRODUCE
    assert 1 <= system.diagnostics.condition_number < 1e5
    assert system.diagnostics.warnings == []


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_the_weights_at_an_example_are_exactly_one_hot(rig, kernel):
    """At a pose equal to an example's centre the cardinal weights are exactly 1 and 0 (not 1 ± 1e-16 and round-off):
    the other correctives are then not blended at all (the shader reads only active groups). Anywhere else, and
    with smoothing, the solved weights are kept as they are."""
    centers, values, queries = rig
    options = dict(kernel=kernel, sigma=SIGMA, polynomial=max(KERNELS[kernel].min_polynomial, 0))
    system = factor(centers, values, **options)
    solved = rbf_activations(system, centers) @ system.inverse[:, :N]
    assert np.count_nonzero(solved - np.eye(N))  # what exact_at_examples mends: round-off, never exactly zero
    np.testing.assert_array_equal(cardinal_weights(system, centers), np.eye(N))
    np.testing.assert_array_equal(cardinal_weights(system, centers[7]), np.eye(N)[7])
    mixed = np.vstack([queries[:3], centers[4:5], queries[3:5]])
    got = cardinal_weights(system, mixed)
    np.testing.assert_array_equal(got[3], np.eye(N)[4])
    np.testing.assert_array_equal(np.delete(got, 3, axis=0),
                                  rbf_activations(system, np.delete(mixed, 3, axis=0)) @ system.inverse[:, :N])
    nearly = centers[2] + np.array([1e-12, 0.0, 0.0])
    assert cardinal_weights(system, nearly)[2] != 1.0 or np.count_nonzero(cardinal_weights(system, nearly)) > 1
    smooth = factor(centers, values, smoothing=0.05, **options)
    np.testing.assert_array_equal(cardinal_weights(smooth, centers),
                                  rbf_activations(smooth, centers) @ smooth.inverse[:, :N])


@pytest.mark.parametrize("polynomial", [0, 1])
def test_smoothing_trades_reproduction_for_the_polynomial(rig, polynomial):
    """λ > 0 no longer reproduces the examples, and λ → ∞ tends to the least-squares polynomial (scipy's lstsq)."""
    centers, values, _ = rig
    smooth = factor(centers, values, kernel="gaussian", sigma=SIGMA, smoothing=0.5, polynomial=polynomial)
    assert np.abs(interpolate(smooth, values, centers) - values).max() > 0.1 * np.abs(values).max()
    # the distance to the limit falls like ‖Ψ‖/λ (measured 1.3e-5 of max |D| at λ = 1e5)
    stiff = factor(centers, values, kernel="gaussian", sigma=SIGMA, smoothing=1e5, polynomial=polynomial)
    basis = np.ones((N, 1)) if polynomial == 0 else np.hstack([np.ones((N, 1)), centers])
    least_squares = basis @ np.linalg.lstsq(basis, values, rcond=None)[0]
    np.testing.assert_allclose(interpolate(stiff, values, centers), least_squares, rtol=0,
                               atol=1e-4 * np.abs(values).max())


def brute_force_loo(centers, values, **options):
    """Leave-one-out errors by refitting scipy's interpolant N times without example k."""
    errors = np.empty_like(values)
    for k in range(len(centers)):
        keep = np.arange(len(centers)) != k
        errors[k] = values[k] - scipy_interpolant(centers[keep], values[keep], **options)(centers[k:k + 1])[0]
    return errors


@pytest.mark.parametrize(("kernel", "polynomial", "smoothing"), [
    ("gaussian", -1, 0.0), ("gaussian", 1, 0.1), ("inverse_multiquadric", 0, 0.0),
    ("multiquadric", 0, 0.02), ("thin_plate", 1, 0.0), ("linear", 1, 0.0), ("cubic", 1, 0.3),
])
def test_rippa_equals_brute_force(rig, kernel, polynomial, smoothing):
    """The leave-one-out RMS the solve reports (load time) and the one ``psd info`` asks for later (from the Gram
    matrix of the deltas) both equal refitting N times."""
    centers, values, _ = rig
    values = values[:, :20]
    options = dict(kernel=kernel, sigma=SIGMA, smoothing=smoothing, polynomial=polynomial)
    expected = np.sqrt(np.mean(brute_force_loo(centers, values, **options) ** 2))
    system = factor(centers, values, **options)
    assert system.diagnostics.loo_error == pytest.approx(expected, rel=RTOL_LOO)
    assert system.diagnostics.sigma_chosen_by_loo is False
    plain = factor_rbf(centers, **options)  # no Gram matrix at load time: no LOO in the diagnostics
    assert plain.diagnostics.loo_error is None
    assert plain.leave_one_out_rms(values @ values.T, values.shape[1]) == pytest.approx(expected, rel=RTOL_LOO)


@pytest.mark.parametrize(("kernel", "polynomial"), [("gaussian", -1), ("gaussian", 1), ("inverse_multiquadric", 0),
                                                     ("multiquadric", 1)])
def test_auto_sigma_minimises_brute_force_loo(kernel, polynomial):
    rng = np.random.default_rng(5)
    centers = rng.uniform(-1, 1, (14, 2))
    # a smooth field: LOO has an interior minimum in sigma
    values = np.stack([np.sin(2 * centers[:, 0]) * np.cos(centers[:, 1]), centers[:, 0] * centers[:, 1]], axis=1)
    system = factor(centers, values, kernel=kernel, sigma="auto", polynomial=polynomial)
    d = system.diagnostics
    assert d.sigma_chosen_by_loo
    options = dict(kernel=kernel, polynomial=polynomial)
    chosen = np.sqrt(np.mean(brute_force_loo(centers, values, sigma=system.sigma, **options) ** 2))
    assert d.loo_error == pytest.approx(chosen, rel=1e-6)
    # no sigma on a brute-force grid over the search range does better (beyond the search's tolerance)
    h = np.median(np.sort(np.linalg.norm(centers[:, None] - centers[None], axis=-1), axis=1)[:, 1])
    for sigma in np.geomspace(rbf.AUTO_SIGMA_RANGE[0] * h, rbf.AUTO_SIGMA_RANGE[1] * h, 15):
        try:
            fit = factor_rbf(centers, sigma=sigma, **options)
        except PsdError:
            continue  # refused: not a σ anyone gets
        if fit.diagnostics.condition_number > rbf.CONDITION_WARN:
            continue  # outside what auto may choose
        other = np.sqrt(np.mean(brute_force_loo(centers, values, sigma=sigma, **options) ** 2))
        assert chosen <= other * (1 + 1e-3)
    assert d.condition_number <= rbf.CONDITION_WARN


def test_auto_sigma_on_scale_free_kernel_warns():
    rng = np.random.default_rng(1)
    centers = rng.uniform(-1, 1, (6, 2))
    system = factor(centers, rng.normal(size=(6, 3)), kernel="thin_plate", sigma="auto", polynomial=1)
    assert system.sigma == 1.0 and not system.diagnostics.sigma_chosen_by_loo
    assert any("no shape parameter" in w for w in system.diagnostics.warnings)


def test_near_duplicates_are_refused_naming_both():
    centers = np.array([[0.0, 0.0], [0.5, 0.1], [0.5, 0.1 + 1e-9], [1.0, 1.0]])
    names = ["rest", "elbow_45", "elbow_45_copy", "elbow_90"]
    with pytest.raises(PsdError) as info:
        factor_rbf(centers, names=names)
    message = str(info.value)
    assert "'elbow_45'" in message and "'elbow_45_copy'" in message and "1e-09" in message
    assert "smoothing > 0" in message
    assert info.value.field == ("examples",)
    # just above the distance threshold the system is regular but the answer is not: refused for its amplification
    # (issue 10: two examples 1e-5 apart put vertices 1.6 km away), naming the pair and the remedies
    close = centers.copy()
    close[2, 1] = 0.1 + 2 * MIN_EXAMPLE_DISTANCE
    with pytest.raises(PsdError, match="amplifies the sculpted deltas") as info:
        factor_rbf(close, names=names, sigma=0.5)
    message = str(info.value)
    assert "'elbow_45'" in message and "'elbow_45_copy'" in message and "smoothing > 0" in message
    assert "lower sigma" in message
    assert info.value.field == ("solver", "smoothing")
    # the same examples with smoothing solve, and stay within the deltas' scale
    smoothed = factor_rbf(close, names=names, sigma=0.5, smoothing=1e-3)
    assert smoothed.diagnostics.amplification < rbf.AMPLIFICATION_WARN


def test_an_example_far_outside_its_axis_ranges_is_refused_naming_it():
    centers = np.array([[0.0, 0.0], [0.5, 0.1], [0.2, 3 * EXAMPLE_LIMIT]])
    with pytest.raises(PsdError, match="'wrist_typo' lies .* axis ranges from the default pose") as info:
        factor_rbf(centers, names=["rest", "elbow", "wrist_typo"])
    assert info.value.field == ("examples", 2, "pose")
    centers[2, 1] = 0.9 * EXAMPLE_LIMIT  # far, but within the limit: solved
    factor_rbf(centers, names=["rest", "elbow", "wrist_typo"], sigma=EXAMPLE_LIMIT)


def test_near_duplicates_with_smoothing_solve_with_warning():
    centers = np.array([[0.0, 0.0], [0.5, 0.1], [0.5, 0.1], [1.0, 1.0]])
    values = np.array([[0.0], [1.0], [3.0], [0.0]])
    system = factor(centers, values, smoothing=1e-3, sigma=0.5, names=["a", "b", "c", "d"])
    assert any("'b'" in w and "'c'" in w for w in system.diagnostics.warnings)
    assert system.diagnostics.nearest_pair == ("b", "c", 0.0)
    # the two coincident examples are blended: the fit there is near their mean, as scipy's is
    expected = scipy_interpolant(centers, values, sigma=0.5, smoothing=1e-3)(np.array([[0.5, 0.1]]))[0, 0]
    assert interpolate(system, values, [0.5, 0.1])[0] == pytest.approx(expected, rel=RTOL_VS_SCIPY)
    assert expected == pytest.approx(2.0, abs=0.01)


def test_non_finite_pose_names_the_example():
    centers = np.zeros((3, 2))
    centers[1] = [0.5, 0.5]
    centers[2] = [np.nan, 1.0]
    with pytest.raises(PsdError, match="'wrist'.*index 2") as info:
        factor_rbf(centers, names=["a", "b", "wrist"])
    assert info.value.field == ("examples",)


def test_polynomial_needs_enough_spanning_examples():
    with pytest.raises(PsdError, match="at least 4 examples") as info:
        factor_rbf(np.eye(3)[:2], polynomial=1)
    assert info.value.field == ("solver", "polynomial")
    collinear = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    with pytest.raises(PsdError, match="span only 1 of the 2") as info:
        factor_rbf(collinear, polynomial=1)
    assert info.value.field == ("solver", "polynomial")
    with pytest.raises(PsdError, match="no examples") as info:
        factor_rbf(np.zeros((0, 2)))
    assert info.value.field == ("examples",)


def test_conditionally_definite_kernel_without_polynomial_warns(rig):
    centers, _, _ = rig
    for kernel in ("linear", "thin_plate", "cubic", "multiquadric"):
        d = factor_rbf(centers, kernel=kernel, polynomial=-1).diagnostics
        assert any("polynomial >=" in w for w in d.warnings), kernel
    assert not any("polynomial >=" in w for w in factor_rbf(centers, kernel="cubic", polynomial=1).diagnostics.warnings)


def test_ill_conditioned_gaussian_warns_to_lower_sigma(rig):
    centers, _, _ = rig
    d = factor_rbf(centers, kernel="gaussian", sigma=10.0).diagnostics
    assert d.condition_number > rbf.CONDITION_WARN
    assert any("lower sigma" in w for w in d.warnings)


def test_singular_system_is_a_psd_error():
    # thin plate r² ln r vanishes at r = 1: two examples 1 apart give Ψ = 0
    with pytest.raises(PsdError, match="singular") as info:
        factor_rbf(np.array([[0.0], [1.0]]), kernel="thin_plate")
    assert info.value.field == ("solver", "sigma")


def test_single_example():
    values = np.array([[1.0, 2.0]])
    system = factor(np.array([[0.2, 0.3]]), values, sigma="auto", polynomial=0)
    assert system.diagnostics.nearest_pair is None and system.diagnostics.loo_error is None
    np.testing.assert_allclose(interpolate(system, values, [0.2, 0.3]), [1.0, 2.0], atol=ATOL_REPRODUCE)
    # with a constant tail and one example the interpolant is that constant everywhere
    np.testing.assert_allclose(interpolate(system, values, [[5.0, -3.0]]), [[1.0, 2.0]], atol=ATOL_REPRODUCE)


def test_activation_layout_and_batch(rig):
    centers, _, queries = rig
    system = factor_rbf(centers, kernel="gaussian", sigma=SIGMA, polynomial=1)
    x = queries[3]
    a = rbf_activations(system, x)
    assert a.shape == (N + D + 1,) and a.dtype == np.float64
    np.testing.assert_allclose(a[:N], np.exp(-np.sum((x - centers) ** 2, axis=1) / (2 * SIGMA**2)), rtol=1e-14)
    np.testing.assert_array_equal(a[N:], np.concatenate([[1.0], x]))
    batch = rbf_activations(system, queries)
    assert batch.shape == (len(queries), N + D + 1)
    np.testing.assert_allclose(batch[3], a, rtol=1e-15)
    assert rbf_activations(factor_rbf(centers, sigma=SIGMA), x).shape == (N,)


def test_target_activations_blend_the_stored_deltas_into_scipys_interpolant(rig):
    """The frame path: the cardinal weights scattered onto the morph targets holding the examples' deltas (in any
    order, the implicit default pose holding none), blended per vertex in float32 as the shader does, equal scipy's
    interpolant of the deltas."""
    centers, values, queries = rig
    values = values.copy()
    values[0] = 0.0  # example 0 is the implicit default pose: a zero delta, no morph target
    targets = np.concatenate([[-1], np.random.default_rng(9).permutation(N - 1)])
    stored = np.zeros((N - 1, M // 3, 3), np.float32)  # (T, V, 3) morph targets
    stored[targets[1:]] = values[1:].reshape(N - 1, M // 3, 3)
    settings = SolverSettings(kernel="cubic", sigma=1.0, polynomial=1)
    system = factor_rbf(centers, kernel="cubic", polynomial=1)
    solve = Solve([f"e{k}" for k in range(N)], centers, [() if t < 0 else (int(t),) for t in targets], settings,
                  system)
    expected = scipy_interpolant(centers, values, kernel="cubic", polynomial=1)(queries[:4])
    for x, want in zip(queries[:4], expected):
        activations = target_activations(solve, x, N - 1)
        assert activations.shape == (N - 1,) and activations.dtype == np.float32
        got = pose_space_displacement(ALL_VERTICES, activations, np.ascontiguousarray(stored.transpose(1, 0, 2)))[0]
        np.testing.assert_allclose(got, want.reshape(-1, 3), rtol=0, atol=RTOL_FLOAT32_BLEND * np.abs(want).max())
