"""Mesh geometry helpers: vertex normals and bounds."""

from __future__ import annotations

import numpy as np


def vertex_normals(positions: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals.

    Each triangle adds its unnormalised face normal ``(p1 − p0) × (p2 − p0)`` (length = twice its area, direction
    by counter-clockwise winding, as glTF front faces) to its three vertices; the sums are normalised.

    Parameters
    ----------
    positions : (V, 3) float
    indices : (T, 3) integer triangles into ``positions``

    Returns
    -------
    (V, 3) float32, unit; zero for vertices in no triangle (or only in degenerate ones)
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(indices, dtype=np.int64).reshape(-1, 3)
    v = len(p)
    if len(tri) == 0:
        return np.zeros((v, 3), dtype=np.float32)
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    face = np.cross(b - a, c - a)  # (T, 3)
    corners = tri.ravel()  # vertex of each (triangle, corner)
    acc = np.empty((v, 3))
    for k in range(3):
        acc[:, k] = np.bincount(corners, weights=np.repeat(face[:, k], 3), minlength=v)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    ok = length > 0
    return np.where(ok, acc / np.where(ok, length, 1.0), 0.0).astype(np.float32)


def bounding_box(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds.

    Parameters
    ----------
    positions : (V, 3) float

    Returns
    -------
    lo, hi : (3,) float64 each; both zero for an empty array
    """
    p = np.asarray(positions).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(3), np.zeros(3)
    # Per column: numpy's reduction along axis 0 of a (V, 3) array is ~20x slower than three strided 1-D ones, and
    # min/max of float32 are exact, so they need no float64 copy (NaN propagates as before).
    lo = np.array([p[:, k].min() for k in range(3)], dtype=np.float64)
    hi = np.array([p[:, k].max() for k in range(3)], dtype=np.float64)
    return lo, hi


def bbox_diagonal(positions: np.ndarray) -> float:
    """Length of the bounding box's diagonal (0 for an empty array or a single point)."""
    lo, hi = bounding_box(positions)
    return float(np.linalg.norm(hi - lo))
