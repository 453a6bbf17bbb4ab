"""The deformed mesh as one vertex set: a mesh node's primitives concatenated in file order.

:func:`collect_geometry` gathers one mesh node (what ``psd pose`` deforms); ``viewer.core.scene_mesh`` merges every
mesh node of a scene into one :class:`MeshGeometry` driven by a :class:`BonePalette`. Both hand the rest of the
program the same arrays: rest positions and normals, triangles, skin influences, morph targets and their normal
deltas, per-vertex colour. The arrays are read-only once collected (a rig caches them and shares them between solver
settings).

Morph targets are stored **vertex-major** (all targets of a vertex together, ``(V, T, 3)`` in memory), the layout
the corrective blend and the GPU textures read; :attr:`MeshGeometry.targets` is the ``(T, V, 3)`` view of it.
Normal deltas are the file's, or derived lazily (:meth:`MeshGeometry.normal_deltas`) only when something renders:
``psd pose`` never needs them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse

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
    targets: np.ndarray  # (n_targets, V, 3) float32 POSITION deltas (a view of a vertex-major array, ideally)
    target_normals: np.ndarray | None  # (n_targets, V, 3) float32 NORMAL deltas from the file; None: derive lazily
    target_names: list[str]
    base_color: np.ndarray  # (V, 4) float32
    primitive_offsets: list[int]  # first vertex of each primitive
    palette: BonePalette | None = None  # whole scenes: joints index this palette instead of one skin
    parts: SceneParts | None = None  # whole scenes: where each mesh node is

    def __post_init__(self) -> None:
        self._derived_normals: np.ndarray | None = None
        for f in ("positions", "normals", "indices", "joints", "weights", "targets", "target_normals", "base_color"):
            a = getattr(self, f)
            if isinstance(a, np.ndarray):
                a.flags.writeable = False

    @property
    def vertex_count(self) -> int:
        return int(len(self.positions))

    @property
    def target_count(self) -> int:
        return int(len(self.targets))

    def vertex_major_targets(self) -> np.ndarray:
        """``(V, T, 3) float32``, all targets of a vertex together: no copy when collected here."""
        return vertex_major(self.targets)

    def normal_deltas(self) -> np.ndarray:
        """``(T, V, 3) float32`` normal deltas: the file's, else derived once (and kept) from the position deltas."""
        if self.target_normals is not None:
            return self.target_normals
        if self._derived_normals is None:
            out = derived_normal_deltas(self.positions, self.indices, self.targets)
            out.flags.writeable = False
            self._derived_normals = out
        return self._derived_normals


#: Shapes whose normals are derived together (memory ~ NORMAL_CHUNK x triangles x 3 x 8 bytes, a few times).
NORMAL_CHUNK = 16


def vertex_major(per_shape: np.ndarray) -> np.ndarray:
    """``(K, V, 3)`` per-shape deltas as ``(V, K, 3) float32``, vertex-major (CONVENTIONS.md); a transposed view of a
    vertex-major array comes back without a copy."""
    return np.ascontiguousarray(np.asarray(per_shape, np.float32).transpose(1, 0, 2))


def derived_normal_deltas(positions, indices, deltas) -> np.ndarray:
    """Normal deltas of each shape: normals of the displaced mesh minus the rest normals, as
    ``viewer.core.geometry.vertex_normals`` computes both (area-weighted face normals, summed per vertex).

    Vectorised over the shapes: one sparse vertex-triangle incidence product for :data:`NORMAL_CHUNK` shapes at a
    time, so memory stays bounded for many shapes on a large mesh.

    Parameters
    ----------
    positions : (V, 3) float
    indices : (T, 3) integer
    deltas : (K, V, 3) float, position deltas of K shapes

    Returns
    -------
    (K, V, 3) float32, written vertex-major (``out.transpose(1, 0, 2)`` is contiguous)
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(indices, dtype=np.int64).reshape(-1, 3)
    v = len(p)
    k_count = len(deltas)
    out = np.zeros((v, k_count, 3), dtype=np.float32).transpose(1, 0, 2)
    if not k_count or not len(tri):
        return out
    base = geometry.vertex_normals(p, tri).astype(np.float64)
    incidence = scipy.sparse.csr_matrix((np.ones(3 * len(tri)), (tri.ravel(), np.repeat(np.arange(len(tri)), 3))),
                                        shape=(v, len(tri)))
    for k0 in range(0, k_count, NORMAL_CHUNK):
        d = np.asarray(deltas[k0:k0 + NORMAL_CHUNK], dtype=np.float64)  # (k, V, 3)
        q = p[None] + d
        a, b, c = q[:, tri[:, 0]], q[:, tri[:, 1]], q[:, tri[:, 2]]
        face = np.cross(b - a, c - a)  # (k, T, 3)
        acc = (incidence @ face.transpose(1, 0, 2).reshape(len(tri), -1)).reshape(v, len(d), 3)
        length = np.linalg.norm(acc, axis=2, keepdims=True)
        ok = length > 0
        normals = np.where(ok, acc / np.where(ok, length, 1.0), 0.0)
        out[k0:k0 + len(d)] = (normals - base[:, None, :]).astype(np.float32).transpose(1, 0, 2)
    return out


def collect_geometry(scene: Scene, mesh_node: int) -> tuple[MeshGeometry, list[PsdWarning]]:
    """Concatenate the mesh node's primitives (file order) into one vertex set."""
    node = scene.nodes[mesh_node]
    mesh = scene.meshes[node.mesh]
    warnings: list[PsdWarning] = []
    skinned = node.skin is not None
    pos, nrm, idx, jnt, wgt, col = [], [], [], [], [], []
    n_targets = len(mesh.primitives[0].targets) if mesh.primitives else 0
    v_total = sum(len(p.positions) for p in mesh.primitives)
    # Filled in place, vertex-major: one copy of the deltas, in the layout the blend reads.
    targets = np.empty((v_total, n_targets, 3), np.float32)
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
            targets[offset:offset + v, k] = t.position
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
    target_normals = None  # derived lazily (MeshGeometry.normal_deltas)
    if n_targets and has_target_normals:
        target_normals = vertex_major(np.stack([np.concatenate(t) for t in tnrm])).transpose(1, 0, 2)
    geom = MeshGeometry(
        positions=positions, normals=normals, indices=indices,
        joints=np.concatenate(jnt).astype(np.uint16) if skinned else None,
        weights=np.concatenate(wgt).astype(np.float32) if skinned else None,
        targets=targets.transpose(1, 0, 2), target_normals=target_normals, target_names=list(mesh.target_names),
        base_color=np.concatenate(col), primitive_offsets=offsets)
    return geom, warnings
