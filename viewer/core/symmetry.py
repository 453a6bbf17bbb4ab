"""Mirror symmetry of a mesh and of its pose space: the vertex map through a plane, mirrored deltas, mirrored names
and rotation axes (``psd mirror``)."""

from __future__ import annotations

import re

import numpy as np

# scipy.sparse and scipy.spatial are imported where they are used: importing scipy.spatial costs 0.2 s, and psd's
# parser reads PLANES for every command.
PLANES = {"x": 0, "y": 1, "z": 2}
#: A vertex's mirror must lie within this fraction of the bounding-box diagonal of its reflected position.
MATCH_TOLERANCE = 1e-4
#: A vertex with no mirror vertex reads the deltas interpolated (barycentrically) at the closest point of the other
#: side's surface to its mirror position, where that lies within this fraction of the bounding-box diagonal: real
#: meshes are seldom vertex-exact mirror images.
SURFACE_TOLERANCE = 1e-2
#: The default side pairs of names, tried in order (each both ways).
DEFAULT_MAP = (("_L", "_R"), ("Left", "Right"), (".L", ".R"), ("_l", "_r"), ("left", "right"))


def reflect(points: np.ndarray, plane: str) -> np.ndarray:
    """Points (or displacement vectors) reflected through the coordinate plane ``plane`` (its normal negated)."""
    out = np.array(points, dtype=np.float64, copy=True)
    out[..., PLANES[plane]] *= -1
    return out


def reflect_axial(vectors: np.ndarray, plane: str) -> np.ndarray:
    """An axial vector (a rotation axis) reflected through the plane: ``−R v`` for the reflection ``R``, i.e. the
    components in the plane negated. A rotation by θ about ``a`` mirrors to a rotation by θ about this."""
    return -reflect(vectors, plane)


def symmetry_map(positions: np.ndarray, plane: str, tolerance: float = MATCH_TOLERANCE) -> tuple[np.ndarray, int]:
    """For each vertex, the vertex at its mirror position (``−1`` where none lies within ``tolerance`` × the bbox
    diagonal), and how many are unmatched. Vertices on the plane map to themselves."""
    p = np.asarray(positions, np.float64)
    out = mirror_partners(p, p, plane, tolerance * (bbox_diagonal(p) or 1.0))
    return out, int(np.count_nonzero(out < 0))


def bbox_diagonal(points: np.ndarray) -> float:
    """The length of the bounding-box diagonal of ``points`` (0 for none)."""
    p = np.asarray(points, np.float64)
    return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))) if len(p) else 0.0


def mirror_partners(source: np.ndarray, target: np.ndarray, plane: str, limit: float) -> np.ndarray:
    """For each ``source`` point, the index of the ``target`` point nearest its mirror position, or ``−1`` where
    none lies within ``limit`` (one mesh onto its mirror-named partner: a left sleeve onto the right one)."""
    from scipy.spatial import cKDTree

    s, t = np.asarray(source, np.float64), np.asarray(target, np.float64)
    if not len(s) or not len(t):
        return np.full(len(s), -1, np.int64)
    distance, index = cKDTree(t).query(reflect(s, plane), k=1)
    return np.where(distance <= limit, index, -1).astype(np.int64)


class MirrorWeights:
    """Where each source vertex's mirror lies on the target mesh: ``matrix`` ``(S, T)`` sparse, a row of one 1 for a
    vertex-exact mirror, the barycentric weights of the closest triangle point for one read off the surface, empty
    for none. ``exact``/``surface``/``unmatched`` count the rows of each kind; ``farthest`` is the largest distance
    of a surface match (the units of the points)."""

    def __init__(self, matrix, exact: int, surface: int, farthest: float):
        self.matrix, self.exact, self.surface, self.farthest = matrix, exact, surface, farthest
        self.unmatched = matrix.shape[0] - exact - surface


def mirror_weights(source: np.ndarray, target: np.ndarray, triangles: np.ndarray | None, plane: str, limit: float,
                   surface_limit: float, neighbours: int = 4) -> MirrorWeights:
    """The mirror of each ``source`` point on the ``target`` mesh: its nearest target vertex where that lies within
    ``limit`` of the reflected point, else the closest point of the triangles around its ``neighbours`` nearest
    target vertices (``triangles`` ``(F, 3)`` index ``target``) where that lies within ``surface_limit``."""
    import scipy.sparse
    from scipy.spatial import cKDTree

    s, t = np.asarray(source, np.float64), np.asarray(target, np.float64)
    n_s, n_t = len(s), len(t)
    exact = mirror_partners(s, t, plane, limit)
    rows, cols, vals = [np.flatnonzero(exact >= 0)], [exact[exact >= 0]], [np.ones(int(np.count_nonzero(exact >= 0)))]
    surface, farthest = 0, 0.0
    missing = np.flatnonzero(exact < 0)
    if len(missing) and n_t and triangles is not None and len(triangles):
        tri = np.asarray(triangles, np.int64).reshape(-1, 3)
        q = reflect(s[missing], plane)
        k = min(neighbours, n_t)
        _d, near = cKDTree(t).query(q, k=k)
        near = np.asarray(near).reshape(len(missing), k)
        # triangles of each target vertex (CSR by vertex)
        corner_vertex = tri.ravel()
        order = np.argsort(corner_vertex, kind="stable")
        start = np.searchsorted(corner_vertex[order], np.arange(n_t + 1))
        owner = order // 3  # the triangle of each sorted corner
        counts = (start[near + 1] - start[near]).ravel()
        query = np.repeat(np.repeat(np.arange(len(missing)), k), counts)
        firsts = np.repeat(start[near].ravel(), counts)
        offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        cand = owner[firsts + offsets]
        if len(cand):
            point, bary = closest_points_on_triangles(q[query], t[tri[cand, 0]], t[tri[cand, 1]], t[tri[cand, 2]])
            dist = np.linalg.norm(point - q[query], axis=1)
            best = np.lexsort((dist, query))  # by query, nearest first
            first = best[np.r_[True, query[best][1:] != query[best][:-1]]]
            ok = first[dist[first] <= surface_limit]
            surface = len(ok)
            if surface:
                farthest = float(dist[ok].max())
                rows.append(np.repeat(missing[query[ok]], 3))
                cols.append(tri[cand[ok]].ravel())
                vals.append(bary[ok].ravel())
    matrix = scipy.sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                     shape=(n_s, n_t))
    matrix.eliminate_zeros()
    return MirrorWeights(matrix, int(np.count_nonzero(exact >= 0)), surface, farthest)


def closest_points_on_triangles(q: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray]:
    """The closest point of triangle ``(a, b, c)`` to ``q``, row by row, and its barycentric weights ``(n, 3)``:
    the projection onto the plane where it falls inside, else the nearest of the three edges' closest points."""
    ab, ac, aq = b - a, c - a, q - a
    d00, d01, d11 = (ab * ab).sum(1), (ab * ac).sum(1), (ac * ac).sum(1)
    d20, d21 = (aq * ab).sum(1), (aq * ac).sum(1)
    denom = d00 * d11 - d01 * d01
    good = denom > 1e-30 * np.maximum(d00 * d11, 1e-300)
    safe = np.where(good, denom, 1.0)
    v = (d11 * d20 - d01 * d21) / safe
    w = (d00 * d21 - d01 * d20) / safe
    inside = good & (v >= 0) & (w >= 0) & (v + w <= 1)
    best_bary = np.stack([1 - v - w, v, w], axis=1)
    best_point = a + v[:, None] * ab + w[:, None] * ac
    best_dist = np.where(inside, np.linalg.norm(best_point - q, axis=1), np.inf)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        p0, p1 = (a, b, c)[i], (a, b, c)[j]
        e = p1 - p0
        length = (e * e).sum(1)
        tt = np.clip(((q - p0) * e).sum(1) / np.where(length > 0, length, 1.0), 0.0, 1.0)
        point = p0 + tt[:, None] * e
        dist = np.linalg.norm(point - q, axis=1)
        better = dist < best_dist
        bary = np.zeros_like(best_bary)
        bary[:, i], bary[:, j] = 1 - tt, tt
        best_point = np.where(better[:, None], point, best_point)
        best_bary = np.where(better[:, None], bary, best_bary)
        best_dist = np.where(better, dist, best_dist)
    return best_point, best_bary


def mirror_deltas(deltas: np.ndarray, mapping, plane: str, frames: np.ndarray | None = None) -> np.ndarray:
    """Deltas ``(V, 3)`` of one side moved to the mirror vertices, the plane's normal component negated; vertices
    without a mirror get zero. Each vertex reads its mirror's delta (a gather): where seams duplicate a vertex,
    the nearest-neighbour map sends every copy to one copy on the other side, so a scatter would leave the other
    copies there at zero.

    ``mapping``: each vertex's mirror vertex (``−1`` for none, :func:`symmetry_map`), or a sparse ``(V, V)`` matrix
    of interpolation weights (:class:`MirrorWeights`, a vertex read off the other side's surface).
    ``frames`` (``(V, 3, 3)``, optional): the linear part of each vertex's rest frame (its mesh's rest skinning), for
    meshes whose stored frames are not mirror images of each other: vertex ``i`` then reads
    ``F_i⁻¹ · reflect(Σ_m s_im F_m · d_m)``, the reflection taken in the space the frames map to.
    """
    import scipy.sparse

    d = np.asarray(deltas, np.float64)
    if frames is not None:
        f = np.asarray(frames, np.float64)
        d = np.einsum("vij,vj->vi", f, d)
    if scipy.sparse.issparse(mapping):
        out = reflect(np.asarray(mapping @ d), plane)
    else:
        out = np.zeros_like(d)
        ok = mapping >= 0
        out[ok] = reflect(d[mapping[ok]], plane)
    if frames is not None:
        scale = np.abs(f).max(axis=(1, 2))
        ok = np.abs(np.linalg.det(f)) > 1e-12 * np.maximum(scale, 1e-300) ** 3  # a vertex its bones collapse reads 0
        solved = np.zeros_like(out)
        solved[ok] = np.linalg.solve(f[ok], out[ok][..., None])[..., 0]
        out = solved
    return out


def mirror_name(name: str, pairs=DEFAULT_MAP) -> str:
    """``elbow_L`` → ``elbow_R`` (and back) by the first pair that occurs in the name; unchanged if none does."""
    for left, right in pairs:
        for a, b in ((left, right), (right, left)):
            # a one-letter side (_L, .R) must not be the start of a word (_Leg stays _Leg)
            pattern = re.escape(a) + (r"(?![a-z])" if len(a.strip("._")) == 1 else "")
            if re.search(pattern, name):
                return re.sub(pattern, b, name, count=1)
    return name
