"""viewer.core.transforms against scipy's Rotation / Slerp and analytic answers (hypothesis for round trips)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from viewer.core import transforms as tf

# float64 rotations composed from a handful of trig calls on unit-size values.
ROT_TOL = 1e-10
# decompose(trs(...)) divides by scales down to SCALE_MIN; the relative error grows like 1 / scale.
DECOMPOSE_TOL = 1e-8
# Scales in [SCALE_MIN, SCALE_MAX]: a near-zero scale makes the rotation ill-defined, so it is excluded.
SCALE_MIN, SCALE_MAX = 0.05, 20.0
# Angles kept this far from ±π where the twist (or the swing) is on the branch cut.
BRANCH_MARGIN = 1e-3

settings.register_profile("psd", max_examples=60, deadline=None, derandomize=True)
settings.load_profile("psd")

unit = st.floats(-1.0, 1.0, allow_nan=False)
quats = st.tuples(unit, unit, unit, unit).filter(lambda v: np.linalg.norm(v) > 0.1).map(
    lambda v: np.asarray(v) / np.linalg.norm(v))
axes = st.tuples(unit, unit, unit).filter(lambda v: np.linalg.norm(v) > 0.1).map(
    lambda v: np.asarray(v) / np.linalg.norm(v))
vec3 = st.tuples(*[st.floats(-100.0, 100.0, allow_nan=False)] * 3).map(np.asarray)
scale3 = st.tuples(*[st.floats(SCALE_MIN, SCALE_MAX)] * 3).map(np.asarray)
angles = st.floats(-np.pi + BRANCH_MARGIN, np.pi - BRANCH_MARGIN)


def same_rotation(q0, q1, tol=ROT_TOL):
    """q and −q are the same rotation."""
    q0, q1 = np.asarray(q0), np.asarray(q1)
    return min(np.abs(q0 - q1).max(), np.abs(q0 + q1).max()) < tol


@given(quats)
def test_quat_to_matrix_matches_scipy(q):
    np.testing.assert_allclose(tf.quat_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=ROT_TOL)


@given(quats)
def test_matrix_to_quat_round_trip_and_scipy(q):
    m = Rotation.from_quat(q).as_matrix()
    back = tf.matrix_to_quat(m)
    assert same_rotation(back, q)
    assert same_rotation(back, Rotation.from_matrix(m).as_quat())
    assert back[3] >= 0


@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, -1], [1, 1, 1]])
def test_matrix_to_quat_at_180_degrees(axis):
    # trace = −1: the w pivot is useless, one of the x/y/z pivots must be chosen.
    m = Rotation.from_rotvec(np.pi * np.asarray(axis, float) / np.linalg.norm(axis)).as_matrix()
    q = tf.matrix_to_quat(m)
    np.testing.assert_allclose(tf.quat_to_matrix(q), m, atol=ROT_TOL)


def test_batched_shapes():
    q = Rotation.random(7, random_state=3).as_quat()
    assert tf.quat_to_matrix(q).shape == (7, 3, 3)
    assert tf.matrix_to_quat(tf.quat_to_matrix(q)).shape == (7, 4)
    assert tf.quat_multiply(q, q[0]).shape == (7, 4)
    assert tf.trs_matrix(np.zeros((7, 3)), q, np.ones((7, 3))).shape == (7, 4, 4)
    t, r, s = tf.decompose_matrix(tf.trs_matrix(np.zeros((7, 3)), q, np.ones((7, 3))))
    assert t.shape == (7, 3) and r.shape == (7, 4) and s.shape == (7, 3)
    np.testing.assert_allclose(tf.twist_angle(q, [0, 0, 1]),
                               [tf.twist_angle(qi, [0, 0, 1]) for qi in q], atol=ROT_TOL)


@given(quats, quats)
def test_quat_multiply_composes_like_scipy(a, b):
    expected = (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()
    assert same_rotation(tf.quat_multiply(a, b), expected)
    # a ⊗ b applies b first.
    v = np.array([0.3, -1.2, 0.7])
    np.testing.assert_allclose(tf.quat_rotate(tf.quat_multiply(a, b), v),
                               Rotation.from_quat(a).apply(Rotation.from_quat(b).apply(v)), atol=ROT_TOL)


@given(quats)
def test_conjugate_is_the_inverse(q):
    np.testing.assert_allclose(tf.quat_multiply(q, tf.quat_conjugate(q)), [0, 0, 0, 1], atol=ROT_TOL)


def test_normalize_zero_gives_identity():
    np.testing.assert_array_equal(tf.quat_normalize([0.0, 0.0, 0.0, 0.0]), [0, 0, 0, 1])
    np.testing.assert_allclose(tf.quat_normalize([0.0, 0.0, 3.0, 4.0]), [0, 0, 0.6, 0.8], atol=ROT_TOL)


@given(axes, st.floats(-10.0, 10.0))
def test_axis_angle_matches_scipy_rotvec(axis, angle):
    assert same_rotation(tf.quat_from_axis_angle(axis, angle), Rotation.from_rotvec(axis * angle).as_quat())


@given(vec3, quats, scale3)
def test_trs_matrix_is_t_r_s(t, q, s):
    m = tf.trs_matrix(t, q, s)
    expected = np.eye(4)
    expected[:3, :3] = Rotation.from_quat(q).as_matrix() @ np.diag(s)
    expected[:3, 3] = t
    np.testing.assert_allclose(m, expected, atol=ROT_TOL * 100)


@given(vec3, quats, scale3)
def test_decompose_round_trip(t, q, s):
    t2, q2, s2 = tf.decompose_matrix(tf.trs_matrix(t, q, s))
    np.testing.assert_allclose(t2, t, atol=DECOMPOSE_TOL)
    np.testing.assert_allclose(s2, s, rtol=DECOMPOSE_TOL)
    assert same_rotation(q2, q, DECOMPOSE_TOL / SCALE_MIN)


def test_decompose_zero_scale_gives_identity_rotation():
    # A collapsed axis leaves no direction to read a rotation from; the glTF loader relies on the identity here.
    m = tf.trs_matrix([1.0, 2.0, 3.0], tf.quat_from_axis_angle([0.0, 0.0, 1.0], 0.7), [0.0, 2.0, 1.0])
    t, q, s = tf.decompose_matrix(np.stack([m, tf.trs_matrix(np.zeros(3), tf.IDENTITY_QUAT, np.ones(3))]))
    np.testing.assert_array_equal(q[0], [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(s[0], [0.0, 2.0, 1.0], atol=ROT_TOL)
    np.testing.assert_allclose(t[0], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(q[1], [0.0, 0.0, 0.0, 1.0], atol=ROT_TOL)


@given(vec3, quats, scale3, st.sampled_from([(-1, 1, 1), (1, -1, 1), (1, 1, -1), (-1, -1, -1)]))
def test_decompose_mirrored_matrix_rebuilds_it(t, q, s, signs):
    m = tf.trs_matrix(t, q, s * np.asarray(signs))
    t2, q2, s2 = tf.decompose_matrix(m)
    assert s2[0] < 0 and (s2[1:] > 0).all()
    np.testing.assert_allclose(tf.trs_matrix(t2, q2, s2), m, atol=DECOMPOSE_TOL * SCALE_MAX)


# --- slerp ---------------------------------------------------------------------------------------------------


@given(quats, quats)
def test_slerp_endpoints(q0, q1):
    assert same_rotation(tf.slerp(q0, q1, 0.0), q0)
    assert same_rotation(tf.slerp(q0, q1, 1.0), q1)


@given(quats, quats, st.floats(0.0, 1.0))
def test_slerp_matches_scipy_and_takes_the_short_way(q0, q1, t):
    expected = Slerp([0.0, 1.0], Rotation.from_quat([q0, q1]))([t]).as_quat()[0]  # scipy: shortest path too
    got = tf.slerp(q0, q1, t)
    assert same_rotation(got, expected, 1e-8)
    # Angle travelled is t × the (short) angle between the keys.
    total = (Rotation.from_quat(q0).inv() * Rotation.from_quat(q1)).magnitude()
    travelled = (Rotation.from_quat(q0).inv() * Rotation.from_quat(got)).magnitude()
    assert travelled == pytest.approx(t * total, abs=1e-7)


def test_slerp_midpoint_analytic():
    q0 = tf.quat_from_axis_angle([0, 0, 1], 0.0)
    q1 = tf.quat_from_axis_angle([0, 0, 1], np.pi / 2)
    np.testing.assert_allclose(tf.slerp(q0, q1, 0.5), tf.quat_from_axis_angle([0, 0, 1], np.pi / 4), atol=ROT_TOL)
    # The same rotation written as −q1 still gives the 45° midpoint (shortest path), not a 225° detour.
    assert same_rotation(tf.slerp(q0, -q1, 0.5), tf.quat_from_axis_angle([0, 0, 1], np.pi / 4))


def test_slerp_of_nearly_equal_keys_is_finite():
    q0 = tf.quat_from_axis_angle([0, 1, 0], 0.3)
    q1 = tf.quat_from_axis_angle([0, 1, 0], 0.3 + 1e-9)
    mid = tf.slerp(q0, q1, 0.5)
    assert np.isfinite(mid).all()
    assert same_rotation(mid, tf.quat_from_axis_angle([0, 1, 0], 0.3 + 5e-10))


# --- swing / twist -------------------------------------------------------------------------------------------


def perpendicular(axis, other):
    p = np.cross(axis, other)
    n = np.linalg.norm(p)
    return p / n if n > 1e-3 else np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])


@given(axes, angles, axes, angles)
def test_twist_angle_ignores_a_perpendicular_swing(axis, theta, other, beta):
    swing = tf.quat_from_axis_angle(perpendicular(axis, other), beta)
    twist = tf.quat_from_axis_angle(axis, theta)
    for q in (tf.quat_multiply(swing, twist), -tf.quat_multiply(swing, twist)):
        assert tf.twist_angle(q, axis) == pytest.approx(theta, abs=1e-9)
    s2, t2 = tf.swing_twist(tf.quat_multiply(swing, twist), axis)
    assert same_rotation(t2, twist, 1e-9)
    assert same_rotation(s2, swing, 1e-9)
    assert abs(np.dot(s2[:3], axis)) < 1e-9  # swing axis ⊥ twist axis
    np.testing.assert_allclose(tf.quat_multiply(s2, t2), tf.quat_multiply(swing, twist), atol=ROT_TOL)


@given(quats, axes)
def test_swing_twist_recomposes_any_rotation(q, axis):
    swing, twist = tf.swing_twist(q, axis)
    if np.linalg.norm(np.cross(twist[:3], axis)) > 1e-9:
        pytest.fail("twist is not about the axis")
    assert abs(np.dot(swing[:3], axis)) < 1e-9
    assert same_rotation(tf.quat_multiply(swing, twist), q)


@given(axes, st.floats(-np.pi, np.pi))
def test_twist_angle_inverts_axis_angle(axis, theta):
    got = tf.twist_angle(tf.quat_from_axis_angle(axis, theta), axis)
    assert -np.pi < got <= np.pi
    expected = np.pi if theta == -np.pi else theta  # the range is (−π, π]
    assert got == pytest.approx(expected, abs=1e-9)


def test_twist_angle_sign_and_range():
    z = [0, 0, 1]
    assert tf.twist_angle(tf.quat_from_axis_angle(z, 0.5), z) == pytest.approx(0.5)
    assert tf.twist_angle(tf.quat_from_axis_angle(z, -0.5), z) == pytest.approx(-0.5)
    assert tf.twist_angle(tf.quat_from_axis_angle(z, 0.5), [0, 0, -1]) == pytest.approx(-0.5)
    assert tf.twist_angle([0.0, 0.0, 1.0, 0.0], z) == pytest.approx(np.pi)
    assert tf.twist_angle([0.0, 0.0, -1.0, 0.0], z) == pytest.approx(np.pi)
    # 270° is −90°.
    assert tf.twist_angle(tf.quat_from_axis_angle(z, 1.5 * np.pi), z) == pytest.approx(-0.5 * np.pi)
    # A pure 180° swing has no twist.
    assert tf.twist_angle(tf.quat_from_axis_angle([1, 0, 0], np.pi), z) == pytest.approx(0.0)
