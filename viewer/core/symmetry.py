"""Mirror symmetry of a mesh and of its pose space: the vertex map through a plane, mirrored deltas, mirrored names
and rotation axes (``psd mirror``)."""

from __future__ import annotations

import re

import numpy as np
from scipy.spatial import cKDTree

PLANES = {"x": 0, "y": 1, "z": 2}
#: A vertex's mirror must lie within this fraction of the bounding-box diagonal of its reflected position.
MATCH_TOLERANCE = 1e-4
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
    diagonal = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))) if len(p) else 0.0
    tree = cKDTree(p)
    distance, index = tree.query(reflect(p, plane), k=1)
    limit = tolerance * (diagonal or 1.0)
    out = np.where(distance <= limit, index, -1).astype(np.int64)
    return out, int(np.count_nonzero(out < 0))


def mirror_deltas(deltas: np.ndarray, mapping: np.ndarray, plane: str) -> np.ndarray:
    """Deltas ``(V, 3)`` of one side moved to the mirror vertices, the plane's normal component negated; vertices
    without a mirror get zero. Each vertex reads its mirror's delta (a gather): where seams duplicate a vertex,
    the nearest-neighbour map sends every copy to one copy on the other side, so a scatter would leave the other
    copies there at zero."""
    d = np.asarray(deltas, np.float64)
    out = np.zeros_like(d)
    ok = mapping >= 0
    out[ok] = reflect(d[mapping[ok]], plane)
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
