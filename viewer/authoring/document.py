"""The lossless glTF document an edit changes, and what every edit shares: reading the scene, finding a node by
name or index, the ``extras.psd`` object, and the morph targets of the deformed mesh (added, replaced, removed with
everything that counts them: ``mesh.weights``, ``targetNames``, node weights, weight animations)."""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from pathlib import Path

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


#: A new pose space's solver (what ``psd axis add`` writes when it makes a plain glTF a rig).
NEW_SOLVER = {"method": "rbf", "kernel": "gaussian", "sigma": 0.35, "smoothing": 0.0, "polynomial": -1,
              "weighted": False}


class PoseSpaceJson:
    """The ``extras.psd`` object of a document, in either layout of the rig format, for edits.

    Version 1 is one driver on one mesh (``axes``, ``examples``, ``solver``, ``mesh_node``); version 2 has
    ``drivers`` and ``meshes`` (docs/rig-format.md). Edits see drivers either way (:meth:`drivers`: version 1's one
    driver is a view of the top-level lists, so edits write through) and the file stays version 1 until an edit needs
    version 2 (:meth:`upgrade`: a second driver or mesh, a swing axis, a helper joint).
    """

    def __init__(self, doc, psd: dict):
        self.doc = doc
        self.psd = psd

    @property
    def file(self) -> str:
        return str(self.doc.path)

    @property
    def version(self) -> int:
        return 2 if ("drivers" in self.psd or "meshes" in self.psd) else 1

    # ------------------------------------------------------------------ structure
    def drivers(self) -> list[dict]:
        """Every driver as ``{"name", "axes", "examples", "solver"}`` dicts (version 1: one, over the top level)."""
        if self.version == 1:
            self.psd.setdefault("axes", [])
            self.psd.setdefault("examples", [])
            if getattr(self, "_v1", None) is None:
                self._v1 = _V1Driver(self.psd)  # one view, so that drivers compare by identity
            return [self._v1]
        return self.psd.setdefault("drivers", [])

    def meshes(self) -> list[int]:
        """The deformed mesh nodes (version 1: ``[mesh_node]``)."""
        if self.version == 1:
            return [int(self.psd["mesh_node"])]
        return [int(m["node"]) for m in self.psd.get("meshes", [])]

    def mesh_of(self, m: int) -> int:
        """The glTF mesh index of deformed mesh ``m``."""
        node = self.meshes()[m]
        return int(self.doc.doc["nodes"][node]["mesh"])

    def upgrade(self) -> None:
        """Rewrite a version-1 object as version 2, in place (same driver, axes, examples and solver; names beside
        node indices)."""
        if self.version == 2:
            return
        old = self.psd
        node = int(old["mesh_node"])
        driver = {"name": self._v1_driver_name(), "axes": old.get("axes", []),
                  "examples": [_v2_example(e) for e in old.get("examples", [])],
                  "solver": old.get("solver", dict(NEW_SOLVER))}
        new = {"version": 2, "meshes": [self._node_entry(node)], "drivers": [driver]}
        for key in ("generator", "description"):
            if key in old:
                new[key] = old[key]
        old.clear()
        old.update(new)
        self._v1 = None
        for d in self.drivers():
            for axis in d["axes"]:
                self.name_joint(axis)

    def _v1_driver_name(self) -> str:
        """Version 1's driver, named when the file becomes version 2: after its joint when its axes turn one, else
        ``abstract`` when none turns a joint, else ``pose``."""
        joints = {a.get("joint") for a in self.psd.get("axes", []) if isinstance(a, dict)}
        if len(joints) == 1 and None not in joints:
            name = self.doc.doc["nodes"][int(next(iter(joints)))].get("name")
            if isinstance(name, str) and name:
                return name
        return "abstract" if joints == {None} else "pose"

    def _node_entry(self, node: int) -> dict:
        name = self.doc.doc["nodes"][node].get("name")
        return {"node": node, "name": name} if isinstance(name, str) and name else {"node": node}

    def name_joint(self, entry: dict) -> None:
        """Write the node's name beside a joint index (version 2 finds the node again by it)."""
        joint = entry.get("joint")
        if isinstance(joint, int):
            name = self.doc.doc["nodes"][joint].get("name")
            if isinstance(name, str) and name:
                entry["joint_name"] = name

    def add_mesh(self, node: int) -> int:
        """Deformed mesh index of ``node``, added to ``meshes`` when new (upgrading to version 2)."""
        if node in self.meshes():
            return self.meshes().index(node)
        self.upgrade()
        self.psd["meshes"].append(self._node_entry(node))
        return len(self.psd["meshes"]) - 1

    def resolve_nodes(self, pose_space) -> None:
        """Write the node indices the loader found (``pose_space``, by the names beside stale indices: a file whose
        nodes were renumbered, or an index that is no index at all) over the JSON's, so that edits index the
        document's nodes as psd reads them. Version 2 only (version 1 has no names to find nodes by)."""
        if self.version != 2 or pose_space is None:
            return
        entries = [m for m in self.psd.get("meshes", []) if isinstance(m, dict)]
        if len(entries) == len(pose_space.meshes):
            for entry, node in zip(entries, pose_space.meshes):
                entry["node"] = int(node)
        for d in self.drivers():
            for a in d.get("axes", []):
                if isinstance(a, dict) and "joint" in a or isinstance(a, dict) and "joint_name" in a:
                    joint = pose_space.axis(a.get("name")).joint
                    if joint is not None:
                        a["joint"] = int(joint)
            for e in d.get("examples", []):
                if not isinstance(e, dict) or not isinstance(e.get("helpers"), list):
                    continue
                loaded = next((x for x in pose_space.examples if x.name == e.get("name")), None)
                if loaded is not None and len(loaded.helpers) == len(e["helpers"]):
                    for entry, helper in zip(e["helpers"], loaded.helpers):
                        if isinstance(entry, dict):
                            entry["joint"] = int(helper.joint)

    # ------------------------------------------------------------------ lookups
    def axis(self, name: str) -> tuple[dict, dict]:
        """``(driver, axis)`` of axis ``name``."""
        for d in self.drivers():
            for a in d["axes"]:
                if isinstance(a, dict) and a.get("name") == name:
                    return d, a
        raise PsdError(f"no axis {name!r}; the rig has {', '.join(self.axis_names()) or 'none'}", file=self.file,
                       pointer="/extras/psd")

    def axis_names(self) -> list[str]:
        return [a.get("name") for d in self.drivers() for a in d["axes"] if isinstance(a, dict)]

    def example(self, name: str) -> tuple[dict, dict] | None:
        """``(driver, example)`` of example ``name``, or None."""
        for d in self.drivers():
            for e in d["examples"]:
                if isinstance(e, dict) and e.get("name") == name:
                    return d, e
        return None

    def example_names(self) -> list[str]:
        return [e.get("name") for d in self.drivers() for e in d["examples"] if isinstance(e, dict)]

    def driver(self, name: str) -> dict | None:
        return next((d for d in self.drivers() if d.get("name") == name), None)

    def existing_driver(self, name: str) -> dict:
        """Driver ``name``, else the refusal listing the rig's drivers."""
        found = self.driver(name)
        if found is None:
            raise PsdError(f"no driver {name!r}; the rig has {', '.join(d.get('name') for d in self.drivers())}",
                           file=self.file, pointer="/extras/psd")
        return found

    def existing_example(self, name: str) -> tuple[dict, dict]:
        """``(driver, example)`` of example ``name``, else the refusal listing the rig's examples."""
        found = self.example(name)
        if found is None:
            raise PsdError(f"no example {name!r}; the rig has {', '.join(map(str, self.example_names())) or 'none'}",
                           file=self.file, pointer="/extras/psd")
        return found

    def new_driver(self, name: str, solver: dict | None = None) -> dict:
        """A new, empty driver ``name`` (upgrading to version 2), with the first driver's solver by default."""
        self.upgrade()
        first = self.drivers()[0]["solver"] if self.drivers() else NEW_SOLVER
        driver = {"name": name, "axes": [], "examples": [], "solver": dict(solver or first)}
        self.drivers().append(driver)
        return driver

    # ------------------------------------------------------------------ an example's targets
    def targets(self, example: dict) -> list[tuple[int, int]]:
        """``[(deformed mesh index, morph target index)]`` of an example."""
        if self.version == 1:
            return [(0, int(example["target"]))]
        return [(int(t.get("mesh", 0)), int(t["target"])) for t in example.get("targets", [])]

    def set_targets(self, example: dict, targets: list[tuple[int, int]]) -> None:
        if self.version == 1 and len(targets) == 1 and targets[0][0] == 0:
            example["target"] = int(targets[0][1])
            return
        self.upgrade()
        example.pop("target", None)
        example["targets"] = [{"mesh": int(m), "target": int(t)} for m, t in targets]

    def renumber_after_removal(self, m: int, removed: int) -> None:
        """Every example's target on deformed mesh ``m`` above ``removed`` moves down one."""
        for d in self.drivers():
            for e in d["examples"]:
                if isinstance(e, dict):
                    self.set_targets(e, [(mm, t - 1 if mm == m and t > removed else t)
                                         for mm, t in self.targets(e)])


class _V1Driver(dict):
    """Version 1's one driver, a view over the top-level ``axes``, ``examples`` and ``solver`` of ``psd``."""

    def __init__(self, psd: dict):
        super().__init__(name="pose")
        self.psd = psd

    def __getitem__(self, key):
        if key in ("axes", "examples"):
            return self.psd.setdefault(key, [])
        if key == "solver":
            return self.psd.setdefault("solver", {})
        return super().__getitem__(key)

    def __setitem__(self, key, value):
        if key in ("axes", "examples", "solver"):
            self.psd[key] = value
        else:
            super().__setitem__(key, value)

    def get(self, key, default=None):
        if key in ("axes", "examples", "solver"):
            return self.psd.get(key, default)
        return super().get(key, default)


def _as_list(value) -> list:
    """``--mesh`` given once (a name or index), several times (a list), or not at all."""
    if value is None:
        return []
    return list(value) if isinstance(value, (list, tuple)) else [value]


def _v2_example(e: dict) -> dict:
    out = {k: v for k, v in e.items() if k != "target"}
    if isinstance(e, dict) and "target" in e:
        out["targets"] = [{"mesh": 0, "target": e["target"]}]
    return out


class RigEdit:
    """One edit of a rig file: the file as psd reads it (a refused file is refused here, with its own error), its
    lossless document, and its pose space JSON (:class:`PoseSpaceJson`).

    Parameters
    ----------
    path : the file (a bundled rig's name too: read-only, so only with ``out``)
    out : where the edit will be written (None: over ``path``)
    create : a plain glTF becomes a rig (``mesh``: the deformed mesh node, by name or index)
    require : what the edit needs to find: ``"axes"``, ``"examples"`` (a message saying how to get them otherwise)
    """

    def __init__(self, path, *, out=None, create: bool = False, mesh=None, require: str | None = None):
        from viewer import paths
        from viewer.io.rigs import rig_from_scene

        if paths.is_bundled_name(str(path)):
            if out is None:
                raise PsdError(f"{path!r} is a bundled rig and read-only: write the edited rig elsewhere with "
                               f"-o OUT.glb (psd ... {path} ... -o my_{path}.glb)", file=str(paths.bundled_rig(path)))
            path = paths.bundled_rig(str(path))
        self.path = path
        self.out = out
        # The document first: its save refuses a file that changed since it was read, so it must have read it no
        # later than the scene the edit is computed from. A broken file still gets the loader's error, as psd
        # info gives it.
        try:
            self.doc = open_document(path)
        except PsdError:
            read_scene(path)
            raise
        self.scene = read_scene(path)
        self.rig = rig_from_scene(self.scene) if "psd" in self.scene.extras or self.scene.scene_extras.get("psd") \
            else None
        extras = self.doc.doc.setdefault("extras", {})
        if not isinstance(extras, dict):
            raise PsdError("the root 'extras' is not an object", file=str(path), pointer="/extras")
        psd = extras.get("psd")
        if psd is None and self.scene.scene_extras.get("psd") is not None:
            psd = extras["psd"] = self.scene.scene_extras["psd"]  # read there (Blender): written at the root too
        if psd is None:
            if not create:
                raise PsdError("this file has no pose space (extras.psd): add an axis first (psd axis add)",
                               file=str(path), pointer="/extras/psd")
            psd = extras["psd"] = self._new_pose_space(mesh)
        elif mesh:
            have = PoseSpaceJson(self.doc, psd).meshes()
            wanted = [node_index(self.scene, m, mesh=True) for m in _as_list(mesh)]
            if sorted(wanted) != sorted(have):
                raise PsdError(f"--mesh {' '.join(map(str, _as_list(mesh)))}: the pose space deforms node(s) "
                               f"{', '.join(map(str, have))} already (--mesh chooses the meshes only when the first "
                               "axis makes the file a rig)", file=str(path), pointer="/extras/psd")
        self.json = PoseSpaceJson(self.doc, psd)
        if self.rig is not None:
            self.json.resolve_nodes(self.rig.pose_space)
        if require == "axes" and not self.json.axis_names():
            raise PsdError("this file has no pose-space axes: add one first (psd axis add)", file=str(path),
                           pointer="/extras/psd")
        if require == "examples" and not self.json.example_names():
            raise PsdError("this rig has no examples", file=str(path), pointer="/extras/psd")

    def _new_pose_space(self, mesh) -> dict:
        """The pose space a first axis makes: on the ``mesh`` nodes (names or indices), else on every mesh node the
        scene draws (a character of several meshes: version 2), else on the first skinned or morphed one."""
        from viewer.core.scene_mesh import reachable_mesh_nodes
        from viewer.io.rig_format import default_mesh_node

        scene = self.scene
        if mesh:
            nodes = [node_index(scene, m, mesh=True) for m in _as_list(mesh)]
        else:
            nodes = reachable_mesh_nodes(scene) or ([default_mesh_node(scene)] if default_mesh_node(scene) is not None
                                                   else [])
        if not nodes:
            raise PsdError("this file has no mesh node to deform", file=str(self.path), pointer="/nodes")
        for node, given in zip(nodes, _as_list(mesh) or nodes):
            if scene.nodes[node].mesh is None:
                names = ", ".join(f"{i} {scene.nodes[i].name or ''}".strip() for i in scene.mesh_nodes()[:20])
                raise PsdError(f"--mesh {given}: node {node} has no mesh; the mesh nodes are {names}",
                               file=str(self.path), pointer=f"/nodes/{node}")
        if len(set(nodes)) != len(nodes):
            raise PsdError(f"--mesh names node(s) twice ({', '.join(map(str, nodes))}); expected each mesh once")
        if len(nodes) == 1:
            return {"version": 1, "mesh_node": nodes[0], "axes": [], "examples": [], "solver": dict(NEW_SOLVER)}
        json = PoseSpaceJson(self.doc, {})
        return {"version": 2, "meshes": [json._node_entry(n) for n in nodes],
                "drivers": [{"name": "pose", "axes": [], "examples": [], "solver": dict(NEW_SOLVER)}]}

    def require_solvable(self, why: str) -> None:
        """Refuse an edit of a rig that does not solve as it is (``psd info`` refuses it) when the edit cannot mend
        it (mirror copies examples; tune found no setting to store): its own error, and ``why``."""
        if self.rig is None or self.rig.pose_space is None:
            return
        try:
            self.rig.solved
        except PsdError as e:
            raise PsdError(f"{e.message}; {why}", file=e.file or str(self.path), pointer=e.pointer,
                           field=e.field) from None

    def save(self, check: Callable | None = None) -> Path:
        """Write the edit (atomically, after the probe: the written file loads as a rig and every driver solves;
        ``check(rig)`` may ask more) and return where. A file psd would refuse is never written: the refusal says
        what in it is wrong."""
        from viewer.io.rigs import load_rig

        self.write_scene_copy()

        def probe(path) -> None:
            try:
                rig = load_rig(str(path))
                if rig.pose_space is not None:
                    rig.solved
                if check is not None:
                    check(rig)
            except PsdError as e:
                raise PsdError(f"the edit would write a rig psd refuses: {e.message}", pointer=e.pointer,
                               field=e.field) from None

        return self.doc.save(self.out, check=probe)

    def write_scene_copy(self) -> None:
        """The pose space is written to the default scene's extras too, so that it survives Blender, which keeps
        scene extras and drops the root's (docs/rig-format.md). The copy is version 2 whatever the root's version:
        Blender renumbers the nodes, and version 2 finds them again by the names beside the indices (a version-1
        root stays as it is; the loader reads the root first)."""
        scenes = self.doc.doc.get("scenes")
        index = self.doc.doc.get("scene", 0)
        if isinstance(scenes, list) and isinstance(index, int) and 0 <= index < len(scenes) \
                and isinstance(scenes[index], dict):
            extras = scenes[index].setdefault("extras", {})
            if isinstance(extras, dict):
                if self.json.version == 2:
                    extras["psd"] = self.json.psd
                else:
                    upgraded = PoseSpaceJson(self.doc, copy.deepcopy(self.json.psd))
                    upgraded.upgrade()
                    extras["psd"] = upgraded.psd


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
        if index >= len(p.get("targets", [])):
            continue  # a primitive without this target (the loader accepts it): nothing of it to remove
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

