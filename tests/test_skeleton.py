"""Forward kinematics on small hand-built scenes, a hand-worked skinning case, and the geometry helpers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from viewer.core.skinning import blend_skin_matrix, bone_texture_data, skin_positions
from viewer.core.geometry import bbox_diagonal, bounding_box, vertex_normals
from viewer.core.model import Mesh, Node, Primitive, Scene, Skin
from viewer.core.skeleton import NodePose, local_matrices, skin_joint_matrices, traversal_order, world_matrices
from viewer.core.transforms import quat_from_axis_angle, trs_matrix
from viewer.errors import PsdError

# float64 products of a few matrices with entries of order 1.
FK_TOL = 1e-12
# skin_positions works in float32 (like the GPU): ~1e-7 relative on unit-size coordinates.
SKIN_TOL = 1e-6

Z = np.array([0.0, 0.0, 1.0])


def chain_scene() -> Scene:
    """root(0) → a(1) → b(2), plus a parentless node (3) that the default scene does not list."""
    nodes = [
        Node("root", children=[1], translation=np.array([1.0, 0.0, 0.0]),
             rotation=quat_from_axis_angle(Z, np.pi / 2)),
        Node("a", parent=0, children=[2], translation=np.array([0.0, 2.0, 0.0]), scale=np.array([2.0, 2.0, 2.0])),
        Node("b", parent=1, translation=np.array([0.0, 0.0, 3.0]),
             rotation=quat_from_axis_angle([1.0, 0.0, 0.0], 0.3)),
        Node("loose", translation=np.array([5.0, 5.0, 5.0])),
    ]
    return Scene("chain.gltf", nodes, [], [], [], roots=[0])


def scipy_trs(t, q, s):
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(q).as_matrix() * np.asarray(s)
    m[:3, 3] = t
    return m


def test_world_is_parent_times_local():
    scene = chain_scene()
    world = world_matrices(scene, local_matrices(scene))
    l = [scipy_trs(n.translation, n.rotation, n.scale) for n in scene.nodes]
    np.testing.assert_allclose(world[0], l[0], atol=FK_TOL)
    np.testing.assert_allclose(world[1], l[0] @ l[1], atol=FK_TOL)
    np.testing.assert_allclose(world[2], l[0] @ l[1] @ l[2], atol=FK_TOL)
    np.testing.assert_allclose(world[3], l[3], atol=FK_TOL)  # parentless, not in roots: still reached
    # b's origin by hand: root rotates +90° about z, so a's (0, 2, 0) lands at (−2, 0, 0) + (1, 0, 0);
    # b's (0, 0, 3) is scaled by a's 2 and unaffected by the z rotation: z = 6.
    np.testing.assert_allclose(world[2][:3, 3], [-1.0, 0.0, 6.0], atol=FK_TOL)


def test_traversal_order_puts_parents_first():
    order, parent = traversal_order(chain_scene())
    assert sorted(order.tolist()) == [0, 1, 2, 3]
    pos = {n: i for i, n in enumerate(order.tolist())}
    assert pos[0] < pos[1] < pos[2]
    assert parent.tolist() == [-1, 0, 1, -1]


def test_cycle_is_an_error_not_a_hang():
    nodes = [Node("a", parent=1, children=[1]), Node("b", parent=0, children=[0]), Node("ok")]
    scene = Scene("loop.gltf", nodes, [], [], [], roots=[2])
    with pytest.raises(PsdError, match=r"cycle.*loop\.gltf"):
        world_matrices(scene, local_matrices(scene))


def test_child_listed_twice_is_visited_once():
    nodes = [Node("r", children=[1, 1]), Node("c", parent=0, translation=np.array([1.0, 0, 0]))]
    scene = Scene("dup.gltf", nodes, [], [], [], roots=[0, 0])
    order, _ = traversal_order(scene)
    assert order.tolist() == [0, 1]


def test_matrix_node_keeps_its_matrix_until_the_pose_changes_it():
    # A matrix with shear cannot be written as TRS: if it survives, it was used verbatim.
    m = np.eye(4)
    m[0, 1] = 0.5
    m[:3, 3] = [1.0, 2.0, 3.0]
    node = Node("m", matrix=m, translation=np.array([1.0, 2.0, 3.0]))
    scene = Scene("m.gltf", [node], [], [], [], roots=[0])
    np.testing.assert_array_equal(local_matrices(scene)[0], m)
    pose = NodePose.rest(scene)
    np.testing.assert_array_equal(local_matrices(scene, pose)[0], m)
    pose.rotation[0] = quat_from_axis_angle(Z, 0.25)
    np.testing.assert_allclose(local_matrices(scene, pose)[0],
                               scipy_trs([1, 2, 3], pose.rotation[0], [1, 1, 1]), atol=FK_TOL)


def test_pose_overrides_trs_and_rest_is_not_touched():
    scene = chain_scene()
    pose = NodePose.rest(scene)
    pose.translation[1] = [0.0, 0.0, 0.0]
    local = local_matrices(scene, pose)
    np.testing.assert_allclose(local[1][:3, 3], 0.0, atol=FK_TOL)
    np.testing.assert_array_equal(scene.nodes[1].translation, [0.0, 2.0, 0.0])


def test_pose_of_the_wrong_size_is_an_error():
    scene = chain_scene()
    pose = NodePose.rest(scene)
    pose.rotation = pose.rotation[:2]
    with pytest.raises(PsdError, match="rotation"):
        local_matrices(scene, pose)


def test_rest_pose_weights_come_from_node_then_mesh():
    prim = Primitive(np.zeros((3, 3), np.float32), None, np.array([[0, 1, 2]], np.uint32))
    meshes = [Mesh("m", [prim], np.array([0.25, 0.5]), ["a", "b"])]
    nodes = [Node("plain", mesh=0), Node("override", mesh=0, weights=np.array([1.0, 0.0])), Node("empty")]
    pose = NodePose.rest(Scene("w.gltf", nodes, meshes, [], [], roots=[0, 1, 2]))
    assert set(pose.weights) == {0, 1}
    np.testing.assert_array_equal(pose.weights[0], [0.25, 0.5])
    np.testing.assert_array_equal(pose.weights[1], [1.0, 0.0])


# --- a hand-worked skinning case ------------------------------------------------------------------------------


def two_bone_scene(bone2_translation) -> Scene:
    """Bone 1 at the origin (root), bone 2 its child at ``bone2_translation``; bound in this rest pose."""
    nodes = [Node("bone1", children=[1]), Node("bone2", parent=0, translation=np.asarray(bone2_translation, float))]
    ibm = np.stack([np.eye(4), np.linalg.inv(trs_matrix(bone2_translation, [0, 0, 0, 1], [1, 1, 1]))])
    return Scene("two.gltf", nodes, [], [Skin("skin", [0, 1], ibm)], [], roots=[0])


def skin_one_vertex(scene: Scene, pose: NodePose) -> np.ndarray:
    bones = skin_joint_matrices(scene, 0, world_matrices(scene, local_matrices(scene, pose)))
    return skin_positions(np.array([[1.0, 0.0, 0.0]], np.float32), blend_skin_matrix(np.array([[0, 1]]),
                          np.array([[0.5, 0.5]], np.float32), bone_texture_data(bones)))[0]


def test_hand_worked_two_bone_blend_about_the_origin():
    # Bone 2 sits at the origin and turns +90° about z. The vertex (1, 0, 0), half on each bone:
    #   bone 1 (identity)        : (1, 0, 0)
    #   bone 2 (Rz90, IBM = I)   : Rz90 · (1, 0, 0) = (0, 1, 0)
    #   linear blend 0.5 / 0.5   : (0.5, 0.5, 0)   — inside the arc, as linear blend skinning does (candy wrapper).
    scene = two_bone_scene([0.0, 0.0, 0.0])
    pose = NodePose.rest(scene)
    pose.rotation[1] = quat_from_axis_angle(Z, np.pi / 2)
    np.testing.assert_allclose(skin_one_vertex(scene, pose), [0.5, 0.5, 0.0], atol=SKIN_TOL)


def test_hand_worked_two_bone_blend_about_an_offset_joint():
    # Bone 2 sits at (2, 0, 0), IBM = translate(−2, 0, 0), and turns +90° about z around its own origin.
    #   bone 2: IBM · (1, 0, 0) = (−1, 0, 0); Rz90 · (−1, 0, 0) = (0, −1, 0); + (2, 0, 0) = (2, −1, 0)
    #   bone 1: (1, 0, 0)
    #   blend : 0.5 (1, 0, 0) + 0.5 (2, −1, 0) = (1.5, −0.5, 0)
    scene = two_bone_scene([2.0, 0.0, 0.0])
    pose = NodePose.rest(scene)
    np.testing.assert_allclose(skin_one_vertex(scene, pose), [1.0, 0.0, 0.0], atol=SKIN_TOL)  # bind pose
    pose.rotation[1] = quat_from_axis_angle(Z, np.pi / 2)
    np.testing.assert_allclose(skin_one_vertex(scene, pose), [1.5, -0.5, 0.0], atol=SKIN_TOL)


def test_unknown_skin_is_an_error():
    scene = two_bone_scene([0.0, 0.0, 0.0])
    with pytest.raises(PsdError, match="skin 3"):
        skin_joint_matrices(scene, 3, world_matrices(scene, local_matrices(scene)))


# --- geometry ----------------------------------------------------------------------------------------------------


def icosahedron():
    p = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p], [0, -1, -p], [0, 1, -p],
                  [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    return v, f


def test_icosahedron_normals_are_the_unit_positions():
    # Analytic truth (as trimesh tests it): by symmetry each vertex normal points away from the centre.
    v, f = icosahedron()
    n = vertex_normals(v, f)
    assert n.dtype == np.float32 and n.shape == (12, 3)
    np.testing.assert_allclose(n, v / np.linalg.norm(v, axis=1, keepdims=True), atol=SKIN_TOL)


def test_normals_are_area_weighted_and_isolated_vertices_are_zero():
    # Vertex 0 is shared by a big triangle in the z = 0 plane (normal +z, area 50) and a small one in the
    # x = 0 plane (normal +x, area 0.5): the sum is (0.5·2, 0, 50·2) before normalising. Vertex 6 is unused.
    v = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0], [7, 7, 7]], float)
    f = np.array([[0, 1, 2], [0, 3, 4]])
    n = vertex_normals(v, f)
    expected = np.array([1.0, 0.0, 100.0]) / np.hypot(1.0, 100.0)
    np.testing.assert_allclose(n[0], expected, atol=SKIN_TOL)
    np.testing.assert_allclose(n[1], [0, 0, 1], atol=SKIN_TOL)
    np.testing.assert_allclose(n[3], [1, 0, 0], atol=SKIN_TOL)
    np.testing.assert_array_equal(n[5], 0.0)
    np.testing.assert_array_equal(n[6], 0.0)
    np.testing.assert_array_equal(vertex_normals(v, np.zeros((0, 3), int)), 0.0)


def test_bounds():
    v = np.array([[1, -2, 3], [-4, 5, 0.5]], np.float32)
    lo, hi = bounding_box(v)
    np.testing.assert_array_equal(lo, [-4, -2, 0.5])
    np.testing.assert_array_equal(hi, [1, 5, 3])
    assert bbox_diagonal(v) == pytest.approx(np.sqrt(25 + 49 + 6.25))
    assert bbox_diagonal(np.zeros((0, 3))) == 0.0
