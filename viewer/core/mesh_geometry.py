"""The deformed mesh as one vertex set: a mesh node's primitives concatenated in file order.

:func:`collect_geometry` gathers one mesh node (what ``psd pose`` deforms); ``viewer.core.scene_mesh`` merges every
mesh node of a scene into one :class:`MeshGeometry` driven by a :class:`BonePalette`. Both hand the rest of the
program the same arrays: rest positions and normals, triangles, skin influences, morph targets and their normal
deltas, per-vertex colour. The arrays are read-only once collected (a rig caches them and shares them between solver
settings).

Morph targets are ``(T, V, 3)`` float32, **target-major**: as the file stores them, and where the file stores them
(a single primitive's targets laid out one after another in the buffer are a zero-copy view of the file's bytes,
so a 1.5 GB rig is not copied to be posed). The CPU blend reads them in that layout (one GEMV); the GPU textures
want them vertex-major (all targets of a vertex together), made once when uploaded (:func:`vertex_major`, a fast
transpose). Normal deltas are the file's, or derived lazily (:meth:`MeshGeometry.normal_deltas`) only when
something renders: ``psd pose`` never needs them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import scipy.sparse

from viewer.core import geometry
from viewer.core.shading import linear_to_srgb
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
    targets: np.ndarray  # (n_targets, V, 3) float32 POSITION deltas, target-major (maybe a view of the file)
    target_normals: np.ndarray | None  # (n_targets, V, 3) float32 NORMAL deltas from the file; None: derive lazily
    target_names: list[str]
    base_color: np.ndarray  # (V, 4) float32
    primitive_offsets: list[int]  # first vertex of each primitive
    palette: BonePalette | None = None  # whole scenes: joints index this palette instead of one skin
    parts: SceneParts | None = None  # whole scenes: where each mesh node is
    uv: np.ndarray | None = None  # (V, 2) float32 base-colour texture coordinates; None when nothing is textured
    texture_ids: np.ndarray | None = None  # (V,) int16 index into ``textures`` (-1: untextured vertex)
    textures: list = dataclasses.field(default_factory=list)  # viewer.core.model.Texture of the scene
    largest_deltas: np.ndarray | None = None  # (n_targets,) float64, see largest_target_deltas; None: not known yet

    def __post_init__(self) -> None:
        self._derived_normals: np.ndarray | None = None
        self._derived_normals_rw: np.ndarray | None = None
        self._vertex_triangles: tuple[np.ndarray, np.ndarray] | None = None  # see triangles_of_vertices
        self._rest_diagonal: float | None = None  # see rest_diagonal
        for f in ("positions", "normals", "indices", "joints", "weights", "targets", "target_normals", "base_color",
                  "uv", "texture_ids"):
            a = getattr(self, f)
            if isinstance(a, np.ndarray):
                a.flags.writeable = False

    @property
    def vertex_count(self) -> int:
        return int(len(self.positions))

    @property
    def target_count(self) -> int:
        return int(len(self.targets))

    def rest_diagonal(self) -> float:
        """The bounding-box diagonal of the rest positions, found once (they are read-only): the scale of the
        storage threshold's, the result check's and the sculpt check's tolerances (8 ms a pass at 1M vertices)."""
        if self._rest_diagonal is None:
            self._rest_diagonal = geometry.bbox_diagonal(self.positions)
        return self._rest_diagonal

    def largest_target_deltas(self) -> np.ndarray:
        """``(n_targets,) float64``: the largest magnitude of a component of each target's position deltas, so that
        ``√3 · Σ_k |a_k| · largest_k`` bounds how far weights ``a`` move any vertex. The loader's (it checked every
        target in one pass), else found once here, a pass over each target."""
        if self.largest_deltas is None:
            self.largest_deltas = np.array([max(-lo, hi) for lo, hi in map(geometry.value_range, self.targets)],
                                           np.float64)
        return self.largest_deltas

    def vertex_major_targets(self) -> np.ndarray:
        """``(V, T, 3) float32``, all targets of a vertex together (a copy, made by a fast transpose)."""
        return vertex_major(self.targets)

    def normal_deltas(self, progress: Callable[[float], None] | None = None) -> np.ndarray:
        """``(T, V, 3) float32`` normal deltas: the file's, else derived once (and kept) from the position deltas.
        ``progress`` receives the fraction of targets done while deriving (and may raise to stop)."""
        if self.target_normals is not None:
            return self.target_normals
        if self._derived_normals is None:
            out = derived_normal_deltas(self.positions, self.indices, self.targets, progress=progress)
            self._derived_normals_rw = out[...]  # (a writable view kept for replace_target)
            out.flags.writeable = False
            self._derived_normals = out
        return self._derived_normals

    def replace_target(self, k: int, delta: np.ndarray) -> "TargetReplacement | None":
        """Target ``k``'s position deltas replaced by ``delta`` ``(V, 3)`` in place, and its normal deltas with them
        (the file's are not kept: derived again from ``delta``, :func:`derived_normal_deltas`, when the geometry
        derives them; a file's own normal deltas make the replacement impossible): the viewer's live link, which
        must not copy a 1.5 GB rig to change one sculpt. Everything that views the target (the scene, the
        corrective rows, the GPU's upload source) sees the new values.

        Returns what changed (:class:`TargetReplacement`: the vertices whose position deltas changed, and those
        whose normal deltas were derived again, which reach one ring further), or None when the target cannot be
        written in place: its memory is the file's, mapped read-only (load with ``editable``), or a copy shared
        read-only. Nothing is changed then."""
        target = _writable(self.targets[k])
        if target is None or self.target_normals is not None:
            return None
        new = np.asarray(delta, np.float32).reshape(target.shape)
        moved = (target != new).any(axis=1)
        changed = np.flatnonzero(moved)
        none = np.zeros(0, np.int64)
        if not len(changed):
            return TargetReplacement(k, none, none)
        a, b = int(changed[0]), int(changed[-1]) + 1
        target[a:b] = new[a:b]
        normals = none
        if self._derived_normals is not None:
            normals = refresh_normal_deltas(self.positions, self.indices, new, moved, self._derived_normals_rw[k],
                                            adjacency=self.triangles_of_vertices())
        if self.largest_deltas is not None:
            lo, hi = geometry.value_range(new)
            self.largest_deltas[k] = max(-lo, hi)
        return TargetReplacement(k, changed, normals)

    def triangles_of_vertices(self) -> tuple[np.ndarray, np.ndarray]:
        """Each vertex's triangles (:func:`vertex_triangles`), made once and kept: :meth:`replace_target` finds
        the ring of triangles around a stroke with them. The window makes them when it links a sculpt, so that
        the first save does not wait for them (0.09-0.44 s for 2M triangles)."""
        if self._vertex_triangles is None:
            self._vertex_triangles = vertex_triangles(self.indices, self.vertex_count)
        return self._vertex_triangles

    @property
    def normals_known(self) -> bool:
        """Whether :meth:`normal_deltas` returns at once (the file has them, or they were derived)."""
        return self.target_normals is not None or self._derived_normals is not None or not self.target_count


@dataclasses.dataclass(frozen=True)
class TargetReplacement:
    """What :meth:`MeshGeometry.replace_target` changed: the GPU writes these vertices' texels of the target again
    (``viewer.gpu.renderer.MeshRenderer.rewrite_target``), not the rows of every target."""

    target: int
    moved: np.ndarray  # (n,) sorted vertex indices whose position deltas changed
    normals: np.ndarray  # (m,) sorted vertex indices whose normal deltas were derived again (empty: none derived)

    @property
    def range(self) -> tuple[int, int]:
        """``(a, b)``: the vertex range holding every changed vertex, positions and normals (``(0, 0)``: none)."""
        ends = [(int(x[0]), int(x[-1]) + 1) for x in (self.moved, self.normals) if len(x)]
        return (min(e[0] for e in ends), max(e[1] for e in ends)) if ends else (0, 0)

    @property
    def vertex_count(self) -> int:
        """How many vertices' position deltas changed."""
        return len(self.moved)


def _writable(a: np.ndarray) -> np.ndarray | None:
    """A writable view of ``a``'s memory when that memory is a writable buffer (a copy-on-write map of the file:
    ``load_rig(editable=True)``), else None (a read-only map, bytes, an array made read-only). Only
    :meth:`MeshGeometry.replace_target` writes through it."""
    root = a
    while getattr(root, "base", None) is not None:  # arrays, and as_strided's interface holder
        root = root.base
    if isinstance(root, np.ndarray):
        return None
    try:
        view = memoryview(root)
    except TypeError:
        return None
    if view.readonly:
        return None
    memory = np.frombuffer(view, np.uint8)
    start = a.__array_interface__["data"][0] - memory.__array_interface__["data"][0]
    return np.ndarray(a.shape, a.dtype, buffer=memory, offset=start, strides=a.strides)


def vertex_major(per_shape: np.ndarray) -> np.ndarray:
    """``(K, V, 3)`` per-shape deltas as a C-contiguous ``(V, K, 3) float32``, vertex-major (CONVENTIONS.md).

    A transposed view of a vertex-major array comes back without a copy; otherwise the transpose moves 12-byte
    vertices as one item each (a 2-D transpose of a void dtype), about twice as fast as numpy's 3-D one.
    """
    a = np.asarray(per_shape, np.float32)
    if a.transpose(1, 0, 2).flags.c_contiguous:
        return a.transpose(1, 0, 2)
    k, v, _ = a.shape
    if a.flags.c_contiguous and k and v:
        items = a.view(np.dtype((np.void, 12))).reshape(k, v)
        return np.ascontiguousarray(items.T).view(np.float32).reshape(v, k, 3)
    return np.ascontiguousarray(a.transpose(1, 0, 2))


def stack_targets(per_target: list[np.ndarray], vertex_count: int) -> np.ndarray:
    """The targets of one primitive as one ``(T, V, 3) float32`` array: a zero-copy strided view when they lie one
    after another, equally spaced, in the same buffer (how exporters write them), else a copy."""
    if not per_target:
        return np.zeros((0, vertex_count, 3), np.float32)
    arrays = [np.asarray(t) for t in per_target]
    first = arrays[0]
    regular = all(a.dtype == np.float32 and a.shape == (vertex_count, 3) and a.flags.c_contiguous for a in arrays)
    if regular and len(arrays) > 1:
        pointers = np.array([a.__array_interface__["data"][0] for a in arrays], dtype=np.int64)
        step = int(pointers[1] - pointers[0])
        regular = (step >= vertex_count * 12 and step % 4 == 0 and bool(np.all(np.diff(pointers) == step))
                   and all(_same_buffer(a, first) for a in arrays))
    if regular:
        view = np.lib.stride_tricks.as_strided(first, shape=(len(arrays), vertex_count, 3),
                                               strides=(step if len(arrays) > 1 else vertex_count * 12, 12, 4),
                                               writeable=False)
        return view
    out = np.empty((len(arrays), vertex_count, 3), np.float32)
    for k, a in enumerate(arrays):
        out[k] = a
    return out


def _same_buffer(a: np.ndarray, b: np.ndarray) -> bool:
    """Both are views of one underlying buffer (the file's bytes)."""
    def root(x):
        while isinstance(x, np.ndarray) and x.base is not None:
            x = x.base
        return x
    return root(a) is root(b) and root(a) is not None


#: A shape moving at least this fraction of the vertices is derived over every triangle (vectorised over shapes);
#: below it, over the triangles it moves only.
DENSE_FRACTION = 0.5
#: Working memory for the dense path's face normals (shapes per sparse product).
DENSE_NORMALS_BUDGET = 512 * 2**20


def _face_normals(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Unnormalised face normals ``(b − a) × (c − a)`` (length twice the area), ``(T, 3) float32``."""
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    return np.cross(b - a, c - a)


def _accumulate(tri: np.ndarray, face: np.ndarray, v: int) -> np.ndarray:
    """Each triangle's face normal added to its three vertices, ``(V, 3) float64``."""
    corners = tri.ravel()
    out = np.empty((v, 3))
    for k in range(3):
        out[:, k] = np.bincount(corners, weights=np.repeat(face[:, k].astype(np.float64), 3), minlength=v)
    return out


def _unit(acc: np.ndarray) -> np.ndarray:
    """Unit rows (zero rows stay zero), in the dtype given."""
    length = np.sqrt(np.einsum("vc,vc->v", acc, acc))[:, None]
    return np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)


def vertex_triangles(indices, vertex_count: int) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex's triangles in ascending order, ``(offsets, triangles)``: vertex ``v``'s are
    ``triangles[offsets[v]:offsets[v + 1]]``. The triangle-vertex incidence matrix turned to compressed columns
    by scipy (0.06-0.14 s for 2M triangles here; a stable argsort of the corners took 0.8-1.1 s)."""
    tri = np.asarray(indices).reshape(-1, 3)
    t = len(tri)
    incidence = scipy.sparse.csr_matrix((np.ones(3 * t, np.int8), tri.ravel(), np.arange(0, 3 * t + 1, 3)),
                                        shape=(t, vertex_count))
    columns = incidence.tocsc()
    return columns.indptr, columns.indices


def _triangles_of(adjacency: tuple[np.ndarray, np.ndarray], vertices: np.ndarray) -> np.ndarray:
    """The triangles of any of ``vertices``, each once, ascending (``adjacency`` from :func:`vertex_triangles`)."""
    offsets, triangles = adjacency
    vertices = np.asarray(vertices)
    starts = offsets[vertices]
    lengths = offsets[vertices + 1] - starts
    # the ranges starts[i] .. starts[i] + lengths[i] - 1 one after another, without a loop over the vertices
    total = int(lengths.sum())
    placed = np.cumsum(lengths) - lengths
    picks = np.repeat(starts - placed, lengths) + np.arange(total)
    chosen = np.zeros(len(triangles) // 3, dtype=bool)  # (a mask, not a sort: 0.1 s less for a 170k-vertex stroke)
    chosen[triangles[picks]] = True
    return np.flatnonzero(chosen)


def refresh_normal_deltas(positions, indices, delta, moved, out, *, adjacency=None) -> np.ndarray:
    """One shape's normal deltas ``out`` ``(V, 3)`` brought up to date, in place, after its position deltas
    changed at the vertices ``moved`` ``(V,) bool`` to ``delta``: only the vertices of the triangles those touch
    can change, and each is summed again over all its triangles (the ring around them), as
    :func:`derived_normal_deltas` sums it. A brush stroke on a million-vertex mesh costs the stroke. With
    ``adjacency`` (:func:`vertex_triangles`, kept by the caller) the ring is found from the stroke's vertices
    instead of by a pass over every triangle; the same triangles in the same order, so the same bits.

    Returns the vertices whose normal deltas were written (sorted indices)."""
    p = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
    v = len(p)
    tri = np.asarray(indices).reshape(-1, 3)

    def triangles_of(mask: np.ndarray) -> np.ndarray:
        """The triangles with a vertex in ``mask``, ascending: through the adjacency, else a pass over all."""
        if adjacency is not None:
            return tri[_triangles_of(adjacency, np.flatnonzero(mask))]
        return tri[mask[tri].any(axis=1)]

    touched = np.zeros(v, dtype=bool)
    touched[triangles_of(moved).ravel()] = True  # vertices whose normal can change
    where = np.flatnonzero(touched)
    if not len(where):
        return where
    ring = triangles_of(touched).astype(np.int64)  # every triangle of those vertices
    d = np.asarray(delta, dtype=np.float32).reshape(-1, 3)
    rest = _unit(_accumulate(ring, _face_normals(p, ring), v)[where])
    shaped = _unit(_accumulate(ring, _face_normals(p + d, ring), v)[where])
    out[where] = (shaped - rest).astype(np.float32)
    return where


def derived_normal_deltas(positions, indices, deltas, *, progress: Callable[[float], None] | None = None
                          ) -> np.ndarray:
    """Normal deltas of each shape: normals of the displaced mesh minus the rest normals, as
    ``viewer.core.geometry.vertex_normals`` computes both (area-weighted face normals, summed per vertex).

    A shape that moves a band of the mesh recomputes only the triangles it moves and changes only the vertices they
    touch (a band costs a band); shapes that move most of the mesh are done several at a time through one sparse
    vertex-triangle incidence product. Exactly 0 where nothing moves.

    Parameters
    ----------
    positions : (V, 3) float
    indices : (T, 3) integer
    deltas : (K, V, 3) float, position deltas of K shapes
    progress : callable(fraction), optional: called after each shape or block of shapes (it may raise to stop)

    Returns
    -------
    (K, V, 3) float32, target-major
    """
    p = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
    tri = np.asarray(indices, dtype=np.int64).reshape(-1, 3)
    v = len(p)
    k_count = len(deltas)
    out = np.zeros((k_count, v, 3), dtype=np.float32)
    if not k_count or not len(tri):
        return out
    rest_face = _face_normals(p, tri)
    rest_acc = _accumulate(tri, rest_face, v)
    base = _unit(rest_acc)
    base32 = base.astype(np.float32)
    incidence = None

    def banded(k: int, d: np.ndarray, moving: np.ndarray) -> None:
        moved = np.flatnonzero(moving[tri].any(axis=1))
        sub = tri[moved]
        change = _face_normals(p + d, sub) - rest_face[moved]
        touched = np.zeros(v, dtype=bool)
        touched[sub.ravel()] = True
        where = np.flatnonzero(touched)
        acc = rest_acc[where] + _accumulate(sub, change, v)[where]
        out[k, where] = (_unit(acc) - base[where]).astype(np.float32)

    def dense(k0: int, d: np.ndarray) -> None:
        nonlocal incidence
        if incidence is None:
            incidence = scipy.sparse.csr_matrix((np.ones(3 * len(tri), np.float32),
                                                 (tri.ravel(), np.repeat(np.arange(len(tri)), 3))), shape=(v, len(tri)))
        q = np.ascontiguousarray((p[None] + d).transpose(0, 2, 1))  # (k, 3, V): one contiguous row per component
        corner = [[np.take(q[:, c], tri[:, i], axis=1) for c in range(3)] for i in range(3)]  # (k, T) each
        e1 = [corner[1][c] - corner[0][c] for c in range(3)]
        e2 = [corner[2][c] - corner[0][c] for c in range(3)]
        del corner
        face = np.stack([e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                         e1[0] * e2[1] - e1[1] * e2[0]])  # (3, k, T), the same cross product as _face_normals
        acc = np.asarray(incidence @ face.reshape(-1, len(tri)).T, np.float32).reshape(v, 3, len(d))
        for j in range(len(d)):
            np.subtract(_unit(np.ascontiguousarray(acc[:, :, j])), base32, out=out[k0 + j])

    chunk = max(1, DENSE_NORMALS_BUDGET // max(1, len(tri) * 4 * 20))
    k = 0
    while k < k_count:
        d = np.asarray(deltas[k], dtype=np.float32)
        moving = (d != 0).any(axis=1)
        if not moving.any():
            k += 1
        elif moving.mean() < DENSE_FRACTION:  # a band: only its triangles, only the vertices they touch
            banded(k, d, moving)
            k += 1
        else:  # most of the mesh moves: every triangle, several shapes per sparse product
            block = np.asarray(deltas[k:k + chunk], dtype=np.float32)
            dense(k, block)
            k += len(block)
        if progress is not None:
            progress(k / k_count)
    return out


def collect_geometry(scene: Scene, mesh_node: int) -> tuple[MeshGeometry, list[PsdWarning]]:
    """Concatenate the mesh node's primitives (file order) into one vertex set."""
    node = scene.nodes[mesh_node]
    mesh = scene.meshes[node.mesh]
    warnings: list[PsdWarning] = []
    skinned = node.skin is not None
    pos, nrm, idx, jnt, wgt, col, uv, tex = [], [], [], [], [], [], [], []
    n_targets = len(mesh.primitives[0].targets) if mesh.primitives else 0
    v_total = sum(len(p.positions) for p in mesh.primitives)
    tpos = [[] for _ in range(n_targets)]
    tnrm = [[] for _ in range(n_targets)]
    has_target_normals = all(t.normal is not None for p in mesh.primitives for t in p.targets)
    offsets, offset = [], 0
    for p in mesh.primitives:
        v = len(p.positions)
        offsets.append(offset)
        pos.append(p.positions)
        nrm.append(p.normals if p.normals is not None else geometry.vertex_normals(p.positions, p.indices))
        idx.append(p.indices + np.uint32(offset) if offset else p.indices)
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
        col.append(vertex_colors(p))
        uv.append(p.texcoords if p.texcoords is not None else np.zeros((v, 2), np.float32))
        tex.append(np.full(v, -1 if p.texture is None else p.texture, np.int16))
        for k, t in enumerate(p.targets):
            tpos[k].append(t.position)
            if has_target_normals:
                tnrm[k].append(t.normal)
        offset += v
    positions = _joined(pos, np.float32)
    normals = _joined(nrm, np.float32)
    indices = _joined(idx, np.uint32) if idx else np.zeros((0, 3), np.uint32)
    if skinned:
        k_max = max(a.shape[1] for a in jnt)
        jnt = [a if a.shape[1] == k_max else np.pad(a, ((0, 0), (0, k_max - a.shape[1]))) for a in jnt]
        wgt = [a if a.shape[1] == k_max else np.pad(a, ((0, 0), (0, k_max - a.shape[1]))) for a in wgt]
    if len(mesh.primitives) == 1:  # as the file lays them out: maybe a view of its bytes
        targets = stack_targets([t[0] for t in tpos], v_total)
    else:
        targets = np.empty((n_targets, v_total, 3), np.float32)
        for k, pieces in enumerate(tpos):
            np.concatenate(pieces, out=targets[k])
    known = [t.largest for p in mesh.primitives for t in p.targets]  # (every primitive has n_targets)
    largest = np.array(known, np.float64).reshape(-1, n_targets).max(axis=0) if n_targets and None not in known \
        else None
    target_normals = None  # derived lazily (MeshGeometry.normal_deltas)
    if n_targets and has_target_normals:
        target_normals = np.stack([np.concatenate(t) for t in tnrm]).astype(np.float32)
    geom = MeshGeometry(
        positions=positions, normals=normals, indices=indices,
        joints=_joined(jnt, np.uint16) if skinned else None,
        weights=_joined(wgt, np.float32) if skinned else None,
        targets=targets, target_normals=target_normals, target_names=list(mesh.target_names),
        base_color=_joined(col, np.float32), primitive_offsets=offsets, largest_deltas=largest,
        **texturing(uv, tex, scene))
    return geom, warnings


def _joined(pieces: list[np.ndarray], dtype) -> np.ndarray:
    """The primitives' arrays one after another in ``dtype``: a new view of a single piece already of that dtype
    (the geometry shares the scene's array, often a view of the file, instead of copying 12-48 MB of each kind
    for a 1M-vertex mesh; the geometry makes its own view read-only, not the scene's), else one copy."""
    if len(pieces) == 1 and pieces[0].dtype == dtype:
        return pieces[0].view()
    return np.concatenate(pieces).astype(dtype, copy=False)


def vertex_colors(p) -> np.ndarray:
    """A primitive's per-vertex base colour, ``(V, 4) float32``: the material's factor times COLOR_0 (glTF's
    linear vertex colours, brought to the sRGB encoding the shaders decode base colours from). Without COLOR_0
    it is the factor broadcast to every vertex, a read-only view (16 MB of fresh pages at 1M vertices saved for
    what never draws: ``psd pose``); an upload copies it."""
    factor = np.asarray(p.base_color, np.float32)
    if p.colors is None:
        return np.broadcast_to(factor, (len(p.positions), 4))
    c = np.asarray(p.colors, np.float32)
    out = np.empty((len(c), 4), np.float32)
    out[:, :3] = factor[:3] * linear_to_srgb(c[:, :3])
    out[:, 3] = factor[3] * c[:, 3]
    return out


def texturing(uv: list, tex: list, scene: Scene) -> dict:
    """The ``uv`` / ``texture_ids`` / ``textures`` fields of a geometry (all empty when nothing is textured)."""
    ids = np.concatenate(tex) if tex else np.zeros(0, np.int16)
    if not len(ids) or ids.max(initial=-1) < 0:
        return {}
    return {"uv": np.concatenate(uv).astype(np.float32), "texture_ids": ids, "textures": list(scene.textures)}
