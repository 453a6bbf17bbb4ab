"""A shape's normal deltas brought up to date after a stroke (``refresh_normal_deltas``, the live link) against a
whole derivation of the new shape (``derived_normal_deltas``) and the area-weighted vertex normals of
``viewer.core.geometry.vertex_normals`` computed from scratch."""

from __future__ import annotations

import numpy as np
import pytest

from viewer.core.geometry import vertex_normals
from viewer.core.mesh_geometry import derived_normal_deltas, refresh_normal_deltas, vertex_triangles

# float32 sums in another order than a whole derivation's (its dense path is a float32 sparse product)
TOLERANCE = 2e-6


def grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """An n x n vertex sheet, gently curved, two triangles per cell."""
    u, v = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n), indexing="ij")
    positions = np.stack([u, v, 0.2 * np.sin(2 * u) * np.cos(v)], axis=-1).reshape(-1, 3).astype(np.float32)
    i = np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]
    a, b, c, d = i.ravel(), i.ravel() + 1, i.ravel() + n, i.ravel() + n + 1
    return positions, np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)]).astype(np.uint32)


@pytest.mark.parametrize("before", ["nothing", "a band", "everything"])
def test_a_stroke_refreshes_the_normals_around_it_as_a_whole_derivation_would(before):
    rng = np.random.default_rng(5)
    positions, triangles = grid(60)
    old = np.zeros_like(positions)
    if before == "a band":
        old[:600] = rng.normal(scale=0.01, size=(600, 3))
    elif before == "everything":
        old = rng.normal(scale=0.01, size=positions.shape).astype(np.float32)
    normals = derived_normal_deltas(positions, triangles, old[None])[0]
    centre = positions[1830]
    stroke = np.exp(-np.sum((positions - centre) ** 2, axis=1) / 0.01)[:, None] * np.array([0, 0, 0.05])
    new = (old + np.where(stroke > 1e-9, stroke, 0)).astype(np.float32)
    moved = (new != old).any(axis=1)
    assert 0 < moved.sum() < len(positions) // 4
    untouched = normals.copy()
    written = refresh_normal_deltas(positions, triangles, new, moved, normals)
    whole = derived_normal_deltas(positions, triangles, new[None])[0]
    np.testing.assert_allclose(normals, whole, rtol=0, atol=TOLERANCE)
    scratch = vertex_normals(positions + new, triangles) - vertex_normals(positions, triangles)
    np.testing.assert_allclose(normals, scratch, rtol=0, atol=TOLERANCE)
    ring = np.zeros(len(positions), bool)
    ring[triangles[moved[triangles].any(axis=1)].ravel()] = True
    np.testing.assert_array_equal(normals[~ring], untouched[~ring])  # nothing outside the stroke's triangles
    np.testing.assert_array_equal(written, np.flatnonzero(ring))  # and it says which it wrote (the GPU's upload)
    assert written.min() < np.flatnonzero(moved).min()  # the ring reaches vertices before the stroke's first one


def test_a_stroke_on_vertices_in_no_triangle_changes_nothing():
    positions, triangles = grid(10)
    positions = np.vstack([positions, [[5.0, 5.0, 5.0]]]).astype(np.float32)  # a loose vertex
    normals = np.zeros_like(positions)
    new = np.zeros_like(positions)
    new[-1] = 1.0
    written = refresh_normal_deltas(positions, triangles, new, (new != 0).any(axis=1), normals)
    assert not normals.any() and not len(written)



def test_vertex_triangles_list_each_vertexs_triangles_in_order():
    _, triangles = grid(7)
    offsets, listed = vertex_triangles(triangles, 49 + 2)  # two vertices in no triangle
    assert len(offsets) == 52 and offsets[-1] == 3 * len(triangles)
    for v in range(51):
        expected = np.flatnonzero((triangles == v).any(axis=1))
        assert listed[offsets[v]:offsets[v + 1]].tolist() == expected.tolist()


@pytest.mark.parametrize("stroke", ["a blob", "scattered", "one vertex", "loose vertices only"])
def test_the_ring_found_from_the_adjacency_gives_the_same_bits(stroke):
    """``refresh_normal_deltas`` with ``adjacency`` (the live link's path) writes the same vertices with the same
    bits as the pass over every triangle."""
    rng = np.random.default_rng(9)
    positions, triangles = grid(40)
    positions = np.vstack([positions, [[3.0, 3.0, 3.0], [4.0, 4.0, 4.0]]]).astype(np.float32)
    v = len(positions)
    old = rng.normal(scale=0.01, size=(v, 3)).astype(np.float32)
    new = old.copy()
    if stroke == "a blob":
        chosen = np.flatnonzero(np.sum((positions - positions[820]) ** 2, axis=1) < 0.05)
    elif stroke == "scattered":
        chosen = rng.choice(v, 60, replace=False)
    elif stroke == "one vertex":
        chosen = np.array([0])
    else:
        chosen = np.array([v - 2, v - 1])
    new[chosen] += rng.normal(scale=0.02, size=(len(chosen), 3)).astype(np.float32)
    moved = (new != old).any(axis=1)
    start = derived_normal_deltas(positions, triangles, old[None])[0]
    plain, fast = start.copy(), start.copy()
    written_plain = refresh_normal_deltas(positions, triangles, new, moved, plain)
    written_fast = refresh_normal_deltas(positions, triangles, new, moved, fast,
                                         adjacency=vertex_triangles(triangles, v))
    np.testing.assert_array_equal(written_fast, written_plain)
    np.testing.assert_array_equal(fast.view(np.uint32), plain.view(np.uint32))
    assert (len(written_plain) == 0) == (stroke == "loose vertices only")
