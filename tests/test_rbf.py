"""RBF pose-space interpolation against scipy.interpolate.RBFInterpolator, brute-force LOO and analytic truths."""

import warnings

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator

from viewer.core import rbf
from viewer.core.corrective import ALL_VERTICES, pose_space_displacement
from viewer.core.kernels import KERNELS
from viewer.core.rbf import (
    MIN_EXAMPLE_DISTANCE,
    evaluate_rbf,
    leave_one_out_errors,
    rbf_activations,
    solve_rbf,
)
from viewer.errors import PsdError

# Agreement with scipy, relative to the largest value: float32 precision (what the GPU evaluates in). The two
# float64 solves of these well-conditioned (cond < 1e4) systems agree to ~1e-13, so this can still fail.
RTOL_VS_SCIPY = 1e-6
# Reproduction of the examples by a float64 solve with condition number < 1e5: ~cond · 1e-16.
ATOL_REPRODUCE = 1e-10
# Rippa's closed form vs refitting N times: both float64, cond < 1e4.
RTOL_LOO = 1e-8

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
    solution = solve_rbf(centers, values, kernel=kernel, sigma=SIGMA, smoothing=smoothing, polynomial=polynomial)
    name, epsilon, scipy_smoothing = scipy_equivalent(kernel, SIGMA, smoothing)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's own "degree below minimum" warning
        reference = RBFInterpolator(centers, values, kernel=name, epsilon=epsilon, smoothing=scipy_smoothing,
                                    degree=polynomial)
    points = np.vstack([queries, centers])
    expected = reference(points)
    got = evaluate_rbf(solution, points)
    assert got.shape == (len(points), M)
    np.testing.assert_allclose(got, expected, rtol=0, atol=RTOL_VS_SCIPY * np.abs(expected).max())
    assert solution.coefficients.shape == (N + rbf.polynomial_size(polynomial, D), M)
    assert solution.coefficients.dtype == np.float64


def test_smoothing_sign_matters(rig):
    """Guard the sign convention: with scipy's smoothing negated the interpolants must differ."""
    centers, values, queries = rig
    solution = solve_rbf(centers, values, kernel="linear", smoothing=0.05, polynomial=1)
    reference = RBFInterpolator(centers, values, kernel="linear", smoothing=-0.05, degree=1)
    assert np.abs(evaluate_rbf(solution, queries) - reference(queries)).max() > 1e-3


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_examples_are_reproduced(rig, kernel):
    centers, values, _ = rig
    solution = solve_rbf(centers, values, kernel=kernel, sigma=SIGMA, polynomial=max(KERNELS[kernel].min_polynomial, 0))
    np.testing.assert_allclose(evaluate_rbf(solution, centers), values, rtol=0, atol=ATOL_REPRODUCE)
    assert solution.diagnostics.relative_residual < ATOL_REPRODUCE
    assert 1 <= solution.diagnostics.condition_number < 1e5
    assert solution.diagnostics.warnings == []


def brute_force_loo(centers, values, **options):
    errors = np.empty_like(values)
    for k in range(len(centers)):
        keep = np.arange(len(centers)) != k
        fit = solve_rbf(centers[keep], values[keep], **options)
        errors[k] = values[k] - evaluate_rbf(fit, centers[k])
    return errors


@pytest.mark.parametrize(("kernel", "polynomial", "smoothing"), [
    ("gaussian", -1, 0.0), ("gaussian", 1, 0.1), ("inverse_multiquadric", 0, 0.0),
    ("multiquadric", 0, 0.02), ("thin_plate", 1, 0.0), ("linear", 1, 0.0), ("cubic", 1, 0.3),
])
def test_rippa_equals_brute_force(rig, kernel, polynomial, smoothing):
    centers, values, _ = rig
    options = dict(kernel=kernel, sigma=SIGMA, smoothing=smoothing, polynomial=polynomial)
    expected = brute_force_loo(centers, values[:, :20], **options)
    got = leave_one_out_errors(centers, values[:, :20], **options)
    np.testing.assert_allclose(got, expected, rtol=RTOL_LOO, atol=RTOL_LOO * np.abs(expected).max())
    # the diagnostic is the RMS of all of them
    solution = solve_rbf(centers, values[:, :20], **options)
    assert solution.diagnostics.loo_error == pytest.approx(np.sqrt(np.mean(expected**2)), rel=RTOL_LOO)
    assert solution.diagnostics.sigma_chosen_by_loo is False


@pytest.mark.parametrize(("kernel", "polynomial"), [("gaussian", -1), ("gaussian", 1), ("inverse_multiquadric", 0),
                                                     ("multiquadric", 1)])
def test_auto_sigma_minimises_brute_force_loo(kernel, polynomial):
    rng = np.random.default_rng(5)
    centers = rng.uniform(-1, 1, (14, 2))
    # a smooth field: LOO has an interior minimum in sigma
    values = np.stack([np.sin(2 * centers[:, 0]) * np.cos(centers[:, 1]), centers[:, 0] * centers[:, 1]], axis=1)
    solution = solve_rbf(centers, values, kernel=kernel, sigma="auto", polynomial=polynomial)
    d = solution.diagnostics
    assert d.sigma_chosen_by_loo
    options = dict(kernel=kernel, polynomial=polynomial)
    chosen = np.sqrt(np.mean(brute_force_loo(centers, values, sigma=solution.sigma, **options) ** 2))
    assert d.loo_error == pytest.approx(chosen, rel=1e-6)
    # no sigma on a brute-force grid over the search range does better (beyond the search's tolerance)
    h = np.median(np.sort(np.linalg.norm(centers[:, None] - centers[None], axis=-1), axis=1)[:, 1])
    for sigma in np.geomspace(rbf.AUTO_SIGMA_RANGE[0] * h, rbf.AUTO_SIGMA_RANGE[1] * h, 15):
        try:
            fit = solve_rbf(centers, values, sigma=sigma, **options)
        except PsdError:
            continue
        if fit.diagnostics.condition_number > rbf.CONDITION_WARN:
            continue  # outside what auto may choose
        other = np.sqrt(np.mean(brute_force_loo(centers, values, sigma=sigma, **options) ** 2))
        assert chosen <= other * (1 + 1e-3)
    assert solution.diagnostics.condition_number <= rbf.CONDITION_WARN


def test_auto_sigma_on_scale_free_kernel_warns():
    rng = np.random.default_rng(1)
    centers = rng.uniform(-1, 1, (6, 2))
    solution = solve_rbf(centers, rng.normal(size=(6, 3)), kernel="thin_plate", sigma="auto", polynomial=1)
    assert solution.sigma == 1.0 and not solution.diagnostics.sigma_chosen_by_loo
    assert any("no shape parameter" in w for w in solution.diagnostics.warnings)


def test_near_duplicates_are_refused_naming_both():
    centers = np.array([[0.0, 0.0], [0.5, 0.1], [0.5, 0.1 + 1e-9], [1.0, 1.0]])
    names = ["rest", "elbow_45", "elbow_45_copy", "elbow_90"]
    values = np.arange(8.0).reshape(4, 2)
    with pytest.raises(PsdError) as info:
        solve_rbf(centers, values, names=names)
    message = str(info.value)
    assert "'elbow_45'" in message and "'elbow_45_copy'" in message and "1e-09" in message
    assert "smoothing > 0" in message
    # just above the distance threshold the system is regular but the answer is not: refused for its amplification
    # (issue 10: two examples 1e-5 apart put vertices 1.6 km away), naming the pair and the remedies
    far = centers.copy()
    far[2, 1] = 0.1 + 2 * MIN_EXAMPLE_DISTANCE
    with pytest.raises(PsdError, match="amplifies the sculpted deltas") as info:
        solve_rbf(far, values, names=names, sigma=0.5)
    message = str(info.value)
    assert "'elbow_45'" in message and "'elbow_45_copy'" in message and "smoothing > 0" in message
    assert "lower sigma" in message
    # the same examples with smoothing solve, and stay within the deltas' scale
    smoothed = solve_rbf(far, values, names=names, sigma=0.5, smoothing=1e-3)
    assert smoothed.diagnostics.amplification < rbf.AMPLIFICATION_WARN


def test_near_duplicates_with_smoothing_solve_with_warning():
    centers = np.array([[0.0, 0.0], [0.5, 0.1], [0.5, 0.1], [1.0, 1.0]])
    values = np.array([[0.0], [1.0], [3.0], [0.0]])
    solution = solve_rbf(centers, values, smoothing=1e-3, sigma=0.5, names=["a", "b", "c", "d"])
    assert any("'b'" in w and "'c'" in w for w in solution.diagnostics.warnings)
    assert solution.diagnostics.nearest_pair == ("b", "c", 0.0)
    # the two coincident examples are blended: the fit there is near their mean
    assert evaluate_rbf(solution, [0.5, 0.1])[0] == pytest.approx(2.0, abs=0.01)


def test_non_finite_input_names_the_example():
    centers = np.zeros((3, 2))
    centers[1] = [0.5, 0.5]
    centers[2] = [np.nan, 1.0]
    with pytest.raises(PsdError, match="'wrist'.*index 2"):
        solve_rbf(centers, np.zeros((3, 2)), names=["a", "b", "wrist"])
    centers[2] = [1.0, 1.0]
    values = np.zeros((3, 2))
    values[1, 1] = np.inf
    with pytest.raises(PsdError, match="'b'.*index 1.*column 1"):
        solve_rbf(centers, values, names=["a", "b", "wrist"])


def test_polynomial_needs_enough_spanning_examples():
    with pytest.raises(PsdError, match="at least 4 examples"):
        solve_rbf(np.eye(3)[:2], np.zeros((2, 1)), polynomial=1)
    collinear = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    with pytest.raises(PsdError, match="span only 1 of the 2"):
        solve_rbf(collinear, np.zeros((4, 1)), polynomial=1)
    with pytest.raises(PsdError, match="no examples"):
        solve_rbf(np.zeros((0, 2)), np.zeros((0, 1)))


def test_conditionally_definite_kernel_without_polynomial_warns(rig):
    centers, values, _ = rig
    for kernel in ("linear", "thin_plate", "cubic", "multiquadric"):
        d = solve_rbf(centers, values, kernel=kernel, polynomial=-1).diagnostics
        assert any("polynomial >=" in w for w in d.warnings), kernel


def test_ill_conditioned_gaussian_warns_to_lower_sigma(rig):
    centers, values, _ = rig
    d = solve_rbf(centers, values, kernel="gaussian", sigma=10.0).diagnostics
    assert d.condition_number > rbf.CONDITION_WARN
    assert any("lower sigma" in w for w in d.warnings)


def test_singular_system_is_a_psd_error():
    # thin plate r² ln r vanishes at r = 1: two examples 1 apart give Ψ = 0
    with pytest.raises(PsdError, match="singular"):
        solve_rbf(np.array([[0.0], [1.0]]), np.array([[1.0], [2.0]]), kernel="thin_plate")


def test_single_example():
    solution = solve_rbf(np.array([[0.2, 0.3]]), np.array([[1.0, 2.0]]), sigma="auto", polynomial=0)
    assert solution.diagnostics.nearest_pair is None and solution.diagnostics.loo_error is None
    np.testing.assert_allclose(evaluate_rbf(solution, [0.2, 0.3]), [1.0, 2.0], atol=ATOL_REPRODUCE)


def test_activation_layout_and_batch(rig):
    centers, values, queries = rig
    solution = solve_rbf(centers, values, kernel="gaussian", sigma=SIGMA, polynomial=1)
    x = queries[3]
    a = rbf_activations(solution, x)
    assert a.shape == (N + D + 1,) and a.dtype == np.float64
    np.testing.assert_allclose(a[:N], np.exp(-np.sum((x - centers) ** 2, axis=1) / (2 * SIGMA**2)), rtol=1e-14)
    np.testing.assert_array_equal(a[N:], np.concatenate([[1.0], x]))
    batch = rbf_activations(solution, queries)
    assert batch.shape == (len(queries), N + D + 1)
    np.testing.assert_allclose(batch[3], a, rtol=1e-15)
    no_poly = solve_rbf(centers, values, sigma=SIGMA)
    assert rbf_activations(no_poly, x).shape == (N,)


def test_vertex_coefficients_feed_pose_space_displacement(rig):
    """The project's blend d_v = Σ_k a_k C[v, k] (deform.py) reproduces evaluate_rbf."""
    centers, values, queries = rig
    solution = solve_rbf(centers, values, kernel="cubic", polynomial=1)
    c = solution.vertex_coefficients()
    assert c.shape == (M // 3, N + D + 1, 3) and c.dtype == np.float32
    got = pose_space_displacement(ALL_VERTICES, rbf_activations(solution, queries[0]), c)[0]
    expected = evaluate_rbf(solution, queries[0]).reshape(-1, 3)
    np.testing.assert_allclose(got, expected, atol=1e-4 * np.abs(expected).max())
