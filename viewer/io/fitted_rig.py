"""Writing a fitted rig (``psd fit``) as one glTF 2.0 binary.

The file any glTF viewer replays:

- node 0, ``fitted_mesh``: the rest mesh (``POSITION``, ``NORMAL`` computed from the faces, ``JOINTS_0`` /
  ``WEIGHTS_0``; a second set ``JOINTS_1`` / ``WEIGHTS_1`` only for more than 4 influences — most runtimes read only
  the first), skinned by skin 0; its morph targets are the correctives (``POSITION`` deltas in the rest frame);
- node 1, ``root``, at the origin, parent of the proxy joints ``bone_0`` … ``bone_{B-1}`` arranged as the fit's bone
  tree; each joint sits at its bone's weighted centroid, its inverse bind matrix the translation back;
- one animation, ``fit``, a key per frame at ``k / fps`` seconds: each joint's translation (LINEAR) and rotation
  (LINEAR, i.e. slerp; quaternions sign-continuous), and the morph weights of node 0 (LINEAR);
- for the pose-space mode, the root ``extras.psd`` (docs/rig-format.md): version 2, one driver per turning child
  bone (``bone_J``: its swing axes ``bone_J.x``, ``bone_J.y`` and twist axis ``bone_J.twist`` about the bone's
  direction, its examples naming their morph targets, its solver), or version 1 for one pose space over every bone
  (a joint axis per turning local axis of each child bone). The animated morph weights are the examples' cardinal
  weights at each frame's pose, so a plain viewer shows what ``psd`` computes.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from viewer.core import transforms
from viewer.core.fit_correctives import continuous_quaternions
from viewer.core.geometry import vertex_normals
from viewer.core.posespace import PoseSpace
from viewer.core.ssdr import SkinningFit
from viewer.io.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder

MESH_NODE = 0
MESH_NAME = "fitted_mesh"
ROOT_NODE = 1
FIRST_BONE_NODE = 2
INFLUENCES_PER_SET = 4
GENERATOR = "psd-viewer psd fit"
#: The normal of a vertex in no (non-degenerate) triangle: glTF requires unit normals, and it shades nothing.
LOOSE_NORMAL = (0.0, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class FittedRig:
    """Everything the file holds.

    rest : (V, 3) float, the rest mesh
    triangles : (T, 3) int or None (then the mesh is written as points)
    fit : the bones and weights
    parents : (B,) int, each bone's parent bone (−1: a child of ``root``)
    centres : (B, 3) float, where each joint sits in the rest pose
    fps : key rate of the animation
    targets : (C, V, 3) float rest-space morph targets (correctives), maybe C = 0
    target_weights : (F, C) float, the morph weights of each frame
    target_names : C names
    pose_space : the ``extras.psd`` pose space (axes' ``joint`` are bone indices), or None
    description : a line for ``extras.psd.description`` / the asset
    """

    rest: np.ndarray
    triangles: np.ndarray | None
    fit: SkinningFit
    parents: np.ndarray
    centres: np.ndarray
    fps: float
    targets: np.ndarray
    target_weights: np.ndarray
    target_names: tuple[str, ...]
    pose_space: PoseSpace | None = None
    description: str = ""


def bone_node(bone: int) -> int:
    """The node index of bone ``bone``."""
    return FIRST_BONE_NODE + int(bone)


def float32_weights(weights: np.ndarray) -> np.ndarray:
    """Weights as float32 rows that sum to 1 in float32 (the round-off put on each row's largest weight), as the
    glTF-Validator checks them."""
    w = np.asarray(weights, np.float64)
    w = (w / w.sum(axis=1, keepdims=True)).astype(np.float32)
    top = np.argmax(w, axis=1)
    rows = np.arange(len(w))
    for _ in range(2):  # the correction itself rounds; twice settles it
        excess = w.sum(axis=1, dtype=np.float32) - np.float32(1.0)
        w[rows, top] -= excess
    return w


def local_transforms(fit: SkinningFit, parents: np.ndarray, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's local translation ``(F, B, 3)`` and rotation ``(F, B, 4)`` per frame, so that its world matrix
    times the inverse bind matrix ``T(−c_j)`` is the bone's fitted ``[R | t]``."""
    rot = fit.rotations
    origin = fit.translations + np.einsum("fjab,jb->fja", rot, centres)  # where each joint is in the world
    q = transforms.matrix_to_quat(rot)
    local_t = origin.copy()
    local_q = q.copy()
    child = np.flatnonzero(parents >= 0)
    if len(child):
        p = parents[child]
        local_t[:, child] = np.einsum("fjba,fjb->fja", rot[:, p], origin[:, child] - origin[:, p])
        local_q[:, child] = transforms.quat_multiply(transforms.quat_conjugate(q[:, p]), q[:, child])
    return local_t, continuous_quaternions(local_q)


def build(rig: FittedRig) -> GltfBuilder:
    """The GLB of a fitted rig (see the module docstring), not yet written."""
    fit = rig.fit
    rest = np.asarray(rig.rest, np.float64)
    v, b, f = len(rest), fit.bone_count, fit.frame_count
    builder = GltfBuilder(generator=GENERATOR)
    attributes = {"POSITION": builder.add_accessor(rest.astype(np.float32), target=ARRAY_BUFFER)}
    primitive: dict = {"attributes": attributes, "material": 0}
    if rig.triangles is not None and len(rig.triangles):
        tris = np.asarray(rig.triangles, np.int64).reshape(-1, 3)
        normals = vertex_normals(rest, tris)
        normals[~(np.abs(normals).sum(axis=1) > 0)] = LOOSE_NORMAL  # in no triangle: any unit vector (glTF's rule)
        attributes["NORMAL"] = builder.add_accessor(normals, target=ARRAY_BUFFER, bounds=False)
        index_type = np.uint16 if v < 65535 else np.uint32
        primitive["indices"] = builder.add_accessor(tris.astype(index_type).reshape(-1), target=ELEMENT_ARRAY_BUFFER)
        primitive["mode"] = 4
    else:
        primitive["mode"] = 0  # points: a sequence without faces
    k = fit.joints.shape[1]
    sets = -(-k // INFLUENCES_PER_SET)
    joints = np.zeros((v, sets * INFLUENCES_PER_SET), np.uint8 if b <= 256 else np.uint16)
    weights = np.zeros((v, sets * INFLUENCES_PER_SET), np.float32)
    used = fit.weights > 0
    joints[:, :k] = np.where(used, fit.joints, 0)
    weights[:, :k] = float32_weights(fit.weights)
    for s in range(sets):
        cols = slice(INFLUENCES_PER_SET * s, INFLUENCES_PER_SET * (s + 1))
        attributes[f"JOINTS_{s}"] = builder.add_accessor(joints[:, cols], target=ARRAY_BUFFER)
        attributes[f"WEIGHTS_{s}"] = builder.add_accessor(weights[:, cols], target=ARRAY_BUFFER)
    c = len(rig.targets)
    if c:
        # sparse where a target moves only part of the mesh (a driver's correctives stay near its joint)
        primitive["targets"] = [{"POSITION": builder.add_sparse_accessor(np.asarray(t, np.float32),
                                                                         name=f"target {k}")}
                                for k, t in enumerate(rig.targets)]
    mesh: dict = {"name": MESH_NAME, "primitives": [primitive]}
    if c:
        mesh["weights"] = [0.0] * c
        mesh["extras"] = {"targetNames": list(rig.target_names)}

    centres = np.asarray(rig.centres, np.float64)
    parents = np.asarray(rig.parents, np.int64)
    nodes: list[dict] = [{"name": MESH_NAME, "mesh": 0, "skin": 0},
                         {"name": "root", "children": [bone_node(j) for j in np.flatnonzero(parents < 0)]}]
    for j in range(b):
        rest_t = centres[j] - (centres[parents[j]] if parents[j] >= 0 else 0.0)
        node = {"name": f"bone_{j}", "translation": [float(x) for x in rest_t]}
        kids = np.flatnonzero(parents == j)
        if len(kids):
            node["children"] = [bone_node(i) for i in kids]
        nodes.append(node)
    ibm = np.tile(np.eye(4), (b, 1, 1))
    ibm[:, :3, 3] = -centres
    skin = {"name": "fit", "joints": [bone_node(j) for j in range(b)], "skeleton": ROOT_NODE,
            "inverseBindMatrices": builder.add_accessor(ibm, matrix=True)}

    times = (np.arange(f) / float(rig.fps)).astype(np.float32)
    time_acc = builder.add_accessor(times, bounds=True)
    local_t, local_q = local_transforms(fit, parents, centres)
    samplers, channels = [], []
    for j in range(b):
        for path, values in (("translation", local_t[:, j]), ("rotation", local_q[:, j])):
            samplers.append({"input": time_acc, "output": builder.add_accessor(values.astype(np.float32)),
                             "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": bone_node(j), "path": path}})
    if c:
        samplers.append({"input": time_acc, "interpolation": "LINEAR",
                         "output": builder.add_accessor(np.asarray(rig.target_weights, np.float32).reshape(-1))})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": MESH_NODE, "path": "weights"}})

    builder.json.update({
        "scene": 0,
        "scenes": [{"name": "fit", "nodes": [MESH_NODE, ROOT_NODE]}],
        "nodes": nodes,
        "meshes": [mesh],
        "skins": [skin],
        "materials": [{"name": "fitted", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1.0],
                                                                  "metallicFactor": 0.0, "roughnessFactor": 0.7}}],
        "animations": [{"name": "fit", "samplers": samplers, "channels": channels}],
    })
    if rig.pose_space is not None:
        builder.json["extras"] = {"psd": pose_space_json(rig.pose_space, rig.description)}
    return builder


def solver_json(solver) -> dict:
    """A driver's ``solver`` object."""
    return {"method": solver.method, "kernel": solver.kernel, "sigma": solver.sigma, "smoothing": solver.smoothing,
            "polynomial": solver.polynomial, "weighted": solver.weighted}


def axis_json(axis) -> dict:
    """A version-2 axis on a bone (its ``joint`` a bone index, written as the bone's node and name)."""
    out = {"name": axis.name, "min": axis.min, "max": axis.max, "default": axis.default,
           "joint": bone_node(axis.joint), "joint_name": f"bone_{axis.joint}"}
    if axis.swing is not None:
        out.update(swing=axis.swing, twist_axis=list(axis.twist_axis))
    else:
        out["rotation_axis"] = list(axis.rotation_axis)
    return out


def pose_space_json(space: PoseSpace, description: str = "") -> dict:
    """``extras.psd`` of a fitted pose space (the axes' ``joint`` bone indices become node indices): version 2, a
    driver per bone, for a pose space of drivers (``space.version`` 2); version 1 for one pose space."""
    if space.version < 2:
        out = {
            "version": 1,
            "generator": GENERATOR,
            "mesh_node": MESH_NODE,
            "axes": [{"name": a.name, "min": a.min, "max": a.max, "default": a.default, "joint": bone_node(a.joint),
                      "rotation_axis": list(a.rotation_axis)} for a in space.axes],
            "examples": [{"name": e.name, "target": e.target, "pose": dict(e.pose)} for e in space.examples],
            "solver": solver_json(space.solver),
        }
    else:
        out = {
            "version": 2,
            "generator": GENERATOR,
            "meshes": [{"node": MESH_NODE, "name": MESH_NAME}],
            "drivers": [{"name": d.name, "axes": [axis_json(a) for a in d.axes],
                         "examples": [{"name": e.name, "pose": dict(e.pose),
                                       "targets": [{"mesh": 0, "target": int(t)} for t in e.targets]}
                                      for e in d.examples],
                         "solver": solver_json(d.solver)} for d in space.drivers],
        }
    if description:
        out["description"] = description
    return out


def write_fitted_rig(path: str | os.PathLike, rig: FittedRig) -> None:
    """Write the GLB atomically."""
    build(rig).write(path)
