"""The lossless glTF document an edit changes, and what every edit shares: reading the scene, finding a node by
name or index, the ``extras.psd`` object, and the morph targets of the deformed mesh (added, replaced, removed with
everything that counts them: ``mesh.weights``, ``targetNames``, node weights, weight animations)."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from viewer.errors import PsdError

Warn = Callable[[str], None]


def read_scene(path):
    from viewer.io.gltf import load_scene

    return load_scene(str(path))


def node_index(scene, joint, mesh: bool = False) -> int:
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



def open_document(path):
    from viewer.io.gltf_document import GltfDocument

    return GltfDocument(path)


def pose_space_json(doc, scene, *, create: bool, mesh=None) -> dict:
    from viewer.io.rig_format import default_mesh_node

    extras = doc.doc.setdefault("extras", {})
    if not isinstance(extras, dict):
        raise PsdError("the root 'extras' is not an object", file=str(doc.path), pointer="/extras")
    psd = extras.get("psd")
    if psd is None:
        if not create:
            raise PsdError("this file has no pose space (extras.psd): add an axis first (psd axis add)",
                           file=str(doc.path), pointer="/extras/psd")
        node = default_mesh_node(scene) if mesh is None else node_index(scene, mesh, mesh=True)
        if node is None:
            raise PsdError("this file has no mesh node to deform", file=str(doc.path), pointer="/nodes")
        if scene.nodes[node].mesh is None:
            names = ", ".join(f"{i} {scene.nodes[i].name or ''}".strip() for i in scene.mesh_nodes()[:20])
            raise PsdError(f"--mesh {mesh}: node {node} has no mesh; the mesh nodes are {names}", file=str(doc.path),
                           pointer=f"/nodes/{node}")
        psd = extras["psd"] = {"version": 1, "mesh_node": node, "axes": [], "examples": [],
                               "solver": {"method": "rbf", "kernel": "gaussian", "sigma": 0.35, "smoothing": 0.0,
                                          "polynomial": -1, "weighted": False}}
    elif mesh is not None and node_index(scene, mesh, mesh=True) != psd.get("mesh_node"):
        raise PsdError(f"--mesh {mesh}: the pose space deforms node {psd.get('mesh_node')} already (--mesh chooses it "
                       "only when the first axis makes the file a rig)", file=str(doc.path),
                       pointer="/extras/psd/mesh_node")
    psd.setdefault("axes", [])
    psd.setdefault("examples", [])
    return psd


def deformed_mesh(doc, psd) -> int:
    node = psd.get("mesh_node")
    nodes = doc.doc.get("nodes", [])
    if not isinstance(node, int) or not 0 <= node < len(nodes) or "mesh" not in nodes[node]:
        raise PsdError(f"extras.psd.mesh_node {node!r} is not a mesh node", file=str(doc.path),
                       pointer="/extras/psd/mesh_node")
    return int(nodes[node]["mesh"])



def target_names(mesh: dict, count: int) -> list[str]:
    names = (mesh.get("extras") or {}).get("targetNames")
    if isinstance(names, list) and len(names) == count and all(isinstance(n, str) for n in names):
        return list(names)
    return [f"target_{k}" for k in range(count)]


def weight_channels(doc, mesh_index: int):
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
    names = target_names(mesh, count)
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
    for sampler, interp in weight_channels(doc, mesh_index):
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
    names = target_names(mesh, count)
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
    for sampler, _ in weight_channels(doc, mesh_index):
        values = np.delete(doc.read_floats(sampler["output"]).reshape(-1, count), index, axis=1)
        doc.release(sampler["output"])
        sampler["output"] = doc.append_accessor(values.reshape(-1, 1).astype(np.float32), target=None, bounds=False,
                                                name="morph weights")



def pose_text(pose: Mapping[str, float]) -> str:
    return " ".join(f"{k}={v:g}" for k, v in pose.items()) or "the default pose"

