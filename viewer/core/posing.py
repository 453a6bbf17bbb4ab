"""From a pose (axis values, an animation time) to the local transform of every node.

Twist axes rotate their joint by ``value`` degrees about ``rotation_axis`` after the rest rotation
(CONVENTIONS.md). With an animation, a twist axis the pose does not name is read back from the animated rotation as
its twist about ``rotation_axis`` (swing–twist decomposition), and one the pose names replaces that twist, keeping
the swing. Swing axes (two components per joint) read and set the swing part about ``twist_axis`` the same way,
keeping the twist (docs/rig-format.md). Helper joints take the offsets the pose space interpolates for them
(:func:`helper_offsets`, :func:`apply_helpers`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from viewer.core import animation as animation_sampling
from viewer.core import transforms
from viewer.core.model import Scene
from viewer.core.posespace import PoseSpace
from viewer.core.skeleton import NodePose


def joint_rotation(rest_q: np.ndarray, degrees) -> np.ndarray:
    """A joint's local rotation for ``--joint NAME=RX,RY,RZ``: ``q_rest · q_z · q_y · q_x`` (degrees about the
    joint's own local X, Y and Z axes, applied X first), CONVENTIONS.md."""
    rx, ry, rz = (np.radians(float(a)) for a in degrees)
    q = transforms.quat_multiply(transforms.quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), rz),
                                 transforms.quat_multiply(
                                     transforms.quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), ry),
                                     transforms.quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), rx)))
    return transforms.quat_multiply(rest_q, q)


def pose_nodes(scene: Scene, pose_space: PoseSpace | None, rest: NodePose, pose: Mapping[str, float] | None = None,
               *, animation: int | None = None, time: float = 0.0,
               joints: Mapping[int, tuple[float, float, float]] | None = None) -> tuple[NodePose, dict[str, float]]:
    """Local transforms of every node, and the complete axis values, for a pose.

    Parameters
    ----------
    scene : Scene
    pose_space : PoseSpace or None (a plain glTF: only the animation poses the nodes)
    rest : NodePose, the scene's rest pose (not modified)
    pose : axis name -> value (its own units), a subset of the axes
    animation : int, optional; sampled at ``time`` seconds first
    joints : node index -> (rx, ry, rz) degrees, optional: those joints' rotations set directly
        (:func:`joint_rotation`) after the animation; a joint axis on such a joint that the pose does not name is
        read back from it (as from an animation)

    Returns
    -------
    node_pose : NodePose, a new pose
    values : dict, every axis's value (defaults for the axes the pose does not name, or read back from the animation)
    """
    pose = dict(pose or {})
    node_pose = (animation_sampling.sample_animation(scene, animation, time, base=rest)
                 if animation is not None else rest.copy())
    joints = dict(joints or {})
    for node, degrees in joints.items():
        node_pose.rotation[node] = joint_rotation(rest.rotation[node], degrees)
    if pose_space is None:
        return node_pose, {}
    values = pose_space.complete(pose)
    swings: dict[int, list] = {}
    for axis in pose_space.axes:
        if axis.kind == "swing":
            swings.setdefault(axis.joint, []).append(axis)
    for joint, components in swings.items():  # swing first: a twist axis on the same joint then keeps it
        _pose_swing(node_pose, rest, joint, components, values, pose, read_back=animation is not None or
                    joint in joints)
    for axis in pose_space.axes:
        if axis.kind != "twist":
            continue
        direction = np.asarray(axis.rotation_axis)
        rest_q = rest.rotation[axis.joint]
        relative = transforms.quat_multiply(transforms.quat_conjugate(rest_q), node_pose.rotation[axis.joint])
        swing, _twist = transforms.swing_twist(relative, direction)
        if axis.name in pose or (animation is None and axis.joint not in joints):
            angle = np.radians(values[axis.name])
        else:
            angle = transforms.twist_angle(relative, direction)
            values[axis.name] = float(np.degrees(angle))
        twist = transforms.quat_from_axis_angle(direction, angle)
        node_pose.rotation[axis.joint] = transforms.quat_multiply(rest_q, transforms.quat_multiply(swing, twist))
    return node_pose, values


def swing_basis(twist_axis) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, b₁, b₂)``: the unit twist axis and the two directions a swing's rotation vector is measured along.

    ``b₁`` is the first of the local X, Y, Z axes least aligned with ``t``, made orthogonal to ``t`` and normalised;
    ``b₂ = t × b₁`` (docs/rig-format.md). Each ``(3,) float64``.
    """
    t = np.asarray(twist_axis, np.float64)
    t = t / np.linalg.norm(t)
    e = np.eye(3)[int(np.argmin(np.abs(t) + np.arange(3) * 1e-12))]  # first of the least aligned, on ties
    b1 = e - (e @ t) * t
    b1 /= np.linalg.norm(b1)
    return t, b1, np.cross(t, b1)


def swing_components(relative_q, twist_axis) -> tuple[float, float]:
    """The swing axis values (degrees) of a joint's relative rotation ``q_rest⁻¹ · q_local``: the components of its
    swing's rotation vector along ``b₁`` and ``b₂`` (:func:`swing_basis`); the same for ``q`` and ``−q`` and under
    any twist about ``twist_axis``."""
    t, b1, b2 = swing_basis(twist_axis)
    swing, _twist = transforms.swing_twist(np.asarray(relative_q, np.float64), t)
    s = transforms.quat_to_rotvec(swing)
    return float(np.degrees(s @ b1)), float(np.degrees(s @ b2))


def swing_rotation(x_degrees: float, y_degrees: float, twist_axis) -> np.ndarray:
    """The swing quaternion of swing values ``(x, y)`` degrees: the rotation vector ``x b₁ + y b₂``."""
    _t, b1, b2 = swing_basis(twist_axis)
    return transforms.quat_from_rotvec(np.radians(float(x_degrees)) * b1 + np.radians(float(y_degrees)) * b2)


def _pose_swing(node_pose: NodePose, rest: NodePose, joint: int, components, values: dict, pose: Mapping,
                *, read_back: bool) -> None:
    """Set (or, for the components the pose does not name while an animation or ``--joint`` moves the joint, read
    back) the swing of ``joint`` from its swing axes, keeping its twist about the twist axis."""
    twist_axis = components[0].twist_axis
    rest_q = rest.rotation[joint]
    relative = transforms.quat_multiply(transforms.quat_conjugate(rest_q), node_pose.rotation[joint])
    _swing, twist = transforms.swing_twist(relative, np.asarray(twist_axis, np.float64))
    read = dict(zip(("x", "y"), swing_components(relative, twist_axis)))
    xy = {"x": 0.0, "y": 0.0}
    for axis in components:
        if axis.name in pose or not read_back:
            xy[axis.swing] = values[axis.name]
        else:
            xy[axis.swing] = read[axis.swing]
            values[axis.name] = read[axis.swing]
    swing = swing_rotation(xy["x"], xy["y"], twist_axis)
    node_pose.rotation[joint] = transforms.quat_multiply(rest_q, transforms.quat_multiply(swing, twist))


def helper_offsets(examples, weights) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """The helper joints' offsets at a pose: ``{joint: (rotation xyzw, translation)}`` from the examples' helper
    offsets blended with their cardinal weights ``weights`` (one per example, the default pose contributing the
    identity): translation ``Σ_k ℓ_k t_k``; rotation the normalised ``Σ_k ℓ_k q_k + (1 − Σ_k ℓ_k) · 1`` with each
    ``q_k`` in the hemisphere of the identity (docs/rig-format.md). At an example (one-hot weights) each helper has
    exactly that example's offset."""
    sums: dict[int, list] = {}
    for example, w in zip(examples, weights):
        for h in example.helpers:
            acc = sums.setdefault(h.joint, [np.zeros(4), np.zeros(3), 0.0])
            q = np.asarray(h.rotation, np.float64)
            q = -q if q[3] < 0 else q
            acc[0] += float(w) * q
            acc[1] += float(w) * np.asarray(h.translation, np.float64)
            acc[2] += float(w)
    out = {}
    for joint, (q, t, total) in sums.items():
        q = q + (1.0 - total) * np.array([0.0, 0.0, 0.0, 1.0])
        n = float(np.linalg.norm(q))
        out[joint] = (q / n if n > 1e-12 else np.array([0.0, 0.0, 0.0, 1.0]), t)
    return out


def apply_helpers(node_pose: NodePose, offsets: Mapping[int, tuple[np.ndarray, np.ndarray]]) -> None:
    """Apply helper offsets (:func:`helper_offsets`) to the posed helper joints: ``R · q_offset`` and
    ``T + t_offset`` in the joint's local frame (after the animation, before skinning)."""
    for joint, (q, t) in offsets.items():
        node_pose.rotation[joint] = transforms.quat_multiply(node_pose.rotation[joint], q)
        node_pose.translation[joint] = np.asarray(node_pose.translation[joint], np.float64) + t


def node_morph_weights(scene: Scene, index: int, node_pose: NodePose | None) -> np.ndarray:
    """The morph weights of mesh node ``index``: animated, else the node's, else the mesh's. ``(T,) float64``."""
    node = scene.nodes[index]
    if node_pose is not None and node_pose.weights and index in node_pose.weights:
        return np.asarray(node_pose.weights[index], np.float64)
    if node.weights is not None:
        return np.asarray(node.weights, np.float64)
    return np.asarray(scene.meshes[node.mesh].weights, np.float64)
