"""The single-pass wireframe's geometry: the CPU twins of ``shaders/wireframe.geom``.

Each fragment of a triangle gets its window-space distance to the triangle's three edges (interpolated without
perspective); ``viewer.core.shading.wire_coverage`` turns the smallest into line coverage.
"""

from __future__ import annotations

import numpy as np


def to_window(clip, viewport_size) -> np.ndarray:
    """Window-space position in pixels of clip-space vertices.  GLSL twin: ``to_window`` in wireframe.geom.

    Parameters
    ----------
    clip : (..., 4) float, clip-space positions
    viewport_size : (2,) float, pixels (``u_viewport_size``)

    Returns
    -------
    (..., 2) float32
    """
    clip = np.asarray(clip, dtype=np.float32)
    return (0.5 * (clip[..., :2] / clip[..., 3:4] + 1.0) * np.asarray(viewport_size, np.float32)).astype(np.float32)


def edge_heights(clip, viewport_size) -> np.ndarray:
    """Height in pixels of each vertex of a triangle over its opposite edge: what the geometry stage gives vertex
    ``i`` as its distance to edge ``i`` (the other two distances are 0 there).  CPU twin of ``main`` of
    wireframe.geom.

    Parameters
    ----------
    clip : (..., 3, 4) float, the triangle's clip-space vertices

    Returns
    -------
    (..., 3) float32
    """
    p = to_window(clip, viewport_size)
    p0, p1, p2 = p[..., 0, :], p[..., 1, :], p[..., 2, :]
    area = np.abs((p1[..., 0] - p0[..., 0]) * (p2[..., 1] - p0[..., 1])
                  - (p2[..., 0] - p0[..., 0]) * (p1[..., 1] - p0[..., 1]))
    lengths = np.stack([np.linalg.norm(p2 - p1, axis=-1), np.linalg.norm(p2 - p0, axis=-1),
                        np.linalg.norm(p1 - p0, axis=-1)], axis=-1)
    return (area[..., None] / np.maximum(lengths, 1e-6)).astype(np.float32)
