"""Every mesh node of a scene as one deformable mesh, for previewing whole glTF files (the viewer, ``psd render``).

A character such as RobotExpressive is 14 mesh nodes on two skins, some of them unskinned and parented to bones.
They are merged into one vertex set driven by one **bone palette**: a skinned node's joints become palette entries
``World(joint) @ IBM``, an unskinned node becomes one entry ``World(node)`` with weight 1 on each of its vertices.
Morph targets are concatenated block-wise (targets of one node are zero on the others), so blend mode drives every
node's shapes with its own weights. The result goes through the same ``StaticInputs``/``FrameInputs`` path as a
single skinned mesh, on the CPU and the GPU alike.

``psd pose`` keeps its contract (the rig's mesh node only); this is for looking at the whole file.
"""

from __future__ import annotations

import numpy as np

from viewer.core import skeleton
from viewer.core.mesh_geometry import BonePalette, MeshGeometry, SceneParts, collect_geometry, texturing
from viewer.core.model import Scene
from viewer.errors import PsdWarning


def reachable_mesh_nodes(scene: Scene) -> list[int]:
    """Mesh nodes drawn by the default scene (file order)."""
    order, _parent = skeleton.traversal_order(scene)
    reachable = set(int(i) for i in order)
    return [i for i in scene.mesh_nodes() if i in reachable]


def collect_scene_geometry(scene: Scene, nodes=None) -> tuple[MeshGeometry, list[PsdWarning]]:
    """Merge every reachable mesh node (or the mesh nodes ``nodes``, in that order: a rig's deformed meshes) into one
    palette-skinned mesh.

    Returns
    -------
    geometry : MeshGeometry, joints index ``geometry.palette``; targets concatenated per node; ``geometry.parts``
        says where each node landed
    warnings : list of PsdWarning
    """
    nodes = reachable_mesh_nodes(scene) if nodes is None else [int(n) for n in nodes]
    pieces, warnings = [], []
    pal_nodes: list[int] = []
    pal_ibm: list[np.ndarray] = []
    for n in nodes:
        g, w = collect_geometry(scene, n)
        warnings += w
        base = len(pal_nodes)
        skin = scene.nodes[n].skin
        if skin is not None:
            pal_nodes += scene.skins[skin].joints
            pal_ibm += list(scene.skins[skin].inverse_bind_matrices)
            joints = g.joints.astype(np.int64) + base
            weights = g.weights
        else:
            pal_nodes.append(n)
            pal_ibm.append(np.eye(4))
            joints = np.full((len(g.positions), 4), base, np.int64)
            weights = np.zeros((len(g.positions), 4), np.float32)
            weights[:, 0] = 1.0
        pieces.append((n, g, joints, weights))
    if len(pal_nodes) > np.iinfo(np.uint16).max:
        warnings.append(PsdWarning("PALETTE_TOO_LARGE", f"{len(pal_nodes)} bones; only the first mesh is shown"))
        pieces = pieces[:1]
    k = max((j.shape[1] for _, _, j, _ in pieces), default=4)
    v_total = sum(len(g.positions) for _, g, _, _ in pieces)
    t_total = sum(len(g.targets) for _, g, _, _ in pieces)
    targets = np.zeros((t_total, v_total, 3), np.float32)
    # The file's normal deltas when every node has them; else all are derived lazily on the merged mesh (nodes
    # share no triangles, so that equals deriving them per node).
    file_normals = all(g.target_normals is not None for _, g, _, _ in pieces)
    target_normals = np.zeros((t_total, v_total, 3), np.float32) if file_normals else None
    v0 = t0 = 0
    parts = SceneParts([], [], [])
    pos, nrm, idx, jnt, wgt, col, names, offsets, uv, tex = [], [], [], [], [], [], [], [], [], []
    for n, g, joints, weights in pieces:
        v, t = len(g.positions), len(g.targets)
        pos.append(g.positions)
        nrm.append(g.normals)
        idx.append(g.indices + np.uint32(v0))
        jnt.append(np.pad(joints, ((0, 0), (0, k - joints.shape[1]))))
        wgt.append(np.pad(weights, ((0, 0), (0, k - weights.shape[1]))))
        col.append(g.base_color)
        uv.append(g.uv if g.uv is not None else np.zeros((v, 2), np.float32))
        tex.append(g.texture_ids if g.texture_ids is not None else np.full(v, -1, np.int16))
        targets[t0:t0 + t, v0:v0 + v] = g.targets
        if target_normals is not None:
            target_normals[t0:t0 + t, v0:v0 + v] = g.target_normals
        names += [f"{scene.nodes[n].name or f'node {n}'}/{name}" for name in g.target_names]
        offsets += [v0 + o for o in g.primitive_offsets]
        parts.nodes.append(n)
        parts.vertex_slices.append(slice(v0, v0 + v))
        parts.target_slices.append(slice(t0, t0 + t))
        v0, t0 = v0 + v, t0 + t
    palette = BonePalette(np.asarray(pal_nodes, dtype=np.int64), np.asarray(pal_ibm, dtype=np.float64))
    geometry = MeshGeometry(
        positions=np.concatenate(pos), normals=np.concatenate(nrm), indices=np.concatenate(idx),
        joints=np.concatenate(jnt).astype(np.uint16), weights=np.concatenate(wgt).astype(np.float32),
        targets=targets, target_normals=target_normals, target_names=names, base_color=np.concatenate(col),
        primitive_offsets=offsets, palette=palette, parts=parts, **texturing(uv, tex, scene))
    return geometry, warnings
