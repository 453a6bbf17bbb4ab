"""The deformed mesh as one vertex set: a mesh node's primitives concatenated in file order.

:func:`collect_geometry` gathers one mesh node (what ``psd pose`` deforms); ``viewer.core.scene_mesh`` merges every
mesh node of a scene into one :class:`MeshGeometry` driven by a :class:`BonePalette`. Both hand the rest of the
program the same arrays: rest positions and normals, triangles, skin influences, morph targets and their normal
deltas, per-vertex colour. The arrays are read-only once collected (a rig caches them and shares them between solver
settings).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from viewer.core import geometry
from viewer.core.model import Scene
from viewer.errors import PsdWarning


@dataclasses.dataclass
class BonePalette:
    """Palette entry ``p`` is driven by ``World(nodes[p]) @ inverse_bind[p]`` (a whole-scene preview)."""

    nodes: np.ndarray  # (P,) int node indices
    inverse_bind: np.ndarray  # (P, 4, 4) float64

    def matrices(self, world: np.ndarray) -> np.ndarray:
        """Palette matrices for the scene's world matrices ``(n_nodes, 4, 4)``: ``(P, 4, 4) float64``."""
        return np.matmul(world[self.nodes], self.inverse_bind)


@dataclasses.dataclass
class SceneParts:
    """Where each mesh node landed in a merged whole-scene mesh."""

    nodes: list[int]  # mesh nodes, in file order
    vertex_slices: list[slice]  # their vertices in the merged mesh
    target_slices: list[slice]  # their morph targets in the merged target list


@dataclasses.dataclass
class MeshGeometry:
    """The deformed mesh node's primitives, concatenated in file order (or a whole scene, merged)."""

    positions: np.ndarray  # (V, 3) float32 rest
    normals: np.ndarray  # (V, 3) float32 rest (derived when the file has none)
    indices: np.ndarray  # (T, 3) uint32
    joints: np.ndarray | None  # (V, K) uint16
    weights: np.ndarray | None  # (V, K) float32
    targets: np.ndarray  # (n_targets, V, 3) float32 POSITION deltas
    target_normals: np.ndarray  # (n_targets, V, 3) float32 NORMAL deltas (derived when absent)
    target_names: list[str]
    base_color: np.ndarray  # (V, 4) float32
    primitive_offsets: list[int]  # first vertex of each primitive
    palette: BonePalette | None = None  # whole scenes: joints index this palette instead of one skin
    parts: SceneParts | None = None  # whole scenes: where each mesh node is

    def __post_init__(self) -> None:
        for f in ("positions", "normals", "indices", "joints", "weights", "targets", "target_normals", "base_color"):
            a = getattr(self, f)
            if isinstance(a, np.ndarray):
                a.flags.writeable = False

    @property
    def vertex_count(self) -> int:
        return int(len(self.positions))


def derived_normal_deltas(positions, indices, deltas) -> np.ndarray:
    """Normal deltas of each shape: normals of the displaced mesh minus the rest normals (same derivation both).

    Parameters
    ----------
    positions : (V, 3) float
    indices : (T, 3) integer
    deltas : (K, V, 3) float, position deltas of K shapes

    Returns
    -------
    (K, V, 3) float32
    """
    base = geometry.vertex_normals(positions, indices)
    out = np.empty(np.shape(deltas), dtype=np.float32)
    for k, d in enumerate(deltas):
        out[k] = geometry.vertex_normals(positions + d, indices) - base
    return out


def collect_geometry(scene: Scene, mesh_node: int) -> tuple[MeshGeometry, list[PsdWarning]]:
    """Concatenate the mesh node's primitives (file order) into one vertex set."""
    node = scene.nodes[mesh_node]
    mesh = scene.meshes[node.mesh]
    warnings: list[PsdWarning] = []
    skinned = node.skin is not None
    pos, nrm, idx, jnt, wgt, col = [], [], [], [], [], []
    n_targets = len(mesh.primitives[0].targets) if mesh.primitives else 0
    tpos = [[] for _ in range(n_targets)]
    tnrm = [[] for _ in range(n_targets)]
    has_target_normals = all(t.normal is not None for p in mesh.primitives for t in p.targets)
    offsets, offset = [], 0
    for p in mesh.primitives:
        v = len(p.positions)
        offsets.append(offset)
        pos.append(p.positions)
        nrm.append(p.normals if p.normals is not None else geometry.vertex_normals(p.positions, p.indices))
        idx.append(p.indices.astype(np.uint32) + np.uint32(offset))
        if skinned:
            if p.joints is None:
                warnings.append(PsdWarning("PRIMITIVE_NOT_SKINNED", f"a primitive of mesh {node.mesh} has no "
                                           f"JOINTS_0/WEIGHTS_0; its {v} vertices follow joint 0"))
                j = np.zeros((v, 4), np.uint16)
                w = np.zeros((v, 4), np.float32)
                w[:, 0] = 1
            else:
                j, w = p.joints, p.weights
            jnt.append(j)
            wgt.append(w)
        col.append(np.tile(np.asarray(p.base_color, np.float32), (v, 1)))
        for k, t in enumerate(p.targets):
            tpos[k].append(t.position)
            if has_target_normals:
                tnrm[k].append(t.normal)
        offset += v
    positions = np.concatenate(pos).astype(np.float32)
    normals = np.concatenate(nrm).astype(np.float32)
    indices = np.concatenate(idx) if idx else np.zeros((0, 3), np.uint32)
    if skinned:
        k_max = max(a.shape[1] for a in jnt)
        jnt = [np.pad(a, ((0, 0), (0, k_max - a.shape[1]))) for a in jnt]
        wgt = [np.pad(a, ((0, 0), (0, k_max - a.shape[1]))) for a in wgt]
    targets = (np.stack([np.concatenate(t) for t in tpos]).astype(np.float32) if n_targets
               else np.zeros((0, len(positions), 3), np.float32))
    if n_targets and has_target_normals:
        target_normals = np.stack([np.concatenate(t) for t in tnrm]).astype(np.float32)
    else:
        target_normals = derived_normal_deltas(positions, indices, targets)
    geom = MeshGeometry(
        positions=positions, normals=normals, indices=indices,
        joints=np.concatenate(jnt).astype(np.uint16) if skinned else None,
        weights=np.concatenate(wgt).astype(np.float32) if skinned else None,
        targets=targets, target_normals=target_normals, target_names=list(mesh.target_names),
        base_color=np.concatenate(col), primitive_offsets=offsets)
    return geom, warnings
