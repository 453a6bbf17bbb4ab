"""CONVENTIONS.md, enforced: matrix layout (vs pyrr and glTF storage), bone texture layout, quaternion order,
handedness. Oracles: pyrr, scipy, and the glTF spec's column-major storage."""

from __future__ import annotations

import numpy as np
import pyrr
from scipy.spatial.transform import Rotation

from viewer.core.skinning import bone_matrix, bone_texture_data
from viewer.core.transforms import quat_from_axis_angle, quat_rotate, quat_to_matrix, trs_matrix

# float64 arithmetic on values of order 1: a few ulps.
EXACT = 1e-12
# The bone texture is float32.
FLOAT32 = 1e-6

IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]


def test_pyrr_builds_the_transpose_of_our_matrices():
    ours = trs_matrix([1.0, 2.0, 3.0], IDENTITY_Q, [1.0, 1.0, 1.0])
    theirs = pyrr.matrix44.create_from_translation([1.0, 2.0, 3.0])
    np.testing.assert_allclose(ours.T, theirs, atol=EXACT)
    # Ours carries the translation in the last column (column vectors), pyrr in the last row (row vectors).
    np.testing.assert_allclose(ours[:3, 3], [1, 2, 3], atol=EXACT)
    np.testing.assert_allclose(theirs[3, :3], [1, 2, 3], atol=EXACT)


def test_pyrr_quaternion_matrices_are_not_transposed_like_its_translations():
    """A trap pinned: pyrr's ``matrix44.create_from_quaternion`` equals *our* matrix as is (not its transpose), so
    under pyrr's own row-vector rule it rotates the opposite way. ``Quaternion * Vector3`` agrees with us.
    Build rotations with ``viewer.core.transforms``, never from pyrr quaternion matrices."""
    q = Rotation.from_euler("xyz", [0.3, -0.7, 1.1]).as_quat()  # xyzw, pyrr's order too
    ours = trs_matrix([0.0, 0.0, 0.0], q, [1.0, 1.0, 1.0])
    theirs = pyrr.matrix44.create_from_quaternion(pyrr.Quaternion(q))
    np.testing.assert_allclose(theirs, ours, atol=EXACT)
    v = np.array([0.2, 0.5, -1.3])
    np.testing.assert_allclose(ours[:3, :3] @ v, np.asarray(pyrr.Quaternion(q) * pyrr.Vector3(v)), atol=EXACT)
    np.testing.assert_allclose(ours[:3, :3] @ v, Rotation.from_quat(q).apply(v), atol=EXACT)


def test_gltf_column_major_array_reshapes_then_transposes():
    # A glTF node matrix translating by (1, 2, 3): the translation is elements 12, 13, 14 (column-major).
    m16 = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 1, 2, 3, 1]
    m = np.asarray(m16, dtype=np.float64).reshape(4, 4).T
    np.testing.assert_allclose(m, trs_matrix([1, 2, 3], IDENTITY_Q, [1, 1, 1]), atol=EXACT)
    np.testing.assert_allclose(m @ [0, 0, 0, 1], [1, 2, 3, 1], atol=EXACT)


def test_bone_texture_row_4j_plus_c_is_column_c():
    rng = np.random.default_rng(7)
    bones = rng.normal(size=(3, 4, 4))
    texels = bone_texture_data(bones)
    assert texels.shape == (12, 4) and texels.dtype == np.float32
    for j in range(3):
        for c in range(4):
            np.testing.assert_allclose(texels[4 * j + c], bones[j][:, c], atol=FLOAT32)
    np.testing.assert_allclose(bone_matrix(np.arange(len(bones)), texels), bones, atol=FLOAT32)


def test_quaternion_order_is_xyzw_like_scipy():
    q = quat_from_axis_angle([0.0, 0.0, 1.0], 0.5)
    assert q[3] == np.cos(0.25)  # w last
    np.testing.assert_allclose(quat_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=EXACT)
    np.testing.assert_allclose(q, Rotation.from_rotvec([0, 0, 0.5]).as_quat(), atol=EXACT)


def test_rotation_is_right_handed():
    # +90° about +z sends +x to +y, +y to −x (right-handed).
    q = quat_from_axis_angle([0.0, 0.0, 1.0], np.pi / 2)
    np.testing.assert_allclose(quat_rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=EXACT)
    np.testing.assert_allclose(quat_rotate(q, [0.0, 1.0, 0.0]), [-1.0, 0.0, 0.0], atol=EXACT)
    # +90° about +x sends +y to +z.
    qx = quat_from_axis_angle([1.0, 0.0, 0.0], np.pi / 2)
    np.testing.assert_allclose(quat_rotate(qx, [0.0, 1.0, 0.0]), [0.0, 0.0, 1.0], atol=EXACT)
