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
import stat
from pathlib import Path

import numpy as np

from viewer.errors import PsdError
from viewer.io.atomic import write_bytes_atomic
from viewer.io.gltf import MAGNITUDE_LIMIT

SCULPT_FORMATS = (".obj", ".glb", ".gltf", ".npy")
#: The largest ``.npy`` header read (numpy's own default): a header is a few dozen bytes.
NPY_MAX_HEADER = 10_000


def read_sculpt(path: str | os.PathLike, vertex_count: int, *, option: str | None = "--sculpt") -> np.ndarray:
    """The sculpt's vertex positions ``(V, 3)`` float64; ``vertex_count`` is the rig mesh's.

    Sizes are checked against ``vertex_count`` before anything is read into memory: a ``.npy`` by its header (a
    header claiming 10^12 rows is refused, not allocated), an OBJ line by line (refused at the first ``v`` line
    beyond the count). Errors name the file and ``option`` (the flag that gave it; None in the viewer)."""
    path = Path(path)
    where = f"option {option}" if option else None
    ext = path.suffix.lower()
    if ext not in SCULPT_FORMATS:
        raise PsdError(f"a sculpt must be {', '.join(SCULPT_FORMATS)}, got {ext or 'no extension'!r}", file=str(path),
                       pointer=where)
    _check_readable(path, where)
    if ext == ".obj":
        points = _read_obj(path, vertex_count, where)
    elif ext == ".npy":
        points = _read_npy(path, vertex_count, where)
    else:
        points = _read_gltf(path, vertex_count)
    points = np.asarray(points, np.float64)
    if len(points) != vertex_count:
        raise PsdError(f"the sculpt has {len(points)} vertices but the rig's mesh has {vertex_count}: export the "
                       "mesh without welding or reordering vertices (start from psd pose --obj)", file=str(path),
                       pointer=where)
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if len(bad):
        raise PsdError(f"vertex {int(bad[0])} of the sculpt is not finite ({len(bad)} vertices are not)",
                       file=str(path), pointer=where)
    far = np.flatnonzero(np.abs(points).max(axis=1, initial=0.0) > MAGNITUDE_LIMIT) if len(points) else []
    if len(far):
        k = int(far[0])
        raise PsdError(f"vertex {k} of the sculpt is at {[float(x) for x in points[k]]}, beyond {MAGNITUDE_LIMIT:.3g} "
                       f"scene units ({len(far)} vertices are): expected a model's size", file=str(path),
                       pointer=where)
    if vertex_count and float(np.ptp(points, axis=0).max()) == 0.0:
        raise PsdError("every vertex of the sculpt is at the same point: a degenerate file", file=str(path),
                       pointer=where)
    return points


def _check_readable(path: Path, where: str | None) -> None:
    """A regular file: a folder, a FIFO (reading one waits for a writer), a device or a socket is refused by name."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise PsdError("sculpt file not found", file=str(path), pointer=where) from None
    except NotADirectoryError:
        raise PsdError("sculpt file not found (a parent of it is a file, not a folder)", file=str(path),
                       pointer=where) from None
    except OSError as e:
        raise PsdError(f"cannot read the sculpt: {e.strerror or e}", file=str(path), pointer=where) from None
    kinds = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (a named pipe)"), (stat.S_ISSOCK, "a socket"),
             (stat.S_ISCHR, "a device"), (stat.S_ISBLK, "a device"))
    for test, kind in kinds:
        if test(mode):
            raise PsdError(f"the sculpt path is {kind}, not a file: expected a {', '.join(SCULPT_FORMATS)} file "
                           "(export the sculpt to a file and give its name)", file=str(path), pointer=where)
    if not os.access(path, os.R_OK):
        raise PsdError("cannot read the sculpt: permission denied", file=str(path), pointer=where)


def _read_npy(path: Path, vertex_count: int, where: str | None) -> np.ndarray:
    """A ``(V, 3)`` array of numbers, its header checked against ``vertex_count`` and the file's size first."""
    fmt = np.lib.format
    try:
        with open(path, "rb") as fh:
            version = fmt.read_magic(fh)
            read_header = {(1, 0): fmt.read_array_header_1_0, (2, 0): fmt.read_array_header_2_0}.get(version)
            if read_header is None:
                raise ValueError(f"version {version[0]}.{version[1]} of the format, expected 1.0 or 2.0")
            shape, fortran, dtype = read_header(fh, max_header_size=NPY_MAX_HEADER)
            offset = fh.tell()
            if len(shape) != 2 or shape[1] != 3 or dtype.kind not in "fiu" or dtype.hasobject:
                raise PsdError(f"the array has shape {shape} ({dtype}), expected (V, 3) numbers with V = "
                               f"{vertex_count}, the rig mesh's vertex count", file=str(path), pointer=where)
            if shape[0] != vertex_count:
                raise PsdError(f"the sculpt has {shape[0]} vertices (the rows its .npy header declares; nothing was "
                               f"read) but the rig's mesh has {vertex_count}: export the mesh without welding or "
                               "reordering vertices (start from psd pose --obj)", file=str(path), pointer=where)
            size = os.fstat(fh.fileno()).st_size
            need = offset + shape[0] * 3 * dtype.itemsize
            if size < need:
                raise PsdError(f"the file is {size} bytes, but its header's {shape} {dtype} array needs {need}: the "
                               "file is truncated", file=str(path), pointer=where)
            fh.seek(0)
            points = fmt.read_array(fh, allow_pickle=False, max_header_size=NPY_MAX_HEADER)
    except (OSError, ValueError, EOFError) as e:
        raise PsdError(f"not a readable .npy array ({e})", file=str(path), pointer=where) from None
    return points


def read_sculpt_objects(path: str | os.PathLike, meshes: list[tuple[str, int]], *,
                        option: str | None = "--sculpt") -> dict[str, np.ndarray] | np.ndarray:
    """A sculpt of a rig with several meshes: an OBJ of ``o NAME`` objects is matched to the meshes by name
    (``meshes``: each mesh's node name and vertex count) and returned as ``{name: (n, 3) float64}`` for the objects
    it has (a mesh it has no object for is unchanged); any other sculpt (one object, ``.npy``, glTF) is read as the
    meshes' vertices concatenated (:func:`read_sculpt`), an array. A mismatch names the object and both counts."""
    path = Path(path)
    where = f"option {option}" if option else None
    total = sum(n for _, n in meshes)
    if path.suffix.lower() != ".obj":
        return read_sculpt(path, total, option=option)
    _check_readable(path, where)
    objects = _obj_objects(path, where)
    if len(objects) <= 1:
        return read_sculpt(path, total, option=option)
    counts = dict(meshes)
    out: dict[str, np.ndarray] = {}
    for name, points in objects:
        if name not in counts:
            raise PsdError(f"the OBJ's object {name!r} is none of the rig's meshes ({', '.join(counts)}): export "
                           "the objects psd pose --obj wrote, with their names", file=str(path), pointer=where)
        if name in out:
            raise PsdError(f"the OBJ has two objects named {name!r}; expected each mesh once", file=str(path),
                           pointer=where)
        if len(points) != counts[name]:
            raise PsdError(f"object {name!r} has {len(points)} vertices but the rig's mesh {name!r} has "
                           f"{counts[name]}: export it without welding or reordering vertices (start from psd pose "
                           "--obj)", file=str(path), pointer=where)
        points = np.asarray(points, np.float64)
        bad = np.flatnonzero(~np.isfinite(points).all(axis=1) | (np.abs(points).max(axis=1) > MAGNITUDE_LIMIT))
        if len(bad):
            raise PsdError(f"vertex {int(bad[0])} of object {name!r} is not a finite position within "
                           f"{MAGNITUDE_LIMIT:.3g} scene units", file=str(path), pointer=where)
        out[name] = points
    return out


def _obj_objects(path: Path, where: str | None) -> list[tuple[str | None, list]]:
    """The OBJ's ``v`` lines by ``o`` object, in order: ``[(name or None, [(x, y, z), ...])]``."""
    objects: list[tuple[str | None, list]] = [(None, [])]
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as fh:
            for number, line in enumerate(fh, start=1):
                if line.startswith("o ") or line.startswith("o\t"):
                    objects.append((line[2:].strip(), []))
                elif line.startswith("v ") or line.startswith("v\t"):
                    parts = line.split()
                    try:
                        objects[-1][1].append((float(parts[1]), float(parts[2]), float(parts[3])))
                    except (IndexError, ValueError):
                        raise PsdError(f"line {number} is not 'v X Y Z': {line.strip()[:60]!r}",
                                       file=str(path), pointer=where) from None
    except OSError as e:
        raise PsdError(f"cannot read the sculpt: {e.strerror or e}", file=str(path), pointer=where) from None
    return [o for o in objects if o[1]]


def _read_obj(path: Path, vertex_count: int, where: str | None) -> np.ndarray:
    points = []
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as fh:
            for number, line in enumerate(fh, start=1):
                if line.startswith("v ") or line.startswith("v\t"):
                    if len(points) == vertex_count:
                        raise PsdError(f"the OBJ has more 'v' lines than the {vertex_count} vertices of the rig's mesh "
                                       f"(line {number} is one more): export the mesh without adding vertices "
                                       "(start from psd pose --obj)", file=str(path), pointer=where)
                    parts = line.split()
                    try:
                        points.append((float(parts[1]), float(parts[2]), float(parts[3])))
                    except (IndexError, ValueError):
                        raise PsdError(f"line {number} is not 'v X Y Z': {line.strip()[:60]!r}",
                                       file=str(path), pointer=where) from None
    except OSError as e:
        raise PsdError(f"cannot read the sculpt: {e.strerror or e}", file=str(path), pointer=where) from None
    if not points:
        raise PsdError("the OBJ has no 'v' lines (vertex positions)", file=str(path), pointer=where)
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


def obj_text(positions: np.ndarray, triangles: np.ndarray, *, comment: str = "",
             objects: list[tuple[str, slice]] | None = None) -> bytes:
    """An OBJ of ``positions`` in order (one ``v`` line each, never welded) and ``triangles`` (1-based); with
    ``objects`` (each a name and its vertex range, in order) one ``o NAME`` object per range, each with the
    triangles of its vertices."""
    positions = np.asarray(positions, np.float64)
    triangles = np.asarray(triangles, np.int64).reshape(-1, 3)
    out = io.StringIO()
    if comment:
        out.write("".join(f"# {line}\n" for line in comment.splitlines()))
    for name, span in objects or [(None, slice(0, len(positions)))]:
        if name is not None:
            out.write(f"o {name}\n")
        np.savetxt(out, positions[span], fmt="v %.9g %.9g %.9g")
        mine = triangles[(triangles[:, 0] >= span.start) & (triangles[:, 0] < span.stop)] if objects else triangles
        if len(mine):
            np.savetxt(out, mine + 1, fmt="f %d %d %d")
    return out.getvalue().encode("utf-8")


def write_obj(path: str | os.PathLike, positions: np.ndarray, triangles: np.ndarray, *, comment: str = "",
              objects: list[tuple[str, slice]] | None = None) -> None:
    """Write :func:`obj_text` atomically."""
    write_bytes_atomic(path, obj_text(positions, triangles, comment=comment, objects=objects))
