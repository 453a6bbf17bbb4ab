"""``psd example add|remove``: a sculpt at a pose becomes an example (inverse skinning into the rest frame, a new
morph target); the posed mesh to sculpt on (``psd pose --obj``)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from viewer.authoring.document import (
    Warn,
    add_target,
    deformed_mesh,
    open_document,
    pose_space_json,
    pose_text,
    read_scene,
    remove_target,
    set_target,
)
from viewer.core.geometry import bbox_diagonal
from viewer.errors import PsdError

#: A corrective reaching further than this fraction of the mesh's bounding-box diagonal is reported: the sculpt is
#: more likely another mesh with the same vertex count, another vertex order or another pose than a sculpt.
SCULPT_REACH_WARN = 0.5


def sculpt_to_delta(rig, pose: Mapping[str, float], sculpt: np.ndarray, space: str = "posed"):
    """The corrective (rest-frame delta) of a sculpt made at ``pose``: inverse skinning for ``posed`` (world space
    as shown at the pose), the sculpt as is for ``rest``; relative to the rest mesh with the file's own blend shapes
    at their weights (``Rig.free_targets``), which psd mode shows under the correctives.
    Returns ``(delta (V, 3) float32, InverseReport|None)``."""
    from viewer.core import skeleton
    from viewer.core.inverse_skinning import blended_skin_matrices, invert_skinning

    if space not in ("posed", "rest"):
        raise PsdError(f"--space {space!r}: expected posed or rest")
    node_pose, _ = rig.node_pose(pose)
    # What psd mode shows at the pose before any corrective: the rest mesh with the file's own blend shapes (the
    # targets no example uses) at their weights. The corrective is the whole rest-frame difference from it.
    rest = rig.geometry.positions.astype(np.float64)
    free = rig.free_targets
    if len(free):
        w = rig.blend_weights(None, node_pose)[free].astype(np.float64)
        rest = rest + np.einsum("t,tvi->vi", w, rig.geometry.targets[free].astype(np.float64))
    if space == "rest":
        return (np.asarray(sculpt, np.float64) - rest).astype(np.float32), None
    world = skeleton.world_matrices(rig.scene, skeleton.local_matrices(rig.scene, node_pose))
    if rig.palette is not None:
        matrices = blended_skin_matrices(rig.geometry.joints, rig.geometry.weights, rig.palette.matrices(world))
    elif rig.skin_index is not None:
        bones = skeleton.skin_joint_matrices(rig.scene, rig.skin_index, world)
        matrices = blended_skin_matrices(rig.geometry.joints, rig.geometry.weights, bones)
    else:
        matrices = world[rig.mesh_node]
    rest_new, report = invert_skinning(sculpt, rest, matrices)
    return (rest_new - rest).astype(np.float32), report


def derived_normals(rig, delta: np.ndarray) -> np.ndarray:
    from viewer.core.geometry import vertex_normals

    g = rig.geometry
    return (vertex_normals(g.positions + delta, g.indices) - g.normals).astype(np.float32)


def example_add(path, name: str, pose: Mapping[str, float], sculpt_path, *, space: str = "posed", out=None,
                warn: Warn | None = None, replace: bool = False) -> str:
    """``psd example add``: the sculpt at ``pose`` becomes example ``name`` (a new morph target on the mesh).

    ``replace`` (the viewer's live link): an existing example of that name at the same pose gets the sculpt's
    corrective in place of its own (same target index), instead of being refused."""
    from viewer.io.rigs import load_rig
    from viewer.io.sculpts import read_sculpt

    rig = load_rig(str(path))
    if rig.pose_space is None or not rig.pose_space.axes:
        raise PsdError("this file has no pose-space axes: add one first (psd axis add)", file=str(path),
                       pointer="/extras/psd/axes")
    full = rig.pose_space.complete(pose)
    if name in rig.example_names:
        if not replace:
            raise PsdError(f"example {name!r} exists already (psd example remove it first)", file=str(path),
                           pointer="/extras/psd/examples")
        there = rig.example_pose(name)
        if there != full:
            raise PsdError(f"example {name!r} is at {pose_text(there)}, not {pose_text(full)}: remove it or pick "
                           "another name", file=str(path), pointer="/extras/psd/examples")
    sculpt = read_sculpt(sculpt_path, rig.vertex_count)
    delta, report = sculpt_to_delta(rig, full, sculpt, space)
    if report is not None and report.ill_conditioned and warn is not None:
        warn(report.describe())
    reach = float(np.sqrt(np.max(np.einsum("vi,vi->v", delta.astype(np.float64), delta), initial=0.0)))
    size = bbox_diagonal(rig.geometry.positions)
    if warn is not None and size > 0 and reach > SCULPT_REACH_WARN * size:
        warn(f"{sculpt_path}: the sculpt moves vertices up to {reach:.3g} ({reach / size:.2g}x the mesh's size) from "
             f"the mesh at {pose_text(full)}: is it this mesh, in this vertex order, posed at this pose?")
    doc = open_document(path)
    psd = pose_space_json(doc, rig.scene, create=False)
    mesh_index = deformed_mesh(doc, psd)
    if name in rig.example_names:
        target = int(next(e["target"] for e in psd["examples"] if isinstance(e, dict) and e.get("name") == name))
        set_target(doc, mesh_index, target, delta, derived_normals(rig, delta))
    else:
        target = add_target(doc, mesh_index, name, delta, derived_normals(rig, delta))
        psd["examples"].append({"name": name, "target": target, "pose": {k: float(v) for k, v in dict(pose).items()}})
    posed = None

    def check(probe: Path) -> None:
        nonlocal posed
        checked = load_rig(str(probe))
        checked.solved  # a meaningless solve is refused here, before anything is written
        posed = checked.deform(full, mode="psd")

    written = doc.save(out, check=check)
    err = ""
    if space == "posed" and posed is not None:
        diag = float(np.linalg.norm(np.ptp(sculpt, axis=0))) or 1.0
        err = f"; PSD at the pose matches the sculpt to {np.abs(posed - sculpt).max() / diag:.2g} of its size"
    return f"wrote {written}: example {name!r} (target {target}) at {pose_text(full)}{err}"


def write_posed_obj(path, rig, positions: np.ndarray, mode: str) -> str:
    """``psd pose --obj`` and the viewer's "export posed mesh": the posed vertices in the mesh's order (never
    welded) with its triangles, to sculpt on and bring back with ``psd example add``."""
    from viewer.io.sculpts import write_obj

    write_obj(path, positions, rig.geometry.indices,
              comment=f"{rig.source} posed by psd ({mode}): {len(positions)} vertices in the mesh's order; sculpt "
                      "without welding or reordering, then psd example add")
    return f"wrote {path}: {len(positions)} vertices, {len(rig.geometry.indices)} triangles"



def example_remove(path, name: str, *, out=None) -> str:
    """``psd example remove``: its morph target goes too, and the later targets are renumbered."""
    scene = read_scene(path)
    doc = open_document(path)
    psd = pose_space_json(doc, scene, create=False)
    found = [k for k, e in enumerate(psd["examples"]) if isinstance(e, dict) and e.get("name") == name]
    if not found:
        names = [e.get("name") for e in psd["examples"] if isinstance(e, dict)]
        raise PsdError(f"no example {name!r}; the rig has {', '.join(map(str, names)) or 'none'}", file=str(path),
                       pointer="/extras/psd/examples")
    example = psd["examples"].pop(found[0])
    target = int(example["target"])
    shared = [e.get("name") for e in psd["examples"] if e.get("target") == target]
    if not shared:  # another example using the same target keeps it
        remove_target(doc, deformed_mesh(doc, psd), target)
        for e in psd["examples"]:
            if isinstance(e.get("target"), int) and e["target"] > target:
                e["target"] -= 1
    return f"wrote {doc.save(out)}: example {name!r} removed" + ("" if shared else f" with target {target}")

