"""Weighted PSD: axis weights, per-vertex solve against scipy in weighted coordinates, the plain-PSD limit,
the zero-weight invariance, the singular (coincident) case and the deform_cpu path."""

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator

from viewer.core.corrective import ALL_VERTICES, pose_space_displacement
from viewer.core.deform import deform_cpu
from viewer.core.frame import ACTIVATION_WEIGHTED, FrameInputs, StaticInputs, WeightedParams
from viewer.core.kernels import KERNELS
from viewer.core.rbf import factor_rbf, rbf_activations
from viewer.core.corrective import all_weighted_activations
from viewer.core.wpsd import axis_weights, solve_weighted
from viewer.errors import PsdError

EPS32 = float(np.finfo(np.float32).eps)
# float32 coefficients against the float64 solve they were rounded from (both from well-conditioned systems).
RTOL_COEFFICIENTS = 4 * EPS32


def float32_bound(activations, coefficients):
    """Rounding bound of Σ_k a_k C_k evaluated from float32 a and C: (K + 4) ε32 Σ_k |a_k| |C_k| per vertex."""
    k = activations.shape[-1]
    magnitude = np.einsum("vk,vkc->vc", np.abs(activations.astype(np.float64)), np.abs(coefficients.astype(np.float64)))
    return (k + 4) * EPS32 * magnitude + 1e-30


def blend64(activations, coefficients):
    return np.einsum("vk,vkc->vc", activations.astype(np.float64), coefficients.astype(np.float64))


def random_problem(seed, n=10, a=3, v=40, low=0.2):
    rng = np.random.default_rng(seed)
    centers = rng.uniform(-1, 1, (n, a))
    disp = rng.normal(size=(n, v, 3))
    weights = rng.uniform(low, 1, (v, a)).astype(np.float32)
    return centers, disp, weights


def test_axis_weights_sum_the_influences_of_each_axis_joint():
    joints = np.array([[0, 1, 0, 2], [3, 3, 3, 3], [1, 2, 0, 0]])
    weights = np.array([[0.25, 0.25, 0.25, 0.25], [0.4, 0.3, 0.2, 0.1], [0.7, 0.3, 0.0, 0.0]])
    w = axis_weights(joints, weights, [0, 3, None, 2])
    assert w.dtype == np.float32 and w.shape == (3, 4)
    np.testing.assert_allclose(w, [[0.5, 0.0, 1.0, 0.25], [0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.3]], rtol=1e-7)
    with pytest.raises(PsdError, match="axis 1 names joint index -1"):
        axis_weights(joints, weights, [0, -1])
    with pytest.raises(PsdError, match="same"):
        axis_weights(joints, weights[:, :2], [0])


@pytest.mark.parametrize("polynomial", [-1, 0, 1])
@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_uniform_weights_equal_plain_psd(kernel, polynomial):
    centers, disp, _ = random_problem(1)
    n, v, _ = disp.shape
    ones = np.ones((v, centers.shape[1]), dtype=np.float32)
    got = solve_weighted(centers, disp, ones, kernel=kernel, sigma=0.8, polynomial=polynomial)
    plain = factor_rbf(centers, kernel=kernel, sigma=0.8, polynomial=polynomial)
    expected = np.einsum("ik,kvc->vic", plain.inverse[:, :n], disp).astype(np.float32)  # A⁻¹ [D; 0], vertex-major
    assert got.shape == expected.shape and got.dtype == np.float32
    np.testing.assert_allclose(got, expected, rtol=0, atol=RTOL_COEFFICIENTS * np.abs(expected).max())
    u = np.array([0.3, -0.2, 0.6])
    params = WeightedParams(centers.astype(np.float32), ones, kernel, 0.8, polynomial)
    a = all_weighted_activations(params, u)
    assert a.shape == (v, expected.shape[1]) and a.dtype == np.float32
    np.testing.assert_allclose(a, np.broadcast_to(rbf_activations(plain, u), a.shape), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(("kernel", "polynomial", "scipy_kernel", "epsilon"), [
    ("gaussian", -1, "gaussian", 1 / (np.sqrt(2) * 0.6)),
    ("gaussian", 1, "gaussian", 1 / (np.sqrt(2) * 0.6)),
    ("thin_plate", 1, "thin_plate_spline", 1.0),
    ("cubic", 1, "cubic", 1.0),
])
def test_each_vertex_matches_scipy_in_weighted_coordinates(kernel, polynomial, scipy_kernel, epsilon):
    """Vertex v is an ordinary RBF interpolant of its displacements over the points √W_v ⊙ c_k."""
    centers, disp, weights = random_problem(2, v=12)
    coefficients = solve_weighted(centers, disp, weights, kernel=kernel, sigma=0.6, polynomial=polynomial)
    params = WeightedParams(centers.astype(np.float32), weights, kernel, 0.6, polynomial)
    queries = np.random.default_rng(9).uniform(-1, 1, (5, 3))
    for u in queries:
        a = all_weighted_activations(params, u)
        got = blend64(a, coefficients)
        tolerance = float32_bound(a, coefficients)
        for v in range(len(weights)):
            scale = np.sqrt(weights[v].astype(np.float64))
            reference = RBFInterpolator(centers * scale, disp[:, v], kernel=scipy_kernel, epsilon=epsilon,
                                        degree=polynomial)
            expected = reference((u * scale)[None])[0]
            assert np.all(np.abs(got[v] - expected) <= tolerance[v] + 1e-9), (u, v)


@pytest.mark.parametrize(("kernel", "polynomial"), [("gaussian", -1), ("gaussian", 0), ("multiquadric", 1),
                                                    ("thin_plate", 1), ("linear", 0)])
def test_examples_are_reproduced_at_every_vertex(kernel, polynomial):
    centers, disp, weights = random_problem(3, v=60)
    report = []
    coefficients = solve_weighted(centers, disp, weights, kernel=kernel, sigma=0.7, polynomial=polynomial,
                                  report=report)
    assert not any("singular" in w for w in report)
    params = WeightedParams(centers.astype(np.float32), weights, kernel, 0.7, polynomial)
    for k in range(len(centers)):
        a = all_weighted_activations(params, centers[k])
        err = np.abs(blend64(a, coefficients) - disp[k])
        assert np.all(err <= float32_bound(a, coefficients) + 1e-9), k


@pytest.mark.parametrize("polynomial", [-1, 0, 1])
def test_zero_weight_axis_is_ignored(polynomial):
    centers, disp, weights = random_problem(4, v=30)
    weights[:10, 1] = 0.0  # vertices 0..9 are not influenced by axis 1
    coefficients = solve_weighted(centers, disp, weights, kernel="gaussian", sigma=0.7, polynomial=polynomial)
    params = WeightedParams(centers.astype(np.float32), weights, "gaussian", 0.7, polynomial)
    poses = np.array([[0.2, t, -0.4] for t in np.linspace(-1, 1, 9)])
    d = np.stack([pose_space_displacement(ALL_VERTICES, u, coefficients, weighted=params)[0] for u in poses])
    spread = np.abs(d - d[0]).max(axis=(0, 2))  # per vertex, over the sweep of axis 1
    assert np.all(spread[:10] == 0.0)
    assert np.all(spread[10:] > 1e-3)  # the others do respond (the test can fail)


def test_coincident_examples_get_the_least_squares_average():
    # examples 1 and 2 differ only in axis 0; vertex 0 ignores axis 0 and so sees them as one point
    centers = np.array([[0.0, 0.0], [0.5, 0.5], [-0.5, 0.5], [0.3, -0.6], [-0.8, -0.2]])
    rng = np.random.default_rng(6)
    disp = rng.normal(size=(5, 3, 3))
    weights = np.array([[0.0, 1.0], [1.0, 1.0], [0.5, 0.8]], dtype=np.float32)
    for polynomial in (-1, 1):
        report = []
        coefficients = solve_weighted(centers, disp, weights, kernel="gaussian", sigma=0.5, polynomial=polynomial,
                                      names=list("abcde"), report=report)
        assert any("1 vertices" in w and "singular" in w for w in report), report
        params = WeightedParams(centers.astype(np.float32), weights, "gaussian", 0.5, polynomial)
        for k in range(5):
            a = all_weighted_activations(params, centers[k])
            got = blend64(a, coefficients)
            tolerance = float32_bound(a, coefficients) + 1e-6
            expected0 = (disp[1, 0] + disp[2, 0]) / 2 if k in (1, 2) else disp[k, 0]
            assert np.all(np.abs(got[0] - expected0) <= tolerance[0]), (polynomial, k)
            assert np.all(np.abs(got[1:] - disp[k, 1:]) <= tolerance[1:]), (polynomial, k)


def test_rigid_vertices_share_one_solution():
    rng = np.random.default_rng(7)
    centers = rng.uniform(-1, 1, (8, 2))
    v = 20000
    weights = np.tile(np.array([[1.0, 0.0], [0.3, 0.7], [1.0, 1.0]], dtype=np.float32), (v // 2, 1))[:v]
    disp = np.broadcast_to(rng.normal(size=(8, 1, 3)), (8, v, 3))
    coefficients = solve_weighted(centers, disp, weights, kernel="gaussian", sigma=0.6, polynomial=1)
    assert coefficients.shape == (v, 8 + 3, 3)
    for row in range(3):
        block = coefficients[row::3]
        assert np.all(block == block[0])
    single = solve_weighted(centers, disp[:, 1:2], weights[1:2], kernel="gaussian", sigma=0.6, polynomial=1)
    np.testing.assert_array_equal(coefficients[1], single[0])


def test_deform_cpu_weighted_path_reproduces_an_example():
    centers, disp, weights = random_problem(8, v=25)
    coefficients = solve_weighted(centers, disp, weights, kernel="gaussian", sigma=0.7, polynomial=1)
    rest = np.random.default_rng(1).normal(size=(25, 3)).astype(np.float32)
    static = StaticInputs(rest_positions=rest, rest_normals=np.tile(np.float32([0, 0, 1]), (25, 1)),
                          indices=np.zeros((0, 3), np.uint32), joints=None, weights=None,
                          coefficients=coefficients, normal_coefficients=None,
                          weighted=WeightedParams(centers.astype(np.float32), weights, "gaussian", 0.7, 1))
    frame = FrameInputs(activations=centers[4].astype(np.float32), activation_mode=ACTIVATION_WEIGHTED,
                        bone_texels=None, model_matrix=np.eye(4, dtype=np.float32))
    positions, _ = deform_cpu(static, frame)
    a = all_weighted_activations(static.weighted, centers[4])
    np.testing.assert_allclose(positions, rest + disp[4], rtol=0,
                               atol=float(float32_bound(a, coefficients).max()) + 1e-5)


def test_bad_input_is_a_psd_error():
    centers, disp, weights = random_problem(9, v=5)
    with pytest.raises(PsdError, match="sigma 'auto'"):
        solve_weighted(centers, disp, weights, sigma="auto")
    with pytest.raises(PsdError, match=r"expected \(10, 4, 3\)"):
        solve_weighted(centers, disp, weights[:4])
    bad = weights.copy()
    bad[3, 2] = -0.5
    with pytest.raises(PsdError, match="vertex 3"):
        solve_weighted(centers, disp, bad)
    duplicated = centers.copy()
    duplicated[5] = duplicated[2]
    names = [f"pose{i}" for i in range(10)]
    with pytest.raises(PsdError, match="'pose2' and 'pose5'"):
        solve_weighted(duplicated, disp, weights, names=names)
    nan = disp.copy()
    nan[7, 1, 0] = np.nan
    with pytest.raises(PsdError, match="'pose7'"):
        solve_weighted(centers, nan, weights, names=names)


def test_channels_solve_together():
    """Positions and normals side by side (C = 6) give the same coefficients as two C = 3 solves."""
    centers, disp, weights = random_problem(10, v=15)
    other = np.random.default_rng(3).normal(size=disp.shape)
    both = solve_weighted(centers, np.concatenate([disp, other], axis=2), weights, sigma=0.7, polynomial=1)
    for half, values in ((both[:, :, :3], disp), (both[:, :, 3:], other)):
        alone = solve_weighted(centers, values, weights, sigma=0.7, polynomial=1)
        np.testing.assert_allclose(half, alone, rtol=0, atol=RTOL_COEFFICIENTS * np.abs(alone).max())


def test_pose_offsets_give_each_drivers_masked_distance():
    """``pose_offsets`` (the shader's per-frame ``u_offsets``) times the axis weights is the masked weighted distance
    ``r_vk² = Σ_a M[k, a] W[v, a] (u_a − c_ka)²``, against float64 from the definition; the group path (one product
    for four basis functions, each with its own σ) equals the one-at-a-time path, on a rig of two drivers."""
    from viewer.core.corrective import pose_offsets, weighted_activation, weighted_activations

    rng = np.random.default_rng(7)
    n, a, v = 6, 5, 50
    centers = rng.uniform(-1, 1, (n, a)).astype(np.float32)
    masks = np.zeros((n, a), np.float32)
    masks[:3, :2] = 1  # driver 1: axes 0-1, examples 0-2; driver 2: axes 2-4, examples 3-5
    masks[3:, 2:] = 1
    weights = rng.uniform(0, 1, (v, a)).astype(np.float32)
    params = WeightedParams(centers=centers, axis_weights=weights, kernel="gaussian",
                            sigma=np.linspace(0.4, 0.9, n).astype(np.float32), polynomial=0, masks=masks)
    u = rng.uniform(-1, 1, a).astype(np.float32)
    offsets = pose_offsets(params, u)
    assert offsets.dtype == np.float32 and offsets.shape == (n, a)
    assert np.all(offsets[masks == 0] == 0)
    r2 = np.einsum("ka,va,ka->vk", masks.astype(np.float64), weights.astype(np.float64),
                   (u.astype(np.float64) - centers.astype(np.float64)) ** 2)
    np.testing.assert_allclose(weights.astype(np.float64) @ offsets.T.astype(np.float64), r2, rtol=8 * EPS32,
                               atol=1e-30)
    group = np.concatenate([weighted_activations(weights, g, params, u) for g in range(2)], axis=1)
    single = np.stack([weighted_activation(weights, k, params, u) for k in range(8)], axis=1)
    np.testing.assert_allclose(group, single, rtol=4 * EPS32, atol=1e-7)
    expected = np.exp(-r2 / (2 * params.sigmas().astype(np.float64) ** 2))  # the gaussian, each its own σ
    np.testing.assert_allclose(group[:, :n], expected, rtol=1e-5, atol=1e-7)
