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
import re
import stat
import warnings
from pathlib import Path

import numpy as np

from viewer.core.geometry import value_range
from viewer.errors import PsdError
from viewer.io.atomic import StagedOutputs
from viewer.io.gltf import MAGNITUDE_LIMIT

SCULPT_FORMATS = (".obj", ".glb", ".gltf", ".npy")
#: The largest ``.npy`` header read (numpy's own default): a header is a few dozen bytes.
NPY_MAX_HEADER = 10_000


def count_advice(found: int, expected: int, others=()) -> str:
    """What a vertex count that differs from the rig's most likely means, from the numbers (``others``: the vertex
    counts of the file's other mesh nodes), for the refusal's message."""
    if found > expected:
        extra = found - expected
        if extra in set(others) or extra in {sum(others)} and others:
            return (f"{extra} more, another object's worth: the export took more than the mesh (export the selection "
                    "only, or one object per mesh as psd pose --obj writes them)")
        if found > 1.3 * expected:
            return ("many more: the export split vertices, as a glTF export does at flat-shaded faces and UV seams "
                    "(use Shade Smooth, or export OBJ without splitting)")
        return "more: the export added vertices (export without triangulating or splitting)"
    return ("fewer: the export welded vertices (Merge by Distance, or the exporter's weld option): start from psd pose "
            "--obj and export without merging")


def read_sculpt(path: str | os.PathLike, vertex_count: int, *, option: str | None = "--sculpt",
                others=()) -> np.ndarray:
    """The sculpt's vertex positions ``(V, 3)`` float64; ``vertex_count`` is the rig mesh's (``others``: the vertex
    counts of the file's other meshes, for the advice of a mismatch, :func:`count_advice`).

    Sizes are checked against ``vertex_count`` before anything is read into memory: a ``.npy`` by its header (a
    header claiming 10^12 rows is refused, not allocated), an OBJ line by line (its positions kept up to the count,
    the rest only counted). Errors name the file and ``option`` (the flag that gave it; None in the viewer)."""
    path = Path(path)
    where = f"option {option}" if option else None
    ext = path.suffix.lower()
    if ext not in SCULPT_FORMATS:
        raise PsdError(f"a sculpt must be {', '.join(SCULPT_FORMATS)}, got {ext or 'no extension'!r}", file=str(path),
                       pointer=where)
    _check_readable(path, where)
    if ext == ".obj":
        points, found = _read_obj(path, vertex_count, where)
    elif ext == ".npy":
        points = _read_npy(path, vertex_count, where, others)
        found = len(points)
    else:
        points = _read_gltf(path, vertex_count)
        found = len(points)
    return _checked(path, np.asarray(points, np.float64), found, vertex_count, where, others)


def _checked(path: Path, points: np.ndarray, found: int, vertex_count: int, where: str | None, others) -> np.ndarray:
    """A sculpt's positions (``found`` of them in the file, the first ``vertex_count`` given), refused by name when
    the count differs from the rig's, or a vertex is not finite or not within :data:`MAGNITUDE_LIMIT`."""
    if found != vertex_count:
        raise PsdError(f"the sculpt has {found} vertices but the rig's mesh has {vertex_count}, "
                       f"{count_advice(found, vertex_count, others)}; export the mesh without welding or reordering "
                       "vertices (start from psd pose --obj)", file=str(path), pointer=where)
    _check_values(path, points, where, "the sculpt")
    if vertex_count and not (points != points[0]).any():  # (finite by now; 0.01 s where np.ptp took 0.05 at 1M)
        raise PsdError("every vertex of the sculpt is at the same point: a degenerate file", file=str(path),
                       pointer=where)
    return points


def _check_values(path: Path, points: np.ndarray, where: str | None, what: str) -> None:
    """Every vertex of ``what`` (the sculpt, or one of its objects) finite and within :data:`MAGNITUDE_LIMIT`: one
    chunked pass (``value_range``: NaN makes it NaN) answers both for a good file; a bad one is searched for the
    first vertex at fault."""
    lo, hi = value_range(points)
    if np.isfinite(lo) and np.isfinite(hi) and max(-lo, hi) <= MAGNITUDE_LIMIT:
        return
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if len(bad):
        raise PsdError(f"vertex {int(bad[0])} of {what} is not finite ({len(bad)} vertices are not)",
                       file=str(path), pointer=where)
    far = np.flatnonzero(np.abs(points).max(axis=1, initial=0.0) > MAGNITUDE_LIMIT) if len(points) else []
    if len(far):
        k = int(far[0])
        raise PsdError(f"vertex {k} of {what} is at {[float(x) for x in points[k]]}, beyond {MAGNITUDE_LIMIT:.3g} "
                       f"scene units ({len(far)} vertices are): expected a model's size", file=str(path),
                       pointer=where)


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


def _read_npy(path: Path, vertex_count: int, where: str | None, others=()) -> np.ndarray:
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
                               f"read) but the rig's mesh has {vertex_count}, "
                               f"{count_advice(shape[0], vertex_count, others)}; export the mesh without welding or "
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


def read_sculpt_objects(path: str | os.PathLike, meshes: list[tuple[str, int]], *, option: str | None = "--sculpt",
                        others=()) -> dict[str, np.ndarray] | np.ndarray:
    """A sculpt of a rig with several meshes: an OBJ of ``o NAME`` objects is matched to the meshes by name
    (``meshes``: each mesh's node name and vertex count) and returned as ``{name: (n, 3) float64}`` for the objects
    it has (a mesh it has no object for is unchanged); any other sculpt (one object, ``.npy``, glTF) is read as the
    meshes' vertices concatenated (:func:`read_sculpt`), an array. A mismatch names the object and both counts."""
    path = Path(path)
    where = f"option {option}" if option else None
    total = sum(n for _, n in meshes)
    if path.suffix.lower() != ".obj":
        return read_sculpt(path, total, option=option, others=others)
    _check_readable(path, where)
    objects, _ = _obj_objects(path, where)
    if len(objects) <= 1:  # one object (or none): the sculpt of every mesh, as read_sculpt checks it
        if not objects:
            raise PsdError("the OBJ has no 'v' lines (vertex positions)", file=str(path), pointer=where)
        points = objects[0][1]
        return _checked(path, np.asarray(points[:total], np.float64), len(points), total, where, others)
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
        _check_values(path, points, where, f"object {name!r}")
        out[name] = points
    return out


def _obj_objects(path: Path, where: str | None, limit: int | None = None
                 ) -> tuple[list[tuple[str | None, np.ndarray]], int]:
    """The OBJ's ``v`` lines by ``o`` object, in order: ``[(name or None, (n, 3) float64)]``, and how many ``v``
    lines it has. With ``limit`` only the first ``limit`` positions are kept (and parsed), the rest only counted:
    a file far larger than the rig's mesh is refused by its count without being held.

    The ``v`` lines of an exporter come in a few runs of consecutive lines (one per object): each run is parsed
    whole by numpy's text reader (:func:`_obj_runs`, 0.3 s for a million vertices); a file it cannot read so
    (malformed lines, runs broken up line by line) is read line by line, which also names the line at fault."""
    try:
        if path.stat().st_size <= OBJ_WHOLE_READ_BYTES:
            fast = _obj_runs(path.read_bytes(), limit)
            if fast is not None:
                return fast
        objects: list[tuple[str | None, list]] = [(None, [])]
        append = objects[-1][1].append
        found = 0
        with open(path, "r", encoding="utf-8", errors="replace") as fh:
            for number, line in enumerate(fh, start=1):
                head = line[:2]  # one slice, not four startswith calls a line
                if head == "v " or head == "v\t":
                    found += 1
                    if limit is not None and found > limit:
                        continue  # counted, not kept: the count's refusal says how many
                    parts = line.split()
                    try:
                        append((float(parts[1]), float(parts[2]), float(parts[3])))
                    except (IndexError, ValueError):
                        raise PsdError(f"line {number} is not 'v X Y Z': {line.strip()[:60]!r}",
                                       file=str(path), pointer=where) from None
                elif head == "o " or head == "o\t":
                    objects.append((line[2:].strip(), []))
                    append = objects[-1][1].append
    except OSError as e:
        raise PsdError(f"cannot read the sculpt: {e.strerror or e}", file=str(path), pointer=where) from None
    return [(name, np.array(points, np.float64).reshape(-1, 3)) for name, points in objects if points], found


#: An OBJ up to this size is read whole and its runs of ``v`` lines parsed by numpy; a larger one is streamed
#: line by line (a wrong file of many gigabytes is counted and refused without being held).
OBJ_WHOLE_READ_BYTES = 1 << 30


#: More runs of ``v`` lines than this (vertices interleaved with other lines) are read line by line.
OBJ_MAX_RUNS = 256


#: The start of a ``v`` line after the first, the end of a run of them, an ``o`` line after the first.
_V_LINE = re.compile(rb"\nv[ \t]")
_RUN_END = re.compile(rb"\n(?!v[ \t])")
_O_LINE = re.compile(rb"\no[ \t]")


def _obj_runs(data: bytes, limit: int | None) -> tuple[list[tuple[str | None, np.ndarray]], int] | None:
    """:func:`_obj_objects` for a file whose ``v`` lines come in runs of consecutive lines, or None where numpy's
    reader refuses a run (the line-by-line reader then says which line) or there are too many runs. The runs
    are found by searching for line starts (a million ``v`` and two million ``f`` lines: a tenth of a second), not
    by splitting the file into lines."""
    def line_start(pattern, letter: bytes, pos: int) -> int | None:
        """Where the first line starting with ``letter`` and a space or tab at or after ``pos`` (a line start)
        begins."""
        if pos == 0 and data[:2] in (letter + b" ", letter + b"\t"):
            return 0
        m = pattern.search(data, max(0, pos - 1))
        return None if m is None else m.start() + 1

    o_starts = []
    pos = 0
    while (o := line_start(_O_LINE, b"o", pos)) is not None:
        o_starts.append(o)
        pos = o + 2
    names = [None] + [data[o + 2:(data.find(b"\n", o) + 1 or len(data))].decode("utf-8", errors="replace").strip()
                      for o in o_starts]
    objects: list[tuple[str | None, list[np.ndarray]]] = []
    owner = -1
    found = kept = runs = 0
    pos = 0
    while (a := line_start(_V_LINE, b"v", pos)) is not None:
        runs += 1
        if runs > OBJ_MAX_RUNS:
            return None
        end = _RUN_END.search(data, a)
        b = len(data) if end is None else end.start() + 1
        count = data.count(b"\n", a, b) + (not data.endswith(b"\n") and b == len(data))
        found += count
        pos = b
        want = count if limit is None else min(count, max(0, limit - kept))
        if not want:
            continue
        o = int(np.searchsorted(o_starts, a))  # the object: the o lines before the run
        if o != owner:
            objects.append((names[o], []))
            owner = o
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # a partial read is a refusal, not a warning
                points = np.loadtxt(io.BytesIO(data[a:b]), usecols=(1, 2, 3), ndmin=2, dtype=np.float64,
                                    comments="#", max_rows=want)
        except (ValueError, UserWarning, RuntimeWarning):
            return None
        if len(points) != want:  # a line break numpy reads that the search did not (a bare carriage return)
            return None
        objects[-1][1].append(points)
        kept += want
    return [(name, parts[0] if len(parts) == 1 else np.concatenate(parts)) for name, parts in objects], found


def _read_obj(path: Path, vertex_count: int, where: str | None) -> tuple[np.ndarray, int]:
    """The first ``vertex_count`` positions of the OBJ's ``v`` lines (every object's, in order), and how many ``v``
    lines it has."""
    objects, found = _obj_objects(path, where, limit=vertex_count)
    if not objects:
        raise PsdError("the OBJ has no 'v' lines (vertex positions)", file=str(path), pointer=where)
    return np.concatenate([points for _, points in objects]), found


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
             objects: list[tuple[str, slice]] | None = None, uv: np.ndarray | None = None,
             face_materials: np.ndarray | None = None, materials: list[str] | None = None,
             mtllib: str | None = None) -> bytes:
    """An OBJ of ``positions`` in order (one ``v`` line each, never welded) and ``triangles`` (1-based); with
    ``objects`` (each a name and its vertex range, in order) one ``o NAME`` object per range, each with the
    triangles of its vertices. With ``uv`` ((V, 2), glTF's top-left origin) one ``vt`` per vertex (OBJ's origin is
    bottom-left: ``1 − v``) and faces ``f a/a b/b c/c``; with ``face_materials`` (per triangle, an index into
    ``materials`` or −1) and ``mtllib``, ``usemtl`` where the material changes. The vertex count and order never
    change."""
    positions = np.asarray(positions, np.float64)
    triangles = np.asarray(triangles, np.int64).reshape(-1, 3)
    out = io.StringIO()
    if comment:
        out.write("".join(f"# {line}\n" for line in comment.splitlines()))
    if mtllib:
        out.write(f"mtllib {mtllib}\n")
    for name, span in objects or [(None, slice(0, len(positions)))]:
        if name is not None:
            out.write(f"o {name}\n")
        np.savetxt(out, positions[span], fmt="v %.9g %.9g %.9g")
        if uv is not None:
            texcoords = np.asarray(uv[span], np.float64).copy()
            texcoords[:, 1] = 1.0 - texcoords[:, 1]
            np.savetxt(out, texcoords, fmt="vt %.9g %.9g")
        chosen = ((triangles[:, 0] >= span.start) & (triangles[:, 0] < span.stop)) if objects else \
            np.ones(len(triangles), bool)
        faces = triangles[chosen] + 1
        groups = face_materials[chosen] if face_materials is not None else np.full(len(faces), -1)
        fmt = "f %d/%d %d/%d %d/%d" if uv is not None else "f %d %d %d"
        start = 0
        while start < len(faces):
            stop = start + 1
            while stop < len(faces) and groups[stop] == groups[start]:
                stop += 1
            if materials is not None and groups[start] >= 0:
                out.write(f"usemtl {materials[groups[start]]}\n")
            block = faces[start:stop]
            np.savetxt(out, np.repeat(block, 2, axis=1) if uv is not None else block, fmt=fmt)
            start = stop
    return out.getvalue().encode("utf-8")


def mtl_text(materials: list[tuple[str, str]]) -> bytes:
    """A material library: each ``(name, texture file)`` a white diffuse material with that base-colour map."""
    lines = ["# psd pose --obj: the meshes' base-colour textures"]
    for name, image in materials:
        lines += [f"newmtl {name}", "Kd 1 1 1", f"map_Kd {image}", ""]
    return ("\n".join(lines) + "\n").encode("utf-8")


def write_obj(path: str | os.PathLike, positions: np.ndarray, triangles: np.ndarray, *, comment: str = "",
              objects: list[tuple[str, slice]] | None = None, uv: np.ndarray | None = None,
              texture_ids: np.ndarray | None = None, textures: list | None = None) -> list[str]:
    """Write :func:`obj_text` atomically; with ``uv``, ``texture_ids`` (per vertex) and ``textures``
    (``viewer.core.model.Texture``), also ``NAME.mtl`` and each texture used as ``NAME_texture_K.png`` beside it.
    Returns the side files written."""
    path = Path(path)
    side: dict[str, bytes] = {}
    face_materials = names = mtllib = None
    if uv is not None and texture_ids is not None and textures:
        from viewer.io.images import encode_png

        tri = np.asarray(triangles, np.int64).reshape(-1, 3)
        per_face = np.asarray(texture_ids, np.int64)[tri[:, 0]] if len(tri) else np.zeros(0, np.int64)
        used = sorted(int(t) for t in set(per_face.tolist()) if t >= 0)
        names = [f"psd_texture_{t}" for t in range(len(textures))]
        mtllib = f"{path.stem}.mtl"
        materials = []
        for t in used:
            image_name = f"{path.stem}_texture_{t}.png"
            side[image_name] = encode_png(textures[t].image)
            materials.append((names[t], image_name))
        side[mtllib] = mtl_text(materials)
        face_materials = per_face
    # One write of all of them (every name checked first; the OBJ first, as a FIFO it may still fail): a failure
    # leaves neither the OBJ nor its .mtl and textures.
    with StagedOutputs([path, *(path.parent / name for name in side)]) as staged:
        staged.write(path, obj_text(positions, triangles, comment=comment, objects=objects, uv=uv,
                                    face_materials=face_materials, materials=names, mtllib=mtllib))
        for name, data in side.items():
            staged.write(path.parent / name, data)
    return list(side)
