"""Sculpted shapes in and posed meshes out: OBJ, glTF/GLB and ``.npy`` readers, and the OBJ writer of
``psd pose --obj``.

Vertex order is the contract: the deformed mesh's primitives concatenated in file order, exactly what
``psd pose --vertices`` and ``--obj`` write. An OBJ is read by its ``v`` lines in order (faces optional, never
welded or reordered); a glTF sculpt by its first mesh node, or the node whose mesh has the expected vertex count,
in world space (its node transform applied, as a posed export is); a ``.npy`` as ``(V, 3)``. A count that differs
is refused with both counts: a DCC that welded or reordered vertices broke the correspondence.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from viewer.errors import PsdError
from viewer.io.atomic import write_bytes_atomic

SCULPT_FORMATS = (".obj", ".glb", ".gltf", ".npy")


def read_sculpt(path: str | os.PathLike, vertex_count: int) -> np.ndarray:
    """The sculpt's vertex positions ``(V, 3)`` float64; ``vertex_count`` is the rig mesh's."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in SCULPT_FORMATS:
        raise PsdError(f"a sculpt must be {', '.join(SCULPT_FORMATS)}, got {ext or 'no extension'!r}", file=str(path))
    if not path.is_file():
        raise PsdError("sculpt file not found", file=str(path))
    if ext == ".obj":
        points = _read_obj(path)
    elif ext == ".npy":
        try:
            points = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise PsdError(f"not a readable .npy array ({e})", file=str(path)) from None
        if points.ndim != 2 or points.shape[1] != 3 or points.dtype.kind not in "fiu":
            raise PsdError(f"the array has shape {points.shape} ({points.dtype}), expected (V, 3) numbers",
                           file=str(path))
    else:
        points = _read_gltf(path, vertex_count)
    points = np.asarray(points, np.float64)
    if len(points) != vertex_count:
        raise PsdError(f"the sculpt has {len(points)} vertices but the rig's mesh has {vertex_count}: export the "
                       "mesh without welding or reordering vertices (start from psd pose --obj)", file=str(path))
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if len(bad):
        raise PsdError(f"vertex {int(bad[0])} of the sculpt is not finite ({len(bad)} vertices are not)",
                       file=str(path))
    if vertex_count and float(np.ptp(points, axis=0).max()) == 0.0:
        raise PsdError("every vertex of the sculpt is at the same point: a degenerate file", file=str(path))
    return points


def _read_obj(path: Path) -> np.ndarray:
    points = []
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as fh:
            for number, line in enumerate(fh, start=1):
                if line.startswith("v ") or line.startswith("v\t"):
                    parts = line.split()
                    try:
                        points.append((float(parts[1]), float(parts[2]), float(parts[3])))
                    except (IndexError, ValueError):
                        raise PsdError(f"line {number} is not 'v X Y Z': {line.strip()[:60]!r}",
                                       file=str(path)) from None
    except OSError as e:
        raise PsdError(f"cannot read the sculpt: {e.strerror or e}", file=str(path)) from None
    if not points:
        raise PsdError("the OBJ has no 'v' lines (vertex positions)", file=str(path))
    return np.array(points)


def _read_gltf(path: Path, vertex_count: int) -> np.ndarray:
    from viewer.core import skeleton
    from viewer.core.mesh_geometry import collect_geometry
    from viewer.io.gltf import load_scene

    scene = load_scene(path)
    nodes = scene.mesh_nodes()
    if not nodes:
        raise PsdError("the sculpt file has no mesh node", file=str(path))
    counts = {i: sum(len(p.positions) for p in scene.meshes[scene.nodes[i].mesh].primitives) for i in nodes}
    node = next((i for i in nodes if counts[i] == vertex_count), nodes[0])
    geometry, _ = collect_geometry(scene, node)
    world = skeleton.world_matrices(scene, skeleton.local_matrices(scene))[node]
    p = geometry.positions.astype(np.float64)
    return p @ world[:3, :3].T + world[:3, 3]


def obj_text(positions: np.ndarray, triangles: np.ndarray, *, comment: str = "") -> bytes:
    """An OBJ of ``positions`` in order (one ``v`` line each, never welded) and ``triangles`` (1-based)."""
    out = io.StringIO()
    if comment:
        out.write("".join(f"# {line}\n" for line in comment.splitlines()))
    np.savetxt(out, np.asarray(positions, np.float64), fmt="v %.9g %.9g %.9g")
    if len(triangles):
        np.savetxt(out, np.asarray(triangles, np.int64).reshape(-1, 3) + 1, fmt="f %d %d %d")
    return out.getvalue().encode("utf-8")


def write_obj(path: str | os.PathLike, positions: np.ndarray, triangles: np.ndarray, *, comment: str = "") -> None:
    """Write :func:`obj_text` atomically."""
    write_bytes_atomic(path, obj_text(positions, triangles, comment=comment))
