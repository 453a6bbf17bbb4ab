"""Making a rig: ``psd joints``, ``psd axis add|remove``, ``psd example add|remove``, ``psd mirror``, ``psd tune``.

Every edit loads the file losslessly (``viewer.io.gltf_document``), changes what it must — ``extras.psd``, the
deformed mesh's morph targets on every primitive, ``mesh.weights``, ``mesh.extras.targetNames``, node weights and
weight animations that must grow or shrink with them — and writes it back atomically, after the loader (and, for
examples, the solve) accepted the result. The math lives in ``viewer.core`` (``inverse_skinning``, ``symmetry``,
``tuning``); the viewer's authoring actions call these same functions.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from viewer.core.geometry import bbox_diagonal
from viewer.errors import PsdError

Warn = Callable[[str], None]
MIRRORED = "_mirrored"  # the suffix of a mirrored example whose name says no side
#: A corrective reaching further than this fraction of the mesh's bounding-box diagonal is reported: the sculpt is
#: more likely another mesh with the same vertex count, another vertex order or another pose than a sculpt.
SCULPT_REACH_WARN = 0.5


# ------------------------------------------------------------------------------------------------ reading
def _scene(path):
    from viewer.io.gltf import load_scene

    return load_scene(str(path))


def _joint_index(scene, joint, mesh: bool = False) -> int:
    """A node index from a name or an index (as text or int)."""
    if isinstance(joint, (int, np.integer)) or (isinstance(joint, str) and joint.strip().lstrip("-").isdigit()):
        i = int(joint)
        if not 0 <= i < len(scene.nodes):
            raise PsdError(f"joint {joint}: the file has nodes 0..{len(scene.nodes) - 1}", file=scene.source)
        return i
    matches = [i for i, n in enumerate(scene.nodes) if n.name == joint]
    if mesh and len(matches) > 1:  # a joint and the mesh it carries often share a name
        matches = [i for i in matches if scene.nodes[i].mesh is not None] or matches
    if not matches:
        if mesh:
            listed, what = scene.mesh_nodes(), "mesh nodes"
        else:
            listed, what = sorted({j for s in scene.skins for j in s.joints}), "skin joints"
        names = ", ".join(scene.nodes[j].name or f"node {j}" for j in listed[:40]) or "none"
        raise PsdError(f"no node named {joint!r}; the {what} are {names}", file=scene.source)
    if len(matches) > 1:
        raise PsdError(f"{len(matches)} nodes are named {joint!r} ({', '.join(map(str, matches))}): give the index",
                       file=scene.source)
    return matches[0]


def joints_text(path) -> str:
    """``psd joints``: the node tree, each joint with index, name, parent, skins, rest rotation (quaternion and XYZ
    Euler degrees, the ``--joint`` convention) and world position."""
    from scipy.spatial.transform import Rotation

    from viewer.core import skeleton

    scene = _scene(path)
    world = skeleton.world_matrices(scene, skeleton.local_matrices(scene))
    skins_of: dict[int, list[int]] = {}
    for s, skin in enumerate(scene.skins):
        for j in skin.joints:
            skins_of.setdefault(j, []).append(s)
    lines = [f"file: {scene.source}", f"{len(scene.nodes)} nodes, {len(skins_of)} joints in {len(scene.skins)} "
             f"skin(s); rotations: quaternion (x, y, z, w) and XYZ Euler degrees (X applied first: q = qz qy qx, as "
             "--joint)"]

    for i, depth, p in skeleton.tree_rows(scene):
        node = scene.nodes[i]
        q = np.asarray(node.rotation, np.float64)
        euler = Rotation.from_quat(q).as_euler("xyz", degrees=True) if np.linalg.norm(q) > 0 else np.zeros(3)
        pos = world[i][:3, 3]
        kind = f"joint of skin {','.join(map(str, skins_of[i]))}" if i in skins_of else \
            ("mesh" if node.mesh is not None else "node")
        lines.append(f"{'  ' * depth}[{i}] {node.name or '(unnamed)'}  {kind}  parent {p if p >= 0 else '-'}  "
                     f"rotation ({', '.join(f'{x:.4g}' for x in q)}) = XYZ ({', '.join(f'{x:.4g}' for x in euler)})"
                     f" deg  world ({', '.join(f'{x:.4g}' for x in pos)})")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------ the document
def _open(path):
    from viewer.io.gltf_document import GltfDocument

    return GltfDocument(path)


def _psd(doc, scene, *, create: bool, mesh=None) -> dict:
    from viewer.io.rig_format import default_mesh_node

    extras = doc.doc.setdefault("extras", {})
    if not isinstance(extras, dict):
        raise PsdError("the root 'extras' is not an object", file=str(doc.path), pointer="/extras")
    psd = extras.get("psd")
    if psd is None:
        if not create:
            raise PsdError("this file has no pose space (extras.psd): add an axis first (psd axis add)",
                           file=str(doc.path), pointer="/extras/psd")
        node = default_mesh_node(scene) if mesh is None else _joint_index(scene, mesh, mesh=True)
        if node is None:
            raise PsdError("this file has no mesh node to deform", file=str(doc.path), pointer="/nodes")
        if scene.nodes[node].mesh is None:
            names = ", ".join(f"{i} {scene.nodes[i].name or ''}".strip() for i in scene.mesh_nodes()[:20])
            raise PsdError(f"--mesh {mesh}: node {node} has no mesh; the mesh nodes are {names}", file=str(doc.path),
                           pointer=f"/nodes/{node}")
        psd = extras["psd"] = {"version": 1, "mesh_node": node, "axes": [], "examples": [],
                               "solver": {"method": "rbf", "kernel": "gaussian", "sigma": 0.35, "smoothing": 0.0,
                                          "polynomial": -1, "weighted": False}}
    elif mesh is not None and _joint_index(scene, mesh, mesh=True) != psd.get("mesh_node"):
        raise PsdError(f"--mesh {mesh}: the pose space deforms node {psd.get('mesh_node')} already (--mesh chooses it "
                       "only when the first axis makes the file a rig)", file=str(doc.path),
                       pointer="/extras/psd/mesh_node")
    psd.setdefault("axes", [])
    psd.setdefault("examples", [])
    return psd


def _mesh_index(doc, psd) -> int:
    node = psd.get("mesh_node")
    nodes = doc.doc.get("nodes", [])
    if not isinstance(node, int) or not 0 <= node < len(nodes) or "mesh" not in nodes[node]:
        raise PsdError(f"extras.psd.mesh_node {node!r} is not a mesh node", file=str(doc.path),
                       pointer="/extras/psd/mesh_node")
    return int(nodes[node]["mesh"])


# ------------------------------------------------------------------------------------------------ axes
def axis_add(path, name: str, *, joint=None, rotation_axis=None, minimum: float, maximum: float,
             default: float | None = None, mesh=None, out=None) -> str:
    """``psd axis add``: a joint-driven axis (``joint``, ``rotation_axis`` in the joint's local frame) or an
    abstract one. A plain glTF becomes a rig (``mesh``, or its first skinned or morphed mesh node)."""
    scene = _scene(path)
    doc = _open(path)
    psd = _psd(doc, scene, create=True, mesh=mesh)
    if any(isinstance(a, dict) and a.get("name") == name for a in psd["axes"]):
        raise PsdError(f"axis {name!r} exists already", file=str(path), pointer="/extras/psd/axes")
    if not (math.isfinite(minimum) and math.isfinite(maximum) and maximum > minimum):
        raise PsdError(f"--min {minimum:g} --max {maximum:g}: expected finite numbers with max > min")
    axis: dict = {"name": name, "min": float(minimum), "max": float(maximum)}
    if default is not None:
        if not minimum <= default <= maximum:
            raise PsdError(f"--default {default:g} is outside [{minimum:g}, {maximum:g}]")
        axis["default"] = float(default)
    if joint is not None:
        index = _joint_index(scene, joint)
        direction = np.asarray(rotation_axis if rotation_axis is not None else (0.0, 0.0, 1.0), np.float64)
        if direction.shape != (3,) or not np.isfinite(direction).all() or np.linalg.norm(direction) == 0:
            raise PsdError(f"--rotation-axis {rotation_axis!r}: expected X,Y,Z, not all zero")
        axis["joint"] = index
        axis["rotation_axis"] = [float(x) for x in direction / np.linalg.norm(direction)]
        taken = [a.get("name") for a in psd["axes"] if isinstance(a, dict) and a.get("joint") == index and
                 np.allclose(a.get("rotation_axis", [0, 0, 1]), axis["rotation_axis"])]
        if taken:
            raise PsdError(f"axis {taken[0]!r} already turns joint {index} about that axis")
    elif rotation_axis is not None:
        raise PsdError("--rotation-axis needs --joint (an abstract axis turns nothing)")
    psd["axes"].append(axis)
    written = doc.save(out)
    kind = f"joint {axis['joint']} ({scene.nodes[axis['joint']].name}) about {axis['rotation_axis']}" \
        if joint is not None else "abstract"
    return f"wrote {written}: axis {name!r} [{minimum:g}, {maximum:g}], {kind}"


def axis_remove(path, name: str, *, out=None) -> str:
    """``psd axis remove``: refused while an example's pose names the axis."""
    scene = _scene(path)
    doc = _open(path)
    psd = _psd(doc, scene, create=False)
    names = [a.get("name") for a in psd["axes"] if isinstance(a, dict)]
    if name not in names:
        raise PsdError(f"no axis {name!r}; the rig has {', '.join(map(str, names)) or 'none'}", file=str(path),
                       pointer="/extras/psd/axes")
    users = [e.get("name") for e in psd["examples"] if isinstance(e, dict) and name in (e.get("pose") or {})]
    if users:
        raise PsdError(f"axis {name!r} is used by example(s) {', '.join(map(str, users))}: remove them first",
                       file=str(path), pointer="/extras/psd/examples")
    psd["axes"] = [a for a in psd["axes"] if not (isinstance(a, dict) and a.get("name") == name)]
    return f"wrote {doc.save(out)}: axis {name!r} removed"


# ------------------------------------------------------------------------------------------------ targets
def _target_names(mesh: dict, count: int) -> list[str]:
    names = (mesh.get("extras") or {}).get("targetNames")
    if isinstance(names, list) and len(names) == count and all(isinstance(n, str) for n in names):
        return list(names)
    return [f"target_{k}" for k in range(count)]


def _weight_channels(doc, mesh_index: int):
    """(sampler dict, interpolation) of every animation channel animating the weights of a node of this mesh."""
    nodes = doc.doc.get("nodes", [])
    users = {i for i, n in enumerate(nodes) if isinstance(n, dict) and n.get("mesh") == mesh_index}
    seen: set[int] = set()  # two channels may share a sampler: grow it once
    for anim in doc.doc.get("animations", []):
        for ch in anim.get("channels", []):
            t = ch.get("target", {})
            if t.get("path") == "weights" and t.get("node") in users:
                sampler = anim["samplers"][ch["sampler"]]
                if id(sampler) in seen:
                    continue
                seen.add(id(sampler))
                yield sampler, sampler.get("interpolation", "LINEAR")


def add_target(doc, mesh_index: int, name: str, deltas: np.ndarray, normal_deltas: np.ndarray | None) -> int:
    """Append a morph target to every primitive of the mesh (its slice of ``deltas``, in file order); grow
    ``mesh.weights``, ``targetNames``, node weights and weight animations. Returns the target's index."""
    mesh = doc.doc["meshes"][mesh_index]
    prims = mesh["primitives"]
    count = len(prims[0].get("targets", []))
    names = _target_names(mesh, count)
    offset = 0
    for p in prims:
        v = doc.doc["accessors"][p["attributes"]["POSITION"]]["count"]
        target = {"POSITION": doc.append_accessor(np.asarray(deltas[offset:offset + v], np.float32),
                                                  name=f"{name} POSITION")}
        others = p.get("targets", [])
        if others and all("NORMAL" in t for t in others) and "NORMAL" in p["attributes"]:
            n = normal_deltas[offset:offset + v] if normal_deltas is not None else np.zeros((v, 3), np.float32)
            target["NORMAL"] = doc.append_accessor(np.asarray(n, np.float32), bounds=False, name=f"{name} NORMAL")
        p.setdefault("targets", []).append(target)
        offset += v
    if "weights" in mesh:
        mesh["weights"] = list(mesh["weights"]) + [0.0]
    mesh.setdefault("extras", {})["targetNames"] = names + [name]
    for node in doc.doc.get("nodes", []):
        if isinstance(node, dict) and node.get("mesh") == mesh_index and "weights" in node:
            node["weights"] = list(node["weights"]) + [0.0]
    for sampler, interp in _weight_channels(doc, mesh_index):
        values = doc.read_floats(sampler["output"]).reshape(-1, count)
        grown = np.concatenate([values, np.zeros((len(values), 1))], axis=1)
        doc.release(sampler["output"])
        sampler["output"] = doc.append_accessor(grown.reshape(-1, 1).astype(np.float32), target=None, bounds=False,
                                                name="morph weights")
    return count


def set_target(doc, mesh_index: int, index: int, deltas: np.ndarray, normal_deltas: np.ndarray | None) -> None:
    """Replace morph target ``index``'s deltas on every primitive: over its accessors' bytes where they are its
    own (as :func:`add_target` makes them), else in new accessors. Used when a live-linked sculpt is saved again,
    so the file does not grow with every save."""
    mesh = doc.doc["meshes"][mesh_index]
    offset = 0
    for p in mesh["primitives"]:
        v = doc.doc["accessors"][p["attributes"]["POSITION"]]["count"]
        target = p["targets"][index]
        d = np.asarray(deltas[offset:offset + v], np.float32)
        if not doc.overwrite_accessor(target["POSITION"], d):
            doc.release(target["POSITION"])
            target["POSITION"] = doc.append_accessor(d, name="target POSITION")
        if "NORMAL" in target:
            n = normal_deltas[offset:offset + v] if normal_deltas is not None else np.zeros((v, 3), np.float32)
            if not doc.overwrite_accessor(target["NORMAL"], n):
                doc.release(target["NORMAL"])
                target["NORMAL"] = doc.append_accessor(np.asarray(n, np.float32), bounds=False, name="target NORMAL")
        offset += v


def remove_target(doc, mesh_index: int, index: int) -> None:
    """Remove morph target ``index`` from every primitive and everything that counts targets."""
    mesh = doc.doc["meshes"][mesh_index]
    count = len(mesh["primitives"][0].get("targets", []))
    names = _target_names(mesh, count)
    for p in mesh["primitives"]:
        for accessor in p["targets"][index].values():
            doc.release(accessor)
        del p["targets"][index]
        if not p["targets"]:
            del p["targets"]
    if "weights" in mesh:
        mesh["weights"] = [w for k, w in enumerate(mesh["weights"]) if k != index]
    mesh.setdefault("extras", {})["targetNames"] = [n for k, n in enumerate(names) if k != index]
    for node in doc.doc.get("nodes", []):
        if isinstance(node, dict) and node.get("mesh") == mesh_index and "weights" in node:
            node["weights"] = [w for k, w in enumerate(node["weights"]) if k != index]
    for sampler, _ in _weight_channels(doc, mesh_index):
        values = np.delete(doc.read_floats(sampler["output"]).reshape(-1, count), index, axis=1)
        doc.release(sampler["output"])
        sampler["output"] = doc.append_accessor(values.reshape(-1, 1).astype(np.float32), target=None, bounds=False,
                                                name="morph weights")


# ------------------------------------------------------------------------------------------------ examples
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


def _derived_normals(rig, delta: np.ndarray) -> np.ndarray:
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
            raise PsdError(f"example {name!r} is at {_pose_text(there)}, not {_pose_text(full)}: remove it or pick "
                           "another name", file=str(path), pointer="/extras/psd/examples")
    sculpt = read_sculpt(sculpt_path, rig.vertex_count)
    delta, report = sculpt_to_delta(rig, full, sculpt, space)
    if report is not None and report.ill_conditioned and warn is not None:
        warn(report.describe())
    reach = float(np.sqrt(np.max(np.einsum("vi,vi->v", delta.astype(np.float64), delta), initial=0.0)))
    size = bbox_diagonal(rig.geometry.positions)
    if warn is not None and size > 0 and reach > SCULPT_REACH_WARN * size:
        warn(f"{sculpt_path}: the sculpt moves vertices up to {reach:.3g} ({reach / size:.2g}x the mesh's size) from "
             f"the mesh at {_pose_text(full)}: is it this mesh, in this vertex order, posed at this pose?")
    doc = _open(path)
    psd = _psd(doc, rig.scene, create=False)
    mesh_index = _mesh_index(doc, psd)
    if name in rig.example_names:
        target = int(next(e["target"] for e in psd["examples"] if isinstance(e, dict) and e.get("name") == name))
        set_target(doc, mesh_index, target, delta, _derived_normals(rig, delta))
    else:
        target = add_target(doc, mesh_index, name, delta, _derived_normals(rig, delta))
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
    return f"wrote {written}: example {name!r} (target {target}) at {_pose_text(full)}{err}"


def write_posed_obj(path, rig, positions: np.ndarray, mode: str) -> str:
    """``psd pose --obj`` and the viewer's "export posed mesh": the posed vertices in the mesh's order (never
    welded) with its triangles, to sculpt on and bring back with ``psd example add``."""
    from viewer.io.sculpts import write_obj

    write_obj(path, positions, rig.geometry.indices,
              comment=f"{rig.source} posed by psd ({mode}): {len(positions)} vertices in the mesh's order; sculpt "
                      "without welding or reordering, then psd example add")
    return f"wrote {path}: {len(positions)} vertices, {len(rig.geometry.indices)} triangles"


def _pose_text(pose: Mapping[str, float]) -> str:
    return " ".join(f"{k}={v:g}" for k, v in pose.items()) or "the default pose"


def example_remove(path, name: str, *, out=None) -> str:
    """``psd example remove``: its morph target goes too, and the later targets are renumbered."""
    scene = _scene(path)
    doc = _open(path)
    psd = _psd(doc, scene, create=False)
    found = [k for k, e in enumerate(psd["examples"]) if isinstance(e, dict) and e.get("name") == name]
    if not found:
        names = [e.get("name") for e in psd["examples"] if isinstance(e, dict)]
        raise PsdError(f"no example {name!r}; the rig has {', '.join(map(str, names)) or 'none'}", file=str(path),
                       pointer="/extras/psd/examples")
    example = psd["examples"].pop(found[0])
    target = int(example["target"])
    shared = [e.get("name") for e in psd["examples"] if e.get("target") == target]
    if not shared:  # another example using the same target keeps it
        remove_target(doc, _mesh_index(doc, psd), target)
        for e in psd["examples"]:
            if isinstance(e.get("target"), int) and e["target"] > target:
                e["target"] -= 1
    return f"wrote {doc.save(out)}: example {name!r} removed" + ("" if shared else f" with target {target}")


# ------------------------------------------------------------------------------------------------ mirroring
def mirror(path, *, plane: str = "x", maps: Sequence[tuple[str, str]] = (), out=None, warn: Warn | None = None) -> str:
    """``psd mirror``: for each example on one side, its mirror on the other (names through the map, joint axes
    through the plane, correctives through the vertex symmetry map)."""
    from viewer.core import skeleton, symmetry
    from viewer.io.rigs import load_rig

    if plane not in symmetry.PLANES:
        raise PsdError(f"--plane {plane!r}: expected x, y or z")
    pairs = tuple(maps) + symmetry.DEFAULT_MAP
    rig = load_rig(str(path))
    if rig.pose_space is None or not rig.pose_space.examples:
        raise PsdError("this rig has no examples to mirror", file=str(path), pointer="/extras/psd/examples")
    ps = rig.pose_space
    mapping, unmatched = symmetry.symmetry_map(rig.geometry.positions, plane)
    if unmatched and warn is not None:
        warn(f"{unmatched} of {rig.vertex_count} vertices have no mirror vertex within "
             f"{symmetry.MATCH_TOLERANCE:g} of the bounding-box diagonal; their mirrored deltas are zero")
    scene = rig.scene
    world = skeleton.world_matrices(scene, skeleton.local_matrices(scene))
    doc = _open(path)
    psd = _psd(doc, scene, create=False)
    mesh_index = _mesh_index(doc, psd)
    axis_names = [a.name for a in ps.axes]
    added, skipped, own = [], [], []
    taken = {x.name: ps.complete(dict(x.pose)) for x in ps.examples}  # example poses, to find existing mirrors

    def mirrored_value(a_name: str, v: float) -> tuple[float | None, str]:
        """The value of an axis that mirrors onto itself (no side in its name): an abstract axis keeps it; a joint
        axis on a joint of the plane (a spine) keeps it when the reflected rotation axis is the same and negates it
        when it is opposite (a twist); otherwise there is no mirrored value (None, why)."""
        src = ps.axis(a_name)
        if src.joint is None:
            return v, ""
        if symmetry.mirror_name(scene.nodes[src.joint].name or "", pairs) != (scene.nodes[src.joint].name or ""):
            return None, (f"axis {a_name!r} turns a sided joint ({scene.nodes[src.joint].name}) but has no side in its "
                          "name: rename it (e.g. knee_L) so that its mirror axis can be named")
        a_world = world[src.joint][:3, :3] @ np.asarray(src.rotation_axis, np.float64)
        a_world = a_world / np.linalg.norm(a_world)
        cos = float(a_world @ symmetry.reflect_axial(a_world, plane))
        if cos > 1 - 1e-6:
            return v, ""
        if cos < -1 + 1e-6:
            if src.min <= -v <= src.max:
                return -v, ""
            return None, (f"its mirror is {a_name}={-v:g} (the {plane} plane reverses the rotation of "
                          f"{scene.nodes[src.joint].name}), outside the axis range [{src.min:g}, {src.max:g}]")
        return None, (f"axis {a_name!r} turns {scene.nodes[src.joint].name} about an axis that the {plane} plane "
                      "maps onto neither itself nor its opposite")

    for e in ps.examples:
        new_name = symmetry.mirror_name(e.name, pairs)
        new_pose, why = {}, ""
        for a, v in e.pose.items():
            mirrored_axis = symmetry.mirror_name(a, pairs)
            value, why_not = (v, "") if mirrored_axis != a else mirrored_value(a, v)
            if value is None:
                why = why_not
                break
            new_pose[mirrored_axis] = value
        if why:
            if warn is not None:
                warn(f"example {e.name!r} not mirrored: {why}")
            continue
        if new_name == e.name and new_pose == dict(e.pose):
            own.append(e.name)  # its pose maps onto itself (an abstract expression, a spine bend)
            continue
        if new_pose == dict(e.pose):
            if warn is not None:
                warn(f"example {e.name!r}: its mirror {new_name!r} would sit at the same pose ({_pose_text(new_pose)}): "
                     "none of its axes has a mirrored name (e.g. smile_L / smile_R); not mirrored")
            continue
        if new_name == e.name:  # no side in the name: a suffix marks the mirror (and mirroring back removes it)
            new_name = e.name[:-len(MIRRORED)] if e.name.endswith(MIRRORED) and len(e.name) > len(MIRRORED) \
                else e.name + MIRRORED
        if new_name in rig.example_names or any(x.get("name") == new_name for x in psd["examples"]):
            skipped.append(new_name)
            continue
        if all(a in ps.axis_names for a in new_pose):
            full = ps.complete(new_pose)
            there = next((n for n, p in taken.items() if p == full), None)
            if there is not None:  # e.g. the mirror of twist=+90 on a centre joint is the twist=-90 example
                skipped.append(f"{new_name} (= {there}, at its pose)")
                continue
            taken[new_name] = full
        for a_name in new_pose:
            if a_name in axis_names:
                continue
            src = ps.axis(next(k for k in e.pose if symmetry.mirror_name(k, pairs) == a_name))
            axis = {"name": a_name, "min": src.min, "max": src.max, "default": src.default}
            if src.joint is not None:
                joint_name = symmetry.mirror_name(scene.nodes[src.joint].name or "", pairs)
                other = _joint_index(scene, joint_name)
                a_world = world[src.joint][:3, :3] @ np.asarray(src.rotation_axis, np.float64)
                a_local = np.linalg.solve(world[other][:3, :3], symmetry.reflect_axial(a_world, plane))
                axis.update(joint=other, rotation_axis=[float(x) for x in a_local / np.linalg.norm(a_local)])
            psd["axes"].append(axis)
            axis_names.append(a_name)
        delta = symmetry.mirror_deltas(rig.geometry.targets[e.target], mapping, plane).astype(np.float32)
        target = add_target(doc, mesh_index, new_name, delta, _derived_normals(rig, delta))
        psd["examples"].append({"name": new_name, "target": target, "pose": new_pose})
        added.append(new_name)
    own_note = f"; its own mirror (the pose maps onto itself): {', '.join(own)}" if own else ""
    if not added:
        return "nothing to mirror" + (f" (mirrors exist already: {', '.join(skipped)})" if skipped else "") + own_note

    def check(probe: Path) -> None:
        load_rig(str(probe)).solved

    written = doc.save(out, check=check)
    return f"wrote {written}: mirrored {', '.join(added)}" + (f"; kept existing {', '.join(skipped)}" if skipped
                                                              else "") + own_note


# ------------------------------------------------------------------------------------------------ tuning
def tune_text(path, *, kernels=None, write: bool = False, out=None) -> str:
    """``psd tune``: the leave-one-out table per kernel, the per-example errors, the best setting (``--write``
    stores it)."""
    from viewer.core.solve import basis_examples, example_gram
    from viewer.core.tuning import SMOOTHINGS, tune
    from viewer.io.rigs import load_rig

    rig = load_rig(str(path))
    if rig.pose_space is None or not rig.pose_space.examples:
        raise PsdError("this rig has no examples to tune", file=str(path), pointer="/extras/psd/examples")
    centers, names, targets = basis_examples(rig.pose_space)
    gram, m = example_gram(rig.geometry, targets)
    lo, hi = rig.pose_space.box()
    result = tune(centers, names, gram, m, kernels=kernels,
                  box=(np.minimum(lo, centers.min(axis=0)), np.maximum(hi, centers.max(axis=0))))
    lines = [f"leave-one-out RMS error (scene units, every vertex coordinate) of {len(names)} examples "
             f"(with the default pose); columns: smoothing; condition number at smoothing 0 in brackets"]
    for kernel in dict.fromkeys(r.kernel for r in result.rows):
        rows = [r for r in result.rows if r.kernel == kernel]
        lines.append(f"{kernel} (polynomial {rows[0].polynomial}):")
        lines.append("  sigma      " + "".join(f"{s:>12g}" for s in SMOOTHINGS))
        for sigma in dict.fromkeys(r.sigma for r in rows):
            cells = [r for r in rows if r.sigma == sigma]
            text = "".join(f"{'refused' if c.refused else ('-' if not np.isfinite(c.loo_rms) else f'{c.loo_rms:.4g}'):>12}"
                           for c in cells)
            cond = cells[0].condition
            label = "-" if sigma is None else f"{sigma:.4g}"
            lines.append(f"  {label:<10} {text}   ({cond:.2g})" if np.isfinite(cond) else f"  {label:<10} {text}")
    if result.best is None:
        lines.append("no setting gives a defined leave-one-out error")
        return "\n".join(lines)
    b = result.best
    lines.append(f"predicting zero (no interpolation): LOO RMS {result.zero_rms:.4g}")
    setting = (f"kernel {b.kernel}, sigma {f'{b.sigma:.4g}' if b.sigma is not None else '-'}, smoothing "
               f"{b.smoothing:g}, polynomial {b.polynomial}")
    lines.append(f"lowest: {setting}: LOO RMS {b.loo_rms:.4g} (condition {b.condition:.3g})")
    lines.append("per example at that setting (the error of predicting it from the others), worst first:")
    lines += [f"  {n}: {e:.4g}" for n, e in result.per_example]
    if not result.informative:
        lines.append("no setting predicts a left-out example clearly better than zero: the examples do not predict "
                     "one another (too few, or independent shapes), so leave-one-out cannot choose a setting; keep "
                     "the current one" + (" (nothing written)" if write else ""))
        return "\n".join(lines)
    lines.append(f"best: {setting}")
    if write:
        doc = _open(path)
        psd = _psd(doc, rig.scene, create=False)
        solver = dict(psd.get("solver") or {})
        solver.update(method="rbf", kernel=b.kernel, smoothing=b.smoothing, polynomial=b.polynomial)
        if b.sigma is not None:
            solver["sigma"] = b.sigma
        psd["solver"] = solver
        lines.append(f"wrote {doc.save(out, check=lambda probe: load_rig(str(probe)).solved)}: extras.psd.solver")
    return "\n".join(lines)
