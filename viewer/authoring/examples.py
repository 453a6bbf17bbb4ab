"""``psd example add|remove``: a sculpt at a pose becomes an example (inverse skinning into the rest frame, a new
morph target); the posed mesh to sculpt on (``psd pose --obj``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from viewer.authoring.document import RigEdit, Warn, add_target, pose_text, remove_target, set_target
from viewer.core.geometry import bbox_diagonal
from viewer.errors import PsdError

#: Sculpts of at least this many vertices are inverse-skinned in ranges over the cores.
PARALLEL_MIN_VERTICES = 32768

#: A corrective reaching further than this fraction of the mesh's bounding-box diagonal is reported: the sculpt is
#: more likely another mesh with the same vertex count, another vertex order or another pose than a sculpt.
SCULPT_REACH_WARN = 0.5


def sculpt_to_delta(rig, pose: Mapping[str, float], sculpt: np.ndarray, space: str = "posed", *,
                    vertices: np.ndarray | None = None):
    """The corrective (rest-frame delta) of a sculpt made at ``pose``: inverse skinning for ``posed`` (world space
    as shown at the pose), the sculpt as is for ``rest``; relative to the rest mesh with the file's own blend shapes
    at their weights (``Rig.free_targets``), which psd mode shows under the correctives.

    ``vertices`` (indices): only those rows, ``sculpt`` being ``(V, 3)`` still (the viewer's live link solves
    only the vertices a save moved; every vertex is solved on its own, so a row is the same either way).
    Returns ``(delta (V, 3) or (len(vertices), 3) float32, InverseReport|None)``, the report's vertices numbered
    as the mesh's."""
    from viewer.core import parallel
    from viewer.core.inverse_skinning import WORST_REPORTED, InverseReport

    if space not in ("posed", "rest"):
        raise PsdError(f"--space {space!r}: expected posed or rest")
    count = len(sculpt) if vertices is None else len(vertices)
    workers = parallel.workers()
    if space == "rest" or count < PARALLEL_MIN_VERTICES or workers == 1:
        return _sculpt_rows_to_delta(rig, pose, sculpt, space, vertices)
    # Every vertex is inverted on its own: ranges of them over the cores (numpy's linear algebra releases the GIL),
    # the same rows bit for bit.
    every = np.arange(count) if vertices is None else np.asarray(vertices, np.int64)
    with parallel.one_blas_thread():
        parts = list(parallel.pool().map(lambda rows: _sculpt_rows_to_delta(rig, pose, sculpt, space, rows),
                                         np.array_split(every, workers)))
    reports = [r for _, r in parts]
    worst = sorted((w for r in reports for w in r.worst), key=lambda vc: -vc[1])[:WORST_REPORTED]
    report = InverseReport(sum(r.vertex_count for r in reports), sum(r.ill_conditioned for r in reports), worst)
    return np.concatenate([d for d, _ in parts]), report


def _sculpt_rows_to_delta(rig, pose, sculpt, space, vertices):
    """:func:`sculpt_to_delta` of the rows ``vertices`` (None: all) on the calling thread."""
    from viewer.core import skeleton
    from viewer.core.inverse_skinning import blended_skin_matrices, invert_skinning

    rows = slice(None) if vertices is None else np.asarray(vertices, np.int64)
    sculpt = np.asarray(sculpt, np.float64)[rows]
    node_pose, _ = rig.node_pose(pose)
    # What psd mode shows at the pose before any corrective: the rest mesh with the file's own blend shapes (the
    # targets no example uses) at their weights. The corrective is the whole rest-frame difference from it.
    g = rig.geometry
    rest = g.positions[rows].astype(np.float64)
    free = rig.free_targets
    if len(free):
        w = rig.blend_weights(None, node_pose)[free].astype(np.float64)
        rest = rest + np.einsum("t,tvi->vi", w, g.targets[free][:, rows].astype(np.float64))
    if space == "rest":
        return (sculpt - rest).astype(np.float32), None
    world = skeleton.world_matrices(rig.scene, skeleton.local_matrices(rig.scene, node_pose))
    if rig.palette is not None:
        matrices = blended_skin_matrices(g.joints[rows], g.weights[rows], rig.palette.matrices(world))
    elif rig.skin_index is not None:
        bones = skeleton.skin_joint_matrices(rig.scene, rig.skin_index, world)
        matrices = blended_skin_matrices(g.joints[rows], g.weights[rows], bones)
    else:
        matrices = world[rig.mesh_node]
    rest_new, report = invert_skinning(sculpt, rest, matrices)
    if vertices is not None:
        report = dataclasses.replace(report, worst=[(int(rows[v]), c) for v, c in report.worst])
    return (rest_new - rest).astype(np.float32), report


def derived_normals(rig, delta: np.ndarray) -> np.ndarray:
    from viewer.core.geometry import vertex_normals

    g = rig.geometry
    return (vertex_normals(g.positions + delta, g.indices) - g.normals).astype(np.float32)


def example_driver(rig, pose: Mapping[str, float], driver: str | None = None) -> int:
    """The driver an example at ``pose`` belongs to: the one of its axes (axes of two drivers refused, naming both),
    ``driver`` for a pose that names none, or the rig's only driver."""
    ps = rig.pose_space
    found = sorted({ps.driver_of_axis(a) for a in pose})
    if len(found) > 1:
        names = [ps.drivers[d].name for d in found]
        axes = ["{}: {}".format(ps.drivers[d].name, ", ".join(a for a in pose if ps.driver_of_axis(a) == d))
                for d in found]
        raise PsdError(f"the pose names axes of drivers {' and '.join(map(repr, names))} ({'; '.join(axes)}): an "
                       "example belongs to one driver; pose the other driver's axes in an example of its own")
    if found:
        if driver is not None and ps.drivers[found[0]].name != driver:
            raise PsdError(f"--driver {driver}: the pose's axes are driver {ps.drivers[found[0]].name!r}'s")
        return found[0]
    if driver is not None:
        return [d.name for d in ps.drivers].index(ps.driver(driver).name)
    if len(ps.drivers) == 1:
        return 0
    raise PsdError(f"an example at the default pose names no axis, so its driver is not known: give --driver "
                   f"({', '.join(d.name for d in ps.drivers)})")


def helper_offsets(rig, helpers: Mapping) -> list[dict]:
    """``{joint name or index: (rx, ry, rz[, tx, ty, tz])}`` (degrees about the joint's local X, Y, Z, applied X
    first as ``--joint``; translation in its parent's units) → the ``helpers`` entries of an example."""
    from viewer.core.posing import joint_rotation

    out = []
    for key, values in helpers.items():
        values = [float(v) for v in values]
        if len(values) not in (3, 6) or not np.isfinite(values).all():
            raise PsdError(f"--helper {key}: expected RX,RY,RZ[:TX,TY,TZ] (finite numbers)")
        joint = key if isinstance(key, (int, np.integer)) else rig.joint_index(str(key))
        q = joint_rotation(np.array([0.0, 0.0, 0.0, 1.0]), values[:3])
        entry = {"joint": int(joint), "rotation": [float(x) for x in q]}
        if len(values) == 6:
            entry["translation"] = values[3:]
        name = rig.scene.nodes[int(joint)].name
        if name:
            entry["joint_name"] = name
        out.append(entry)
    return out


def mesh_pieces(rig) -> list[slice]:
    """The vertex range of each deformed mesh in the rig's concatenated vertices."""
    parts = rig.parts
    return list(parts.vertex_slices) if parts is not None and len(rig.pose_space.meshes) > 1 else \
        [slice(0, rig.vertex_count)]


def mesh_names(rig) -> list[str]:
    """The deformed meshes' names as ``psd pose --obj`` writes its objects (the nodes' names, else ``node_N``)."""
    return [rig.scene.nodes[n].name or f"node_{n}" for n in rig.pose_space.meshes] if rig.pose_space is not None \
        else [rig.scene.nodes[rig.mesh_node].name or f"node_{rig.mesh_node}"]


def read_rig_sculpt(rig, sculpt_path, pose: Mapping[str, float], space: str) -> np.ndarray:
    """A sculpt of every deformed mesh, ``(V, 3)``: an OBJ of objects named as the meshes (``psd pose --obj``)
    replaces the meshes it has and keeps the others as psd shows them at ``pose`` (``space`` posed) or as they
    are at rest; any other sculpt is read whole (:func:`viewer.io.sculpts.read_sculpt`)."""
    from viewer.io.sculpts import read_sculpt_objects

    pieces = mesh_pieces(rig)
    names = mesh_names(rig)
    mine = set(rig.pose_space.meshes) if rig.pose_space is not None else {rig.mesh_node}
    others = [sum(len(p.positions) for p in rig.scene.meshes[rig.scene.nodes[n].mesh].primitives)
              for n in rig.scene.mesh_nodes() if n not in mine]
    got = read_sculpt_objects(sculpt_path, [(n, p.stop - p.start) for n, p in zip(names, pieces)], others=others)
    if isinstance(got, np.ndarray):
        return got
    base = rig.deform(pose, mode="psd") if space == "posed" else rig.geometry.positions.astype(np.float64)
    out = np.array(base, np.float64)
    for name, piece in zip(names, pieces):
        if name in got:
            out[piece] = got[name]
    return out


#: A sculpt that lies this much closer to the posed mesh once turned by 90° about X (a Z-up export of a Y-up mesh)
#: than as it is was exported with the wrong up axis.
UP_AXIS_RATIO = 0.1
#: ... and only when, as it is, it is this far from the posed mesh (in bounding-box diagonals): not a small sculpt.
UP_AXIS_MIN_OFFSET = 0.05
#: The turns an exporter's up axis makes: name, and the matrix applied to the sculpt to undo it.
UP_AXIS_TURNS = (("Up Z (Blender's Forward Y, Up Z)", np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])),
                 ("Up -Z", np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])))


def check_up_axis(sculpt: np.ndarray, shown: np.ndarray, source) -> None:
    """Refuse a sculpt exported with another up axis: one that matches the mesh psd shows at the pose far better
    (:data:`UP_AXIS_RATIO`) after a quarter turn about X than as it is, naming the export setting to change."""
    shown = np.asarray(shown, np.float64)
    sculpt = np.asarray(sculpt, np.float64)
    size = bbox_diagonal(shown) or 1.0
    as_is = float(np.sqrt(np.mean(np.sum((sculpt - shown) ** 2, axis=1))))
    if as_is < UP_AXIS_MIN_OFFSET * size:
        return
    for what, turn in UP_AXIS_TURNS:
        turned = float(np.sqrt(np.mean(np.sum((sculpt @ turn.T - shown) ** 2, axis=1))))
        if turned < UP_AXIS_RATIO * as_is:
            raise PsdError(f"the sculpt lies {as_is:.3g} from the mesh at the pose, but only {turned:.3g} once turned "
                           f"90 degrees about X: it was exported with {what}; export it Y-up instead (Blender's OBJ "
                           "exporter: Forward -Z, Up Y, its default; glTF is Y-up always)", file=str(source),
                           pointer="option --sculpt")


def _example_from_target(edit, name: str, pose, target, d: int, full, helpers: Mapping | None = None) -> str:
    """``psd example add --target MORPH``: an existing morph target (by name or index, on the deformed mesh; the
    first of several meshes that has it) becomes example ``name``'s corrective, in the rest frame as it is, with the
    ``helpers`` offsets as a sculpt's example has them."""
    rig, json = edit.rig, edit.json
    names = rig.geometry.target_names
    count = rig.geometry.target_count
    if isinstance(target, str) and not target.strip().lstrip("-").isdigit():
        matches = [k for k, n in enumerate(names) if n == target or n.split("/", 1)[-1] == target]
        if not matches:
            raise PsdError(f"--target {target!r}: no morph target of that name; the deformed mesh has "
                           f"{', '.join(names[:30]) or 'none'}", file=str(edit.path))
        index = matches[0]
    else:
        index = int(target)
        if not 0 <= index < count:
            raise PsdError(f"--target {target}: the deformed mesh has morph targets 0..{count - 1}",
                           file=str(edit.path))
    m, local = 0, index
    if len(mesh_pieces(rig)) > 1:  # the rig's targets are its meshes' one after another
        m, span = next((k, t) for k, t in enumerate(rig.geometry.parts.target_slices) if t.start <= index < t.stop)
        local = index - span.start
        json.upgrade()
    offsets = helper_offsets(rig, helpers or {})
    if offsets or len(json.drivers()) > 1:
        json.upgrade()
    example = {"name": name, "pose": {k: float(v) for k, v in dict(pose).items()}}
    json.set_targets(example, [(m, local)])
    if offsets:
        example["helpers"] = offsets
    json.drivers()[d]["examples"].append(example)
    written = edit.save()
    return f"wrote {written}: example {name!r} (target {index}, {names[index]}) at {pose_text(full)}"


def example_add(path, name: str, pose: Mapping[str, float], sculpt_path, *, space: str = "posed", out=None,
                warn: Warn | None = None, replace: bool = False, driver: str | None = None,
                helpers: Mapping | None = None, target=None) -> str:
    """``psd example add``: the sculpt at ``pose`` becomes example ``name`` of the driver of its axes: a new morph
    target on each deformed mesh the sculpt changes (one mesh: always one), and ``helpers`` (joint → rx, ry, rz[, tx,
    ty, tz]) the helper joints' offsets at the example.

    ``replace`` (the viewer's live link): an existing example of that name at the same pose gets the sculpt's
    corrective in place of its own (same target indices), instead of being refused. ``target`` (a morph target's
    name or index, instead of a sculpt): that target of the file, in the rest frame, becomes the example's
    corrective as it is (a shape key sculpted in Blender)."""
    name = str(name).strip()
    if not name:
        raise PsdError("the example needs a name (an empty NAME was given)")
    edit = RigEdit(path, out=out, require="axes")
    rig, json = edit.rig, edit.json
    full = rig.pose_space.complete(pose)
    d = example_driver(rig, pose, driver)
    existing = json.example(name)
    if existing is not None:
        if not replace:
            raise PsdError(f"example {name!r} exists already (psd example remove it first)", file=str(path),
                           pointer="/extras/psd")
        there = rig.example_pose(name)
        if there != full:
            raise PsdError(f"example {name!r} is at {pose_text(there)}, not {pose_text(full)}: remove it or pick "
                           "another name", file=str(path), pointer="/extras/psd")
    if target is not None:
        return _example_from_target(edit, name, pose, target, d, full, helpers)
    if sculpt_path is None:
        raise PsdError("psd example add needs --sculpt FILE (a sculpt at the pose) or --target MORPH (a morph target "
                       "the file has)")
    sculpt = read_rig_sculpt(rig, sculpt_path, full, space)
    if space == "posed":
        check_up_axis(sculpt, rig.deform(full, mode="psd"), sculpt_path)
    delta, report = sculpt_to_delta(rig, full, sculpt, space)
    if report is not None and report.ill_conditioned and warn is not None:
        warn(report.describe())
    reach = float(np.sqrt(np.max(np.einsum("vi,vi->v", delta.astype(np.float64), delta), initial=0.0)))
    size = rig.geometry.rest_diagonal()
    if warn is not None and size > 0 and reach > SCULPT_REACH_WARN * size:
        warn(f"{sculpt_path}: the sculpt moves vertices up to {reach:.3g} ({reach / size:.2g}x the mesh's size) from "
             f"the mesh at {pose_text(full)}: is it this mesh, in this vertex order, posed at this pose?")
    normals = derived_normals(rig, delta)
    pieces = mesh_pieces(rig)
    if existing is not None:
        for m, t in json.targets(existing[1]):
            set_target(edit.doc, json.mesh_of(m), t, delta[pieces[m]], normals[pieces[m]])
        targets = json.targets(existing[1])
    else:
        moved = [m for m, piece in enumerate(pieces) if np.any(delta[piece] != 0)] or [0]
        targets = [(m, add_target(edit.doc, json.mesh_of(m), name, delta[pieces[m]], normals[pieces[m]]))
                   for m in moved]
        offsets = helper_offsets(rig, helpers or {})
        if offsets or len(json.drivers()) > 1 or len(pieces) > 1:
            json.upgrade()
        example = {"name": name, "pose": {k: float(v) for k, v in dict(pose).items()}}
        json.set_targets(example, targets)
        if offsets:
            example["helpers"] = offsets
        json.drivers()[d]["examples"].append(example)
    posed = None

    def check(checked) -> None:
        nonlocal posed
        posed = checked.deform(full, mode="psd")

    written = edit.save(check)
    err = ""
    if space == "posed" and posed is not None:
        diag = float(np.linalg.norm(np.ptp(sculpt, axis=0))) or 1.0
        err = f"; PSD at the pose matches the sculpt to {np.abs(posed - sculpt).max() / diag:.2g} of its size"
    where = ", ".join(f"target {t}" + (f" of mesh {json.meshes()[m]}" if len(pieces) > 1 else "") for m, t in targets)
    in_driver = f" in driver {rig.pose_space.drivers[d].name!r}" if len(rig.pose_space.drivers) > 1 else ""
    return f"wrote {written}: example {name!r} ({where}){in_driver} at {pose_text(full)}{err}"


def write_posed_obj(path, rig, positions: np.ndarray, mode: str) -> str:
    """``psd pose --obj`` and the viewer's "export posed mesh": the posed vertices in the mesh's order (never
    welded) with its triangles, to sculpt on and bring back with ``psd example add``."""
    from viewer.io.sculpts import write_obj

    g = rig.geometry
    objects = list(zip(mesh_names(rig), mesh_pieces(rig))) if rig.pose_space is not None else None
    side = write_obj(path, positions, g.indices, objects=objects, uv=g.uv, texture_ids=g.texture_ids,
                     textures=g.textures,
                     comment=f"{rig.source} posed by psd ({mode}): {len(positions)} vertices in the mesh's order; "
                             "sculpt without welding or reordering, then psd example add")
    extra = f" (with {', '.join(side)})" if side else (", with its UVs" if g.uv is not None else "")
    return f"wrote {path}: {len(positions)} vertices, {len(g.indices)} triangles{extra}"



def example_remove(path, name: str, *, out=None) -> str:
    """``psd example remove``: its morph targets go too (unless another example shares one), and the later targets
    of each mesh are renumbered."""
    edit = RigEdit(path, out=out)
    json = edit.json
    driver, example = json.existing_example(name)
    driver["examples"] = [e for e in driver["examples"] if e is not example]
    removed = []
    for m, t in sorted(json.targets(example), key=lambda mt: -mt[1]):
        shared = [e.get("name") for d in json.drivers() for e in d["examples"]
                  if isinstance(e, dict) and (m, t) in json.targets(e)]
        if shared:  # another example using the same target keeps it
            continue
        remove_target(edit.doc, json.mesh_of(m), t)
        json.renumber_after_removal(m, t)
        removed.append(t)
    what = f" with target{'s' if len(removed) > 1 else ''} {', '.join(map(str, sorted(removed)))}" if removed else ""
    return f"wrote {edit.save()}: example {name!r} removed{what}"
