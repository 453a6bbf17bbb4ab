"""Forward kinematics: node poses → local matrices → world matrices → skin (bone) matrices.

Conventions (CONVENTIONS.md): matrices ``(4, 4)`` for column vectors, ``World(n) = World(parent) @ Local(n)``,
``Local = T @ R @ S`` unless the node has a ``matrix``; bone matrix ``S_j = World(joint_j) @ IBM_j``.
The traversal is iterative with a visited set, so a malformed graph cannot recurse or loop forever.
"""

from __future__ import annotations

import dataclasses
from dataclasses import field

import numpy as np

from viewer.core.skinning import skin_matrices
from viewer.core.model import Scene
from viewer.core.transforms import trs_matrix
from viewer.errors import PsdError, json_pointer


@dataclasses.dataclass
class NodePose:
    """The animatable state of every node of a scene.

    A node that has a ``matrix`` in the file keeps that matrix as long as its translation, rotation and scale
    here are exactly the values the loader gave it; once any of them differs, its local matrix is rebuilt from
    TRS. So poses can be edited in place (``pose.rotation[j] = q``) without marking anything.

    Attributes
    ----------
    translation : (n, 3) float64
    rotation : (n, 4) float64, xyzw
    scale : (n, 3) float64
    weights : dict[int, (T,) float64]
        Morph weights per mesh node; a mesh node absent here uses its rest weights.
    """

    translation: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray
    weights: dict[int, np.ndarray] = field(default_factory=dict)

    @classmethod
    def rest(cls, scene: Scene) -> "NodePose":
        """The pose stored in the file: every node's TRS, and ``node.weights`` or ``mesh.weights`` per mesh node."""
        n = len(scene.nodes)
        translation = np.zeros((n, 3))
        rotation = np.zeros((n, 4))
        scale = np.zeros((n, 3))
        weights: dict[int, np.ndarray] = {}
        for i, node in enumerate(scene.nodes):
            translation[i] = node.translation
            rotation[i] = node.rotation
            scale[i] = node.scale
            if node.mesh is not None:
                w = node.weights if node.weights is not None else scene.meshes[node.mesh].weights
                if len(w):
                    weights[i] = np.array(w, dtype=np.float64)
        return cls(translation, rotation, scale, weights)

    def copy(self) -> "NodePose":
        """A deep copy (arrays and the weights dict)."""
        return NodePose(self.translation.copy(), self.rotation.copy(), self.scale.copy(),
                        {k: np.array(v, dtype=np.float64) for k, v in self.weights.items()})

    def __len__(self) -> int:
        return len(self.translation)


def _check_pose(scene: Scene, pose: NodePose) -> None:
    n = len(scene.nodes)
    for name, arr, c in (("translation", pose.translation, 3), ("rotation", pose.rotation, 4),
                         ("scale", pose.scale, 3)):
        if np.shape(arr) != (n, c):
            raise PsdError(f"pose {name} has shape {np.shape(arr)}, expected ({n}, {c}) for {n} nodes",
                           file=scene.source)


def local_matrices(scene: Scene, overrides: NodePose | None = None) -> np.ndarray:
    """Local matrix of every node.

    Parameters
    ----------
    scene : Scene
    overrides : NodePose, optional
        The pose; the rest pose (the file's TRS and matrices) when omitted.

    Returns
    -------
    (n_nodes, 4, 4) float64
    """
    n = len(scene.nodes)
    if n == 0:
        return np.zeros((0, 4, 4))
    pose = overrides if overrides is not None else NodePose.rest(scene)
    _check_pose(scene, pose)
    local = trs_matrix(pose.translation, pose.rotation, pose.scale)
    for i, node in enumerate(scene.nodes):
        if node.matrix is None:
            continue
        if (overrides is None or (np.array_equal(pose.translation[i], node.translation)
                                  and np.array_equal(pose.rotation[i], node.rotation)
                                  and np.array_equal(pose.scale[i], node.scale))):
            local[i] = node.matrix
    return local


def traversal_order(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Nodes in parent-before-child order, from ``scene.roots`` and then every other parentless node.

    Parameters
    ----------
    scene : Scene

    Returns
    -------
    order : (n_reached,) int64 node indices, each node once
    parent : (n_nodes,) int64, the parent each node was reached from (−1 for roots)

    Raises
    ------
    PsdError
        When some node cannot be reached from a parentless node (it lies on a parent cycle).
    """
    n = len(scene.nodes)
    starts = list(scene.roots) + [i for i, node in enumerate(scene.nodes) if node.parent < 0]
    visited = np.zeros(n, dtype=bool)
    parent = np.full(n, -1, dtype=np.int64)
    order: list[int] = []
    for root in starts:
        if not 0 <= root < n or visited[root]:
            continue
        visited[root] = True
        stack = [root]
        while stack:
            i = stack.pop()
            order.append(i)
            for c in reversed(scene.nodes[i].children):
                if 0 <= c < n and not visited[c]:
                    visited[c] = True
                    parent[c] = i
                    stack.append(c)
    if len(order) < n:
        missing = np.flatnonzero(~visited)
        raise PsdError(f"nodes {missing[:10].tolist()} are not reachable from any root: the node graph has a cycle,"
                       " expected a forest", file=scene.source, pointer=json_pointer("nodes", int(missing[0])))
    return np.asarray(order, dtype=np.int64), parent


def tree_rows(scene: Scene) -> list[tuple[int, int, int]]:
    """Every node as ``(index, depth, parent)`` in :func:`traversal_order` (each node right after its parent, its
    children in file order; parent −1 for roots): the rows of a tree view (``psd joints``, the viewer's Skeleton)."""
    order, parent = traversal_order(scene)
    depth = np.zeros(len(scene.nodes), np.int64)
    for i in order:
        if parent[i] >= 0:
            depth[i] = depth[parent[i]] + 1
    return [(int(i), int(depth[i]), int(parent[i])) for i in order]


def world_matrices(scene: Scene, local: np.ndarray, traversal: tuple[np.ndarray, np.ndarray] | None = None
                   ) -> np.ndarray:
    """World matrices ``World(n) = World(parent) @ Local(n)``, computed iteratively in traversal order.

    Parameters
    ----------
    scene : Scene
    local : (n_nodes, 4, 4) float, from :func:`local_matrices`
    traversal : (order, parent), optional
        :func:`traversal_order` of ``scene``, for callers that pose the same scene every frame; computed when
        omitted.

    Returns
    -------
    (n_nodes, 4, 4) float64
    """
    local = np.asarray(local, dtype=np.float64)
    order, parent = traversal if traversal is not None else traversal_order(scene)
    world = local.copy()
    for i in order:
        p = parent[i]
        if p >= 0:
            world[i] = world[p] @ local[i]
    return world


def skin_joint_matrices(scene: Scene, skin_index: int, world: np.ndarray) -> np.ndarray:
    """Bone matrices of one skin: ``S_j = World(joint_j) @ IBM_j``.

    Parameters
    ----------
    scene : Scene
    skin_index : int
    world : (n_nodes, 4, 4) float, from :func:`world_matrices`

    Returns
    -------
    (J, 4, 4) float64; feed :func:`viewer.core.skinning.bone_texture_data` for the GPU / CPU skinning.
    """
    if not 0 <= skin_index < len(scene.skins):
        raise PsdError(f"skin {skin_index} does not exist, expected 0..{len(scene.skins) - 1}",
                       file=scene.source, pointer=json_pointer("skins", skin_index))
    skin = scene.skins[skin_index]
    joints = np.asarray(skin.joints, dtype=np.int64)
    return skin_matrices(np.asarray(world, dtype=np.float64)[joints], skin.inverse_bind_matrices)
