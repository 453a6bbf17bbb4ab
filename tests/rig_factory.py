"""Small synthetic rigs written through the real file format, for tests.

``write_chain_rig`` writes a GLB: a strip of vertices along +X skinned to a three-joint chain
(root → mid → tip), morph targets as correctives, and an ``extras.psd`` pose space with two joint axes
(``bend`` about the mid joint's z, ``twist`` about the tip joint's x) and one abstract axis (``tension``).
"""

from __future__ import annotations

import numpy as np

from viewer.io.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder

AXES = [
    {"name": "bend", "min": 0.0, "max": 120.0, "default": 0.0, "joint": 2, "rotation_axis": [0, 0, 1]},
    {"name": "twist", "min": -90.0, "max": 90.0, "default": 0.0, "joint": 3, "rotation_axis": [1, 0, 0]},
    {"name": "tension", "min": -1.0, "max": 1.0, "default": 0.0},
]


def chain_mesh(n_along: int = 12, n_around: int = 6, length: float = 2.0, radius: float = 0.2):
    """A tube along +X: positions (V, 3), triangles (T, 3), and smooth 3-joint skin weights."""
    xs = np.linspace(0.0, length, n_along)
    angles = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    x, a = np.meshgrid(xs, angles, indexing="ij")
    positions = np.stack([x, radius * np.cos(a), radius * np.sin(a)], axis=-1).reshape(-1, 3).astype(np.float32)
    tris = []
    for i in range(n_along - 1):
        for j in range(n_around):
            p0 = i * n_around + j
            p1 = i * n_around + (j + 1) % n_around
            p2 = p0 + n_around
            p3 = p1 + n_around
            tris += [(p0, p2, p1), (p1, p2, p3)]
    indices = np.asarray(tris, dtype=np.uint32)
    t = positions[:, 0] / length  # 0..1 along
    w_root = np.clip(1.0 - 3.0 * t, 0.0, 1.0)
    w_tip = np.clip(3.0 * t - 2.0, 0.0, 1.0)
    w_mid = 1.0 - w_root - w_tip
    weights = np.stack([w_root, w_mid, w_tip, np.zeros_like(t)], axis=-1).astype(np.float32)
    joints = np.tile(np.array([0, 1, 2, 0], np.uint16), (len(positions), 1))
    return positions, indices, joints, weights


def write_chain_rig(path, *, examples=None, solver=None, targets=None, seed: int = 0, n_along: int = 12,
                    n_around: int = 6, axes=None, extra_psd: dict | None = None, replace_psd: dict | None = None,
                    rotation_animation: tuple[int, np.ndarray, np.ndarray] | None = None) -> dict:
    """Write the chain rig to ``path``; returns the ``extras.psd`` dict written.

    ``examples`` is a list of ``(name, pose dict)``; ``targets`` an optional ``(n_examples, V, 3)`` array of deltas
    (default: smooth random deltas from ``seed``). ``rotation_animation`` is ``(node, times (K,), quats (K, 4))``:
    one LINEAR rotation channel, written as animation 0. ``replace_psd`` is written as ``extras.psd`` verbatim
    instead of the generated one (to test files that omit fields).
    """
    rng = np.random.default_rng(seed)
    positions, indices, joints, weights = chain_mesh(n_along, n_around)
    if examples is None:
        examples = [("bend_60", {"bend": 60.0}), ("bend_120", {"bend": 120.0}), ("twist_90", {"twist": 90.0}),
                    ("tense", {"tension": 1.0})]
    if targets is None:
        freq = rng.normal(size=(len(examples), 1, 3))
        phase = rng.uniform(0, 2 * np.pi, size=(len(examples), 1, 3))
        targets = (0.05 * np.sin(positions[None, :, :1] * freq * 3 + phase)).astype(np.float32)
    b = GltfBuilder(generator="psd-viewer tests")
    pos = b.add_accessor(positions, target=ARRAY_BUFFER)
    idx = b.add_accessor(indices.reshape(-1), target=ELEMENT_ARRAY_BUFFER)
    jnt = b.add_accessor(joints, target=ARRAY_BUFFER)
    wgt = b.add_accessor(weights, target=ARRAY_BUFFER)
    tgt = [b.add_accessor(np.asarray(t, np.float32), target=ARRAY_BUFFER) for t in targets]
    length = float(positions[:, 0].max())
    ibm = np.tile(np.eye(4), (3, 1, 1))
    for j, x in enumerate([0.0, length / 2, length]):
        ibm[j, 0, 3] = -x
    ibm_acc = b.add_accessor(ibm, matrix=True)
    b.json["nodes"] = [
        {"name": "mesh", "mesh": 0, "skin": 0},
        {"name": "root", "children": [2]},
        {"name": "mid", "translation": [length / 2, 0, 0], "children": [3]},
        {"name": "tip", "translation": [length / 2, 0, 0]},
        {"name": "rig", "children": [0, 1]},
    ]
    b.json["skins"] = [{"joints": [1, 2, 3], "inverseBindMatrices": ibm_acc, "skeleton": 1}]
    b.json["meshes"] = [{
        "name": "chain",
        "primitives": [{"attributes": {"POSITION": pos, "JOINTS_0": jnt, "WEIGHTS_0": wgt}, "indices": idx,
                        "targets": [{"POSITION": t} for t in tgt]}],
        "weights": [0.0] * len(tgt),
        "extras": {"targetNames": [name for name, _ in examples]},
    }]
    if rotation_animation is not None:
        node, times, quats = rotation_animation
        t_acc = b.add_accessor(np.asarray(times, np.float32).reshape(-1), bounds=True)
        q_acc = b.add_accessor(np.asarray(quats, np.float32))
        b.json["animations"] = [{"name": "rotate", "samplers": [{"input": t_acc, "output": q_acc}],
                                 "channels": [{"sampler": 0, "target": {"node": node, "path": "rotation"}}]}]
    b.json["scenes"] = [{"nodes": [4]}]
    b.json["scene"] = 0
    psd = {
        "version": 1,
        "mesh_node": 0,
        "axes": axes if axes is not None else AXES,
        "examples": [{"name": name, "target": k, "pose": pose} for k, (name, pose) in enumerate(examples)],
        "solver": solver or {"method": "rbf", "kernel": "gaussian", "sigma": 0.5, "smoothing": 0.0,
                             "polynomial": -1, "weighted": False},
    }
    if extra_psd:
        psd.update(extra_psd)
    if replace_psd is not None:
        psd = replace_psd
    b.json["extras"] = {"psd": psd}
    b.write(path)
    return psd


def flat_pose_space(doc: dict) -> dict:
    """A file's ``extras.psd`` in either layout of the rig format read flat, as tests check it: every driver's
    ``axes`` and ``examples`` (each example with ``target`` when it has one target on the first mesh, and
    ``targets`` as ``[(mesh, target)]``), ``mesh_node`` (the first deformed mesh), ``solver`` (the first driver's),
    ``drivers`` (their names) and ``version``. Written from docs/rig-format.md, not from the parser."""
    psd = doc["extras"]["psd"]
    if "drivers" not in psd and "meshes" not in psd:
        examples = [dict(e, targets=[(0, e["target"])]) for e in psd.get("examples", [])]
        return {"version": 1, "axes": psd.get("axes", []), "examples": examples, "mesh_node": psd.get("mesh_node"),
                "solver": psd.get("solver", {}), "drivers": ["pose"], "driver_of": {}}
    axes, examples, driver_of = [], [], {}
    for d in psd["drivers"]:
        axes += d.get("axes", [])
        for e in d.get("examples", []):
            targets = [(t.get("mesh", 0), t["target"]) for t in e.get("targets", [])]
            flat = dict(e, targets=targets)
            if len(targets) == 1 and targets[0][0] == 0:
                flat["target"] = targets[0][1]
            examples.append(flat)
            driver_of[e["name"]] = d["name"]
        for a in d.get("axes", []):
            driver_of[a["name"]] = d["name"]
    return {"version": psd.get("version"), "axes": axes, "examples": examples,
            "mesh_node": psd["meshes"][0]["node"], "solver": psd["drivers"][0].get("solver", {}),
            "drivers": [d["name"] for d in psd["drivers"]], "driver_of": driver_of}
