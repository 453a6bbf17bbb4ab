"""The skinning decomposition (``viewer.core.ssdr``) against outside truths: scipy's Kabsch
(``Rotation.align_vectors``), scipy's constrained optimiser for the per-vertex weight problem, sequences made by
linear blend skinning of known bones, the E_RMS definition of the literature, and py-dem-bones side by side."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from test_fit_sequences import arm_sequence, figure_sequence, rigid_pieces
from viewer.core import ssdr
from viewer.errors import PsdError

#: Rotations from an SVD of well-spread points agree to float64 round-off amplified by their conditioning.
ROTATION_TOL = 1e-9
#: An exact decomposition (rigid pieces) reaches E_RMS 0 up to float64 round-off in the moment sums.
EXACT_E_RMS = 1e-6


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(3, 40))
def test_kabsch_agrees_with_scipy_align_vectors(seed, n):
    rng = np.random.default_rng(seed)
    source = rng.normal(size=(n, 3))
    truth = Rotation.random(random_state=seed)
    weights = rng.uniform(0.1, 2.0, n)
    target = truth.apply(source) + rng.normal(size=3) + 0.01 * rng.normal(size=(n, 3))
    r, t = ssdr.kabsch(source, target, weights)
    cs = (weights[:, None] * source).sum(0) / weights.sum()
    ct = (weights[:, None] * target).sum(0) / weights.sum()
    expected, _ = Rotation.align_vectors(target - ct, source - cs, weights=weights)
    np.testing.assert_allclose(r, expected.as_matrix(), atol=ROTATION_TOL)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(t, ct - r @ cs, atol=1e-9)


def test_kabsch_is_batched_and_never_reflects():
    rng = np.random.default_rng(3)
    source = rng.normal(size=(5, 7, 10, 3))
    mirror = np.diag([1.0, 1.0, -1.0])
    r, _ = ssdr.kabsch(source, source @ mirror)  # the best proper rotation of a mirror image
    assert r.shape == (5, 7, 3, 3)
    np.testing.assert_allclose(np.linalg.det(r), 1.0)


def test_weight_solve_matches_scipy_on_the_simplex():
    """The exact active-set solve of ``min wᵀGw − 2hᵀw`` on the probability simplex against SLSQP."""
    rng = np.random.default_rng(7)
    a = rng.normal(size=(50, 12, 4))
    g = np.einsum("nfi,nfj->nij", a, a) + 1e-3 * np.eye(4)
    h = np.einsum("nfi,nf->ni", a, rng.normal(size=(50, 12)))
    ours = ssdr._simplex_exact(g, h)
    for i in range(len(g)):
        res = minimize(lambda w: w @ g[i] @ w - 2 * h[i] @ w, np.full(4, 0.25), jac=lambda w: 2 * (g[i] @ w - h[i]),
                       bounds=[(0, 1)] * 4, constraints=[{"type": "eq", "fun": lambda w: w.sum() - 1}],
                       method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
        cost = lambda w: w @ g[i] @ w - 2 * h[i] @ w  # noqa: E731
        assert cost(ours[i]) <= cost(res.x) + 1e-9
        np.testing.assert_allclose(ours[i], res.x, atol=1e-5)
    assert (ours >= 0).all()
    np.testing.assert_allclose(ours.sum(axis=1), 1.0)


def test_e_rms_is_the_literature_definition():
    rng = np.random.default_rng(0)
    rest = rng.uniform(-2, 3, size=(50, 3))
    frames = rng.normal(size=(4, 50, 3))
    approx = frames + 0.01 * rng.normal(size=frames.shape)
    half = 0.5 * np.linalg.norm(rest.max(0) - rest.min(0))
    by_hand = 1000 * np.linalg.norm((frames - approx) / half) / np.sqrt(3 * 50 * 4)
    assert ssdr.e_rms(rest, frames, approx) == pytest.approx(by_hand)
    # a change of units changes nothing
    assert ssdr.e_rms(100 * rest, 100 * frames, 100 * approx) == pytest.approx(by_hand)
    err = ssdr.fit_error(rest, frames, approx)
    d = np.linalg.norm(frames - approx, axis=2)
    assert err.max_error == pytest.approx(d.max() / (2 * half))
    assert (err.worst_frame, err.worst_vertex) == np.unravel_index(np.argmax(d), d.shape)


def test_rigid_pieces_are_fitted_exactly_with_one_bone_each():
    frames, rest, tris, label = rigid_pieces(pieces=4, frames=6)
    fit = ssdr.fit_skinning(rest, frames, 4, triangles=tris, iterations=5)
    assert ssdr.e_rms(rest, frames, fit.reconstruct(rest)) < EXACT_E_RMS
    # each piece is one bone, and every bone has its piece: exactly the bones asked for, on a multi-piece mesh
    main = fit.joints[:, 0]
    assert len(np.unique(main)) == 4
    for piece in range(4):
        assert len(np.unique(main[label == piece])) == 1


def test_weights_are_sparse_convex_and_the_fit_deterministic():
    frames, rest, tris = arm_sequence(12, mode="ssd")
    a = ssdr.fit_skinning(rest, frames, 5, influences=3, triangles=tris, iterations=4, seed=11)
    b = ssdr.fit_skinning(rest, frames, 5, influences=3, triangles=tris, iterations=4, seed=11)
    np.testing.assert_array_equal(a.joints, b.joints)
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    assert a.joints.shape == (len(rest), 3)
    assert (a.weights >= 0).all()
    np.testing.assert_allclose(a.weights.sum(axis=1), 1.0, atol=1e-12)
    gram = np.einsum("fbij,fbkj->fbik", a.rotations, a.rotations)
    np.testing.assert_allclose(gram, np.broadcast_to(np.eye(3), gram.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(a.rotations), 1.0)
    assert len(np.unique(a.joints[a.weights > 0])) == 5
    # the error only goes down
    assert all(y <= x * (1 + 1e-9) for x, y in zip(a.history, a.history[1:]))


def test_bones_refit_to_known_weights_exactly():
    """With the true weights of a linear-blend-skinned sequence, the bone update finds its bones (to round-off)."""
    from viewer.core.inverse_skinning import blended_skin_matrices  # noqa: F401  (the same skinning, elsewhere)
    from test_fit_sequences import _rig

    rig = _rig(__import__("test_fit_sequences").ARM)
    frames, rest, _ = arm_sequence(8, mode="ssd")
    joints = np.asarray(rig.geometry.joints, np.int64)
    weights = np.asarray(rig.geometry.weights, np.float64)
    weights /= weights.sum(axis=1, keepdims=True)
    rot, trans = ssdr.fit_bones(rest, frames, joints, weights, int(joints.max()) + 1, passes=60)
    approx = ssdr.blend(rest, joints, weights, rot, trans)
    assert ssdr.e_rms(rest, frames, approx) < 1e-3


def test_a_linear_blend_skinned_sequence_is_fitted_to_near_zero():
    """The arm skinned by its 3 known joints with smooth weights: the fit's error falls to about 1 % of a single
    bone's (the alternation converges linearly; docs/fit.md)."""
    frames, rest, tris = arm_sequence(16, mode="ssd")
    one = ssdr.fit_skinning(rest, frames, 1, triangles=tris, iterations=0)
    fit = ssdr.fit_skinning(rest, frames, 3, triangles=tris, iterations=60, smoothness=0.0, tolerance=0.0)
    e = ssdr.e_rms(rest, frames, fit.reconstruct(rest))
    assert e < 0.4 and e < 0.02 * one.history[-1]


def test_refusals():
    frames, rest, tris, _ = rigid_pieces(pieces=1, frames=3)
    with pytest.raises(PsdError, match=f"{len(rest) + 1} bones for {len(rest)} vertices"):
        ssdr.fit_skinning(rest, frames, len(rest) + 1)
    with pytest.raises(PsdError, match="influences"):
        ssdr.fit_skinning(rest, frames, 2, influences=9)
    with pytest.raises(PsdError, match="same point"):
        ssdr.fit_skinning(np.zeros_like(rest), frames, 2)


def test_as_many_bones_as_vertices():
    frames, rest, tris, _ = rigid_pieces(pieces=1, frames=3)
    small = rest[:12]
    fit = ssdr.fit_skinning(small, frames[:, :12], 12, iterations=2)
    assert fit.bone_count == 12 and len(np.unique(fit.joints[:, 0])) == 12
    assert ssdr.e_rms(small, frames[:, :12], fit.reconstruct(small)) < EXACT_E_RMS


@pytest.mark.slow
def test_side_by_side_with_dem_bones():
    """At the same bones and influences, E_RMS at most Dem Bones' (py-dem-bones, where installed), and never fewer
    bones than asked."""
    dem = pytest.importorskip("py_dem_bones", reason="py-dem-bones is not installed (the test extra has it)")
    frames, rest, tris = figure_sequence(bulge=0.02, jiggle=0.01)
    for bones in (6, 12):
        ours = ssdr.fit_skinning(rest, frames, bones, triangles=tris)
        theirs = dem.solve_skinning(rest, frames, bones, faces=tris, max_influences=4)
        recon = np.einsum("bv,fbij,vj->fvi", theirs.weights, theirs.transforms[:, :, :3, :],
                          np.c_[rest, np.ones(len(rest))])
        e_ours = ssdr.e_rms(rest, frames, ours.reconstruct(rest))
        e_theirs = ssdr.e_rms(rest, frames, recon)
        assert e_ours <= e_theirs, (bones, e_ours, e_theirs)
        assert len(np.unique(ours.joints[ours.weights > 0])) == bones


@pytest.mark.slow
def test_400_frames_of_10000_vertices_with_30_bones_fit_in_2_gib():
    """The issue's bound, measured with tracemalloc (numpy's allocations) around the fit alone."""
    import tracemalloc

    from test_fit_sequences import snake_sequence

    frames, rest, tris = snake_sequence()
    tracemalloc.start()
    try:
        fit = ssdr.fit_skinning(rest, frames, 30, triangles=tris, iterations=10)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 2 * 2**30, peak
    assert fit.bone_count == 30 and len(np.unique(fit.joints[fit.weights > 0])) == 30
    assert ssdr.e_rms(rest, frames, fit.reconstruct(rest)) < 1.0  # rigid segments: a good fit, not just a small one
