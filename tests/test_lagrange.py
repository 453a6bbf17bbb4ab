"""The Lagrange (cardinal) form against a float64 reference, on rigs whose kernels are wide enough to make the
coefficient form cancel in float32; the storage (sparse rows, threshold, half precision) against dense float32.

Reference: the coefficient-form solve ``C = A⁻¹ [D; 0]``, with Ψ, the polynomial block and the activations written
in this file from docs/interpolation.md and solved by scipy in float64 (none of the project's RBF code), evaluated and
skinned in float64. CPU (``deform_cpu``) and GPU (transform feedback) must both equal it to
:data:`TOLERANCE` of the bounding-box diagonal.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from viewer import paths
from viewer.core import skeleton
from viewer.core.geometry import bbox_diagonal
from viewer.core.shepard import shepard_activations
from viewer.core.storage import HALF_ERROR_LIMIT
from viewer.gpu.readback import deform_gpu
from viewer.io.rigs import load_rig

#: GPU = CPU = float64 reference, of the bbox diagonal (issue: 2e-6; the coefficient form was 2.5e-4 off here).
TOLERANCE = 2e-6

# Wide kernels, σ large against each rig's example spacing: condition numbers 3e3-1e5 on the arm, 7e5-3e6 on the
# face (measured; the test asserts > 1e3).
WIDTHS = {"arm": {"gaussian": 4.0, "multiquadric": 2.0, "inverse_multiquadric": 2.0},
          "face": {"gaussian": 1.2, "multiquadric": 2.0, "inverse_multiquadric": 2.0}}
WIDE = [
    ("gaussian_wide", dict(method="rbf", kernel="gaussian", polynomial=-1)),
    ("multiquadric_linear_tail", dict(method="rbf", kernel="multiquadric", polynomial=1)),
    ("inverse_multiquadric_constant", dict(method="rbf", kernel="inverse_multiquadric", polynomial=0)),
    ("shepard", dict(method="shepard")),
]


# docs/interpolation.md, "Kernels ψ(r)", for the kernels of WIDE, with the sign with which smoothing λ enters the
# diagonal (−1 where −ψ is the conditionally positive definite one).
PROFILES = {
    "gaussian": (lambda r, s: np.exp(-r**2 / (2 * s**2)), 1.0),
    "multiquadric": (lambda r, s: np.sqrt(r**2 + s**2), -1.0),
    "inverse_multiquadric": (lambda r, s: 1 / np.sqrt(r**2 + s**2), 1.0),
}


def example_deltas(rig) -> np.ndarray:
    """(N, 3V) float64: each basis example's delta (the implicit default pose's is zero)."""
    s = rig.solved
    deltas = np.zeros((len(s.centers), rig.vertex_count * 3))
    for k, ts in enumerate(s.targets):
        for t in ts:
            deltas[k] += rig.geometry.targets[t].reshape(-1)
    return deltas


def coefficient_form(rig):
    """``C = A⁻¹ [D; 0]`` (N + P, 3V) float64 and the activations ``a(u) = [ψ(‖u − x_k‖)…, 1, u_1 … u_D]``."""
    settings, centers = rig.solved.settings, rig.solved.centers
    psi, sign = PROFILES[settings.kernel]
    n = len(centers)

    def polynomial(x):
        ones = np.ones((len(x), 1))
        return ones[:, :0] if settings.polynomial < 0 else ones if settings.polynomial == 0 else np.hstack([ones, x])

    p = polynomial(centers)
    distances = np.linalg.norm(centers[:, None, :] - centers[None, :, :], axis=-1)
    a = np.block([[psi(distances, settings.sigma) + sign * settings.smoothing * np.eye(n), p],
                  [p.T, np.zeros((p.shape[1], p.shape[1]))]])
    deltas = example_deltas(rig)
    coefficients = scipy.linalg.solve(a, np.vstack([deltas, np.zeros((p.shape[1], deltas.shape[1]))]),
                                      assume_a="sym")

    def activations(u):
        u = np.asarray(u, np.float64)[None]
        return np.concatenate([psi(np.linalg.norm(u - centers, axis=1), settings.sigma), polynomial(u)[0]])

    return coefficients, activations


def wide(base, settings):
    """``base`` with ``settings`` at the rig's wide σ."""
    sigma = WIDTHS[base.source.split("/")[-1].split(".")[0]].get(settings.get("kernel"))
    return base.with_solver(**settings, sigma=sigma)


def emotion_face():
    """The bundled face's emotion driver alone, on the face mesh alone (its first mesh, whose morph targets come first
    in the rig's, so an example's first target is its index there): one pose space on one unskinned mesh, the
    ill-conditioned case these tests are about (its gaze drivers, eyes and teeth are tests/test_face_rig.py's)."""
    from viewer.core.posespace import Example, PoseSpace
    from viewer.core.rig import Rig

    full = load_rig(paths.bundled_rig("face"))
    ps = full.pose_space
    emotion = ps.drivers[ps.driver_of_axis("valence")]
    examples = tuple(Example(e.name, e.targets[0], e.pose) for e in emotion.examples)
    return Rig(full.scene, PoseSpace(ps.meshes[0], emotion.axes, examples, emotion.solver), ps.meshes[0])


@pytest.fixture(scope="module", params=["arm", "face"])
def base(request):
    return load_rig(paths.bundled_rig("arm")) if request.param == "arm" else emotion_face()


def float64_reference(rig, pose) -> np.ndarray:
    """World positions in float64 from an independent float64 solve of the coefficient form."""
    s = rig.solved
    u = rig.pose_space.normalise(pose)
    if s.settings.method == "shepard":
        w = shepard_activations(s.centers, u, power=s.settings.power)
        displacement = (w @ example_deltas(rig)).reshape(-1, 3)
    else:
        coefficients, activations = coefficient_form(rig)
        displacement = (activations(u) @ coefficients).reshape(-1, 3)
    rest = rig.geometry.positions.astype(np.float64) + displacement
    node_pose, _ = rig.node_pose(pose)
    world = skeleton.world_matrices(rig.scene, skeleton.local_matrices(rig.scene, node_pose))
    if rig.is_skinned:
        bones = skeleton.skin_joint_matrices(rig.scene, rig.skin_index, world)  # float64
        g = rig.geometry
        m = np.einsum("vk,vkij->vij", g.weights.astype(np.float64), bones[g.joints.astype(np.int64)])
        return np.einsum("vij,vj->vi", m[:, :3, :3], rest) + m[:, :3, 3]
    model = world[rig.mesh_node]
    return rest @ model[:3, :3].T + model[:3, 3]


def poses(rig, count: int = 3):
    rng = np.random.default_rng(11)
    out = [rig.example_pose(n) for n in rig.example_names]
    out += [{a.name: float(rng.uniform(a.min, a.max)) for a in rig.pose_space.axes} for _ in range(count)]
    return out


@pytest.mark.parametrize("name, settings", WIDE, ids=[w[0] for w in WIDE])
def test_cpu_equals_the_float64_reference_on_wide_kernels(base, name, settings):
    rig = wide(base, settings)
    diagonal = bbox_diagonal(rig.geometry.positions)
    if settings["method"] == "rbf":
        assert rig.solved.diagnostics.condition_number > 1e3, "the case is ill-conditioned enough to matter"
    for pose in poses(rig):
        error = np.abs(rig.deform(pose, mode="psd") - float64_reference(rig, pose)).max() / diagonal
        assert error <= TOLERANCE, (name, pose, error)


@pytest.mark.gl
@pytest.mark.parametrize("name, settings", WIDE, ids=[w[0] for w in WIDE])
def test_gpu_equals_the_float64_reference_on_wide_kernels(gl, base, name, settings):
    rig = wide(base, settings)
    diagonal = bbox_diagonal(rig.geometry.positions)
    for pose in poses(rig, 2):
        error = np.abs(deform_gpu(rig, pose, mode="psd", ctx=gl) - float64_reference(rig, pose)).max() / diagonal
        assert error <= TOLERANCE, (name, pose, error)


def test_the_coefficient_form_would_cancel_where_the_lagrange_form_does_not(base):
    """Why the design changed: with the same wide Gaussian, float32 coefficients of the coefficient form lose
    digits the Lagrange form keeps."""
    rig = wide(base, WIDE[0][1])
    coefficients, activations = coefficient_form(rig)
    coefficients32 = coefficients.astype(np.float32)
    diagonal = bbox_diagonal(rig.geometry.positions)
    worst_coefficient_form = worst_lagrange = 0.0
    for pose in poses(rig):
        u = rig.pose_space.normalise(pose)
        exact = activations(u) @ coefficients
        a32 = activations(u).astype(np.float32)
        worst_coefficient_form = max(worst_coefficient_form, np.abs(a32 @ coefficients32 - exact).max() / diagonal)
        worst_lagrange = max(worst_lagrange, np.abs(rig.corrective(pose).reshape(-1) - exact).max() / diagonal)
    assert worst_lagrange <= TOLERANCE
    assert worst_coefficient_form > 10 * worst_lagrange


def test_the_corrective_is_the_example_delta_at_each_example(base):
    """Exact reproduction: at an example pose the cardinal weights are one-hot, so the float32 corrective is the
    morph target itself (up to the float64 solve's rounding)."""
    rig = base
    s = rig.solved
    for e in rig.pose_space.examples:
        weights = rig.example_activations(rig.example_pose(e.name))
        assert weights[e.name] == pytest.approx(1.0, abs=1e-9)
        got = rig.corrective(rig.example_pose(e.name))
        np.testing.assert_allclose(got, rig.geometry.targets[e.target], atol=1e-7 * bbox_diagonal(
            rig.geometry.positions))
    assert sum(len(t) > 0 for t in s.targets) == len(rig.pose_space.examples)


def test_psd_and_blend_share_one_set_of_rows(base):
    assert base.static_inputs("psd") is base.static_inputs("blend")
    assert base.static_inputs("psd").coefficients.shape[1] == len(base.geometry.targets)


# ---- storage ------------------------------------------------------------------------------------------------------
def test_sparse_rows_give_the_dense_result(base):
    sparse = base.static_inputs("psd", normals=False)
    moving = np.flatnonzero(np.abs(base.geometry.vertex_major_targets()).max(axis=(1, 2)) > 0)
    if len(moving) < base.vertex_count:
        assert sparse.slots is not None and sparse.row_count == len(moving)
        assert (sparse.slots[moving] >= 0).all() and (np.delete(sparse.slots, moving) == -1).all()
    for pose in poses(base, 2):
        dense = base.geometry.positions + np.tensordot(base.frame_inputs(pose).activations,
                                                       base.geometry.targets, axes=1)
        rest = base.corrective(pose) + base.geometry.positions
        np.testing.assert_allclose(rest, dense, atol=1e-6 * bbox_diagonal(base.geometry.positions))


def test_a_threshold_drops_the_small_rows_and_says_how_much_they_moved(base):
    diagonal = bbox_diagonal(base.geometry.positions)
    thresholded = base.with_storage(threshold=1e-3)
    report = thresholded.storage_report("psd", normals=False)
    full = base.storage_report("psd", normals=False)
    assert report.stored_rows <= full.stored_rows
    assert report.dropped_max <= 1e-3 * diagonal
    for pose in poses(base, 1):
        error = np.abs(thresholded.corrective(pose) - base.corrective(pose)).max()
        weights = np.abs(base.frame_inputs(pose).activations).sum()
        assert error <= weights * 1e-3 * diagonal + 1e-9


def test_half_storage_keeps_its_error_within_the_limit_and_reports_it(base):
    half = base.with_storage(precision="half")
    report = half.storage_report("psd", normals=False)
    assert 0 < report.half_error <= HALF_ERROR_LIMIT
    static = half.static_inputs("psd", normals=False)
    assert static.coefficients.dtype == np.float16
    assert report.stored_bytes <= 6 * report.stored_rows * report.columns  # at most 6 bytes per row per shape
    top = np.abs(base.geometry.targets).max()
    for pose in poses(base, 2):
        error = np.abs(half.corrective(pose) - base.corrective(pose)).max()
        weights = np.abs(base.frame_inputs(pose).activations).sum()
        assert error <= max(1.0, weights) * HALF_ERROR_LIMIT * top


@pytest.mark.gl
def test_gpu_reads_sparse_half_rows_as_the_cpu_twin_does(gl, base):
    half = base.with_storage(precision="half")
    diagonal = bbox_diagonal(base.geometry.positions)
    for pose in poses(half, 1):
        np.testing.assert_allclose(deform_gpu(half, pose, ctx=gl), half.deform(pose), atol=1e-5 * diagonal)
