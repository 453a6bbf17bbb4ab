"""Mesh geometry helpers: vertex normals and bounds."""

from __future__ import annotations

import numpy as np

from viewer.core import parallel

#: Elements per step of :func:`value_range`: 256 KiB of float32, so that a step's max reads what its min brought
#: into the core's cache (one pass over memory for both).
RANGE_CHUNK = 65536
#: Arrays of at least this many elements are reduced on every core (:mod:`viewer.core.parallel`).
RANGE_PARALLEL_MIN = 1 << 21
#: Bytes per block of :func:`row_ranges` (all rows, a run of columns): both reductions of a block read it from the
#: core's cache.
ROW_RANGE_BLOCK_BYTES = 1 << 22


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


def column_extent(values: np.ndarray) -> np.ndarray:
    """``[min, max]`` of each column, ``(2, C)`` in the values' dtype (``(2, 1)`` for a 1-D array; zeros when empty):
    accessor bounds, bounding boxes. Column by column: numpy's axis-0 reduction of a narrow ``(V, C)`` array is ~20x
    slower than C strided 1-D ones, and it makes no temporary. NaN propagates."""
    v = np.asarray(values)
    v = v.reshape(len(v), -1) if v.ndim != 2 else v
    if not len(v):
        return np.zeros((2, v.shape[1]), v.dtype)
    return np.array([[v[:, k].min() for k in range(v.shape[1])], [v[:, k].max() for k in range(v.shape[1])]],
                    dtype=v.dtype)


def value_range(values: np.ndarray) -> tuple[float, float]:
    """The smallest and the largest element of an array of any shape and layout, ``(lo, hi)`` as floats
    (``(0.0, 0.0)`` when empty), in one pass over memory: chunks of :data:`RANGE_CHUNK` elements, each reduced
    twice while it is in cache, large arrays across the cores. No temporary the size of the array.

    A NaN anywhere makes both NaN, so ``lo`` and ``hi`` are both finite exactly when every element is: one pass
    answers "all finite?" and "largest magnitude?" (``max(-lo, hi)``) together, as a loader checking a 1.5 GB
    file's morph targets needs."""
    a = np.asarray(values)
    if a.size == 0:
        return 0.0, 0.0
    if a.ndim == 0:
        return float(a), float(a)
    if a.flags.c_contiguous:
        a = a.reshape(-1)  # a view
        step = RANGE_CHUNK
    else:  # chunks of rows: a strided row block reduces without a copy
        step = max(1, RANGE_CHUNK // max(1, a.size // len(a)))
    starts = range(0, len(a), step)
    lows = np.empty(len(starts), np.float64)
    highs = np.empty(len(starts), np.float64)

    def reduce(first: int, last: int) -> None:
        for c in range(first, last):
            block = a[starts[c]:starts[c] + step]
            lows[c] = np.minimum.reduce(block, axis=None)
            highs[c] = np.maximum.reduce(block, axis=None)

    if a.size >= RANGE_PARALLEL_MIN and parallel.workers() > 1:
        list(parallel.pool().map(lambda r: reduce(*r), parallel.split(len(starts), parallel.workers())))
    else:
        reduce(0, len(starts))
    return float(np.minimum.reduce(lows)), float(np.maximum.reduce(highs))


def row_ranges(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`value_range` of each row of a 2-D array whose rows are contiguous but may lie anywhere (a view over
    several arrays laid out at a regular step, such as a file's morph targets): ``(lo, hi)``, ``(R,)`` float64
    each, NaN where a row holds one. One pass over memory, a block of columns of every row at a time, large arrays
    across the cores: a few numpy calls per 4 MiB instead of two per 256 KiB of each row (for 128 rows of 3M
    elements, 0.12-0.14 s against 0.14-0.25 s row by row here)."""
    a = np.asarray(rows)
    r, n = a.shape
    if r == 0 or n == 0:
        return np.zeros(r), np.zeros(r)
    step = max(1024, ROW_RANGE_BLOCK_BYTES // (r * a.itemsize))
    starts = range(0, n, step)
    lows = np.empty((len(starts), r), a.dtype)
    highs = np.empty((len(starts), r), a.dtype)

    def reduce(first: int, last: int) -> None:
        for c in range(first, last):
            block = a[:, starts[c]:starts[c] + step]
            np.minimum.reduce(block, axis=1, out=lows[c])
            np.maximum.reduce(block, axis=1, out=highs[c])

    if a.size >= RANGE_PARALLEL_MIN and parallel.workers() > 1:
        list(parallel.pool().map(lambda b: reduce(*b), parallel.split(len(starts), parallel.workers())))
    else:
        reduce(0, len(starts))
    return np.minimum.reduce(lows, axis=0).astype(np.float64), np.maximum.reduce(highs, axis=0).astype(np.float64)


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
    lo, hi = column_extent(p).astype(np.float64)  # min/max of float32 are exact: no float64 copy of the array
    return lo, hi


def bbox_diagonal(positions: np.ndarray) -> float:
    """Length of the bounding box's diagonal (0 for an empty array or a single point)."""
    lo, hi = bounding_box(positions)
    return float(np.linalg.norm(hi - lo))
