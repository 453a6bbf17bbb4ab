"""Animation sampling on hand-built channels, against the glTF spec (Appendix C) and scipy's interpolators."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline
from scipy.spatial.transform import Rotation, Slerp

from viewer.core.animation import animation_duration, sample_animation, sample_channel
from viewer.core.model import Animation, Channel, Mesh, Node, Primitive, Scene
from viewer.core.skeleton import NodePose
from viewer.errors import PsdError

# float64 interpolation of unit-size values.
SAMPLE_TOL = 1e-12
# Interpolated quaternions vs scipy's Slerp (a different formula: exp/log of the relative rotation).
ROT_TOL = 1e-9

TIMES = np.array([0.0, 1.0, 3.0])
TRANSLATIONS = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [-1.0, 0.0, 5.0]])
ROTATIONS = Rotation.from_euler("xyz", [[0, 0, 0], [0.3, 1.0, -0.4], [2.0, -0.5, 1.5]]).as_quat()
# Tangents: in-tangent a_k and out-tangent b_k differ on purpose (a C0-only spline).
IN_TANGENTS = np.array([[9.0, 9.0, 9.0], [0.5, -1.0, 2.0], [1.0, 1.0, -3.0]])
OUT_TANGENTS = np.array([[2.0, 0.0, -1.0], [-0.5, 3.0, 1.0], [9.0, 9.0, 9.0]])


def interleave(a, v, b):
    """glTF CUBICSPLINE storage: per key, in-tangent, value, out-tangent."""
    return np.stack([a, v, b], axis=1).reshape(-1, np.shape(v)[1])


def scene_with(*channels: Channel) -> Scene:
    prim = Primitive(np.zeros((3, 3), np.float32), None, np.array([[0, 1, 2]], np.uint32))
    nodes = [Node("n0", translation=np.array([7.0, 7.0, 7.0])), Node("n1", mesh=0), Node("n2")]
    meshes = [Mesh("m", [prim], np.array([0.1, 0.2]), ["a", "b"])]
    return Scene("anim.gltf", nodes, meshes, [], [Animation("a", list(channels))], roots=[0, 1, 2])


def same_rotation(q0, q1, tol=ROT_TOL):
    return min(np.abs(np.asarray(q0) - q1).max(), np.abs(np.asarray(q0) + q1).max()) < tol


@pytest.mark.parametrize("interpolation", ["STEP", "LINEAR", "CUBICSPLINE"])
def test_key_times_give_the_keyframes(interpolation):
    if interpolation == "CUBICSPLINE":
        tv = interleave(IN_TANGENTS, TRANSLATIONS, OUT_TANGENTS)
        rv = interleave(np.ones((3, 4)), ROTATIONS, np.ones((3, 4)))
    else:
        tv, rv = TRANSLATIONS, ROTATIONS
    scene = scene_with(Channel(0, "translation", interpolation, TIMES, tv),
                       Channel(2, "rotation", interpolation, TIMES, rv))
    for k, t in enumerate(TIMES):
        pose = sample_animation(scene, 0, t)
        np.testing.assert_allclose(pose.translation[0], TRANSLATIONS[k], atol=SAMPLE_TOL)
        assert same_rotation(pose.rotation[2], ROTATIONS[k])


def test_linear_midpoints_and_slerp():
    scene = scene_with(Channel(0, "translation", "LINEAR", TIMES, TRANSLATIONS),
                       Channel(2, "rotation", "LINEAR", TIMES, ROTATIONS))
    pose = sample_animation(scene, 0, 2.0)  # halfway through [1, 3]
    np.testing.assert_allclose(pose.translation[0], (TRANSLATIONS[1] + TRANSLATIONS[2]) / 2, atol=SAMPLE_TOL)
    oracle = Slerp(TIMES, Rotation.from_quat(ROTATIONS))
    for t in (0.25, 0.5, 1.7, 2.0, 2.9):
        assert same_rotation(sample_animation(scene, 0, t).rotation[2], oracle([t]).as_quat()[0])


def test_linear_rotation_takes_the_short_way_across_a_sign_flip():
    # The second key is written as −q: the same rotation. Slerp must not swing the long way round.
    q0 = Rotation.from_rotvec([0, 0, 0.2]).as_quat()
    q1 = -Rotation.from_rotvec([0, 0, 0.6]).as_quat()
    ch = Channel(0, "rotation", "LINEAR", np.array([0.0, 1.0]), np.stack([q0, q1]))
    assert same_rotation(sample_channel(ch, 0.5), Rotation.from_rotvec([0, 0, 0.4]).as_quat())


def test_step_holds_the_previous_key():
    ch = Channel(0, "translation", "STEP", TIMES, TRANSLATIONS)
    np.testing.assert_array_equal(sample_channel(ch, 0.999), TRANSLATIONS[0])
    np.testing.assert_array_equal(sample_channel(ch, 1.0), TRANSLATIONS[1])
    np.testing.assert_array_equal(sample_channel(ch, 2.5), TRANSLATIONS[1])
    np.testing.assert_array_equal(sample_channel(ch, 3.0), TRANSLATIONS[2])
    rot = Channel(0, "rotation", "STEP", TIMES, ROTATIONS)
    np.testing.assert_allclose(sample_channel(rot, 2.5), ROTATIONS[1], atol=SAMPLE_TOL)


def test_time_is_clamped_to_the_keys():
    ch = Channel(0, "translation", "LINEAR", TIMES, TRANSLATIONS)
    np.testing.assert_array_equal(sample_channel(ch, -5.0), TRANSLATIONS[0])
    np.testing.assert_array_equal(sample_channel(ch, 99.0), TRANSLATIONS[-1])
    late = Channel(0, "translation", "LINEAR", TIMES + 2.0, TRANSLATIONS)  # first key at 2 s
    np.testing.assert_array_equal(sample_channel(late, 0.0), TRANSLATIONS[0])


def test_single_key_is_constant():
    ch = Channel(0, "scale", "LINEAR", np.array([0.5]), np.array([[2.0, 3.0, 4.0]]))
    for t in (0.0, 0.5, 10.0):
        np.testing.assert_array_equal(sample_channel(ch, t), [2.0, 3.0, 4.0])


def test_cubicspline_with_zero_tangents_is_smoothstep():
    # a = b = 0: p(s) = v0 + (3s² − 2s³)(v1 − v0).
    zeros = np.zeros_like(TRANSLATIONS)
    ch = Channel(0, "translation", "CUBICSPLINE", TIMES, interleave(zeros, TRANSLATIONS, zeros))
    for t, k, s in ((0.25, 0, 0.25), (0.5, 0, 0.5), (2.5, 1, 0.75)):
        expected = TRANSLATIONS[k] + (3 * s ** 2 - 2 * s ** 3) * (TRANSLATIONS[k + 1] - TRANSLATIONS[k])
        np.testing.assert_allclose(sample_channel(ch, t), expected, atol=SAMPLE_TOL)


def test_cubicspline_with_tangents_matches_a_hermite_spline():
    # Oracle: scipy's cubic Hermite spline on each interval, with end slopes b_k (out of key k) and a_{k+1}
    # (into key k+1), in value units per second — the spec's tangents, which it scales by Δ = t_{k+1} − t_k.
    ch = Channel(0, "translation", "CUBICSPLINE", TIMES, interleave(IN_TANGENTS, TRANSLATIONS, OUT_TANGENTS))
    for k in range(len(TIMES) - 1):
        spline = CubicHermiteSpline(TIMES[k:k + 2], TRANSLATIONS[k:k + 2],
                                    np.stack([OUT_TANGENTS[k], IN_TANGENTS[k + 1]]))
        for t in np.linspace(TIMES[k], TIMES[k + 1], 7):
            np.testing.assert_allclose(sample_channel(ch, t), spline(t), atol=1e-10)


def test_cubicspline_rotation_is_normalised():
    tangents = np.full((3, 4), 0.7)
    ch = Channel(0, "rotation", "CUBICSPLINE", TIMES, interleave(tangents, ROTATIONS, tangents))
    for t in (0.3, 1.5, 2.2):
        assert np.linalg.norm(sample_channel(ch, t)) == pytest.approx(1.0, abs=SAMPLE_TOL)


def test_weights_channel_gives_per_node_morph_weights():
    w = np.array([[0.0, 1.0], [1.0, 0.0]])
    scene = scene_with(Channel(1, "weights", "LINEAR", np.array([0.0, 2.0]), w))
    pose = sample_animation(scene, 0, 0.5)
    np.testing.assert_allclose(pose.weights[1], [0.25, 0.75], atol=SAMPLE_TOL)


def test_undriven_nodes_keep_the_base_pose_and_base_is_not_modified():
    scene = scene_with(Channel(2, "translation", "LINEAR", TIMES, TRANSLATIONS))
    base = NodePose.rest(scene)
    base.translation[0] = [4.0, 5.0, 6.0]
    before = base.copy()
    pose = sample_animation(scene, 0, 1.0, base=base)
    np.testing.assert_array_equal(pose.translation[0], [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(pose.translation[2], TRANSLATIONS[1])
    np.testing.assert_array_equal(base.translation, before.translation)
    # Without a base, undriven nodes are at rest.
    np.testing.assert_array_equal(sample_animation(scene, 0, 1.0).translation[0], [7.0, 7.0, 7.0])


def test_duration_and_bad_requests():
    scene = scene_with(Channel(0, "translation", "LINEAR", TIMES, TRANSLATIONS))
    assert animation_duration(scene, 0) == 3.0
    with pytest.raises(PsdError, match=r"animation 1 does not exist.*anim\.gltf"):
        sample_animation(scene, 1, 0.0)
    with pytest.raises(PsdError, match="finite"):
        sample_animation(scene, 0, float("nan"))
