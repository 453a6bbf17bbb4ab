"""From a pose (axis values, an animation time) to the local transform of every node.

Joint axes rotate their joint by ``value`` degrees about ``rotation_axis`` after the rest rotation (CONVENTIONS.md).
With an animation, a joint axis the pose does not name is read back from the animated rotation as its twist about
``rotation_axis`` (swing–twist decomposition), and one the pose names replaces that twist, keeping the swing.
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
    for axis in pose_space.axes:
        if axis.joint is None:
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


def node_morph_weights(scene: Scene, index: int, node_pose: NodePose | None) -> np.ndarray:
    """The morph weights of mesh node ``index``: animated, else the node's, else the mesh's. ``(T,) float64``."""
    node = scene.nodes[index]
    if node_pose is not None and node_pose.weights and index in node_pose.weights:
        return np.asarray(node_pose.weights[index], np.float64)
    if node.weights is not None:
        return np.asarray(node.weights, np.float64)
    return np.asarray(scene.meshes[node.mesh].weights, np.float64)
