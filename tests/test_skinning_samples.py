"""Forward kinematics, skinning and animation sampling on Khronos / three.js sample models, checked against the
glTF 2.0 spec.

The oracle data (positions, weights, inverse bind matrices, keyframes) are read straight from the files' bytes by
the small reader below, not through ``viewer.io.gltf``, so a loader fault and a kinematics fault cannot hide each
other. Expected positions under animation are computed with scipy's ``Rotation``.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from viewer.core.animation import sample_animation
from viewer.core.skinning import blend_skin_matrix, bone_texture_data, skin_positions
from viewer.core.skeleton import NodePose, local_matrices, skin_joint_matrices, world_matrices
from viewer.io.gltf import load_scene

SAMPLES = Path(__file__).resolve().parents[1] / "assets" / "samples"
SIMPLE_SKIN = SAMPLES / "SimpleSkin" / "glTF" / "SimpleSkin.gltf"
RIGGED_SIMPLE_GLB = SAMPLES / "RiggedSimple" / "glTF-Binary" / "RiggedSimple.glb"
RIGGED_SIMPLE_GLTF = SAMPLES / "RiggedSimple" / "glTF" / "RiggedSimple.gltf"
RIGGED_FIGURE = SAMPLES / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb"
ROBOT = SAMPLES / "RobotExpressive" / "RobotExpressive.glb"

# The files store IBMs and keys as float32, and skinning runs in float32 (like the GPU): a few ulps of values
# of order 1–5 (RiggedSimple is 8 units tall) — measured spread of the bind-pose bone matrices is 6e-7.
BIND_TOL = 1e-5
# Keyframe values compared after a float32 → float64 round trip and quaternion normalisation.
KEY_TOL = 1e-6
# The naive mistake (using the skinned mesh node's transform) moves RiggedSimple's vertices by metres.
MISTAKE_MIN = 0.1

_COMPONENTS = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class RawGltf:
    """A minimal reader for well-formed test files: JSON, buffers, and plain (non-sparse) accessors."""

    def __init__(self, path: Path):
        data = path.read_bytes()
        if data[:4] == b"glTF":
            json_len = struct.unpack_from("<I", data, 12)[0]
            self.json = json.loads(data[20:20 + json_len])
            bin_start = 20 + json_len
            bin_len = struct.unpack_from("<I", data, bin_start)[0]
            glb_bin = data[bin_start + 8:bin_start + 8 + bin_len]
            self.buffers = [glb_bin if "uri" not in b else (path.parent / b["uri"]).read_bytes()
                            for b in self.json["buffers"]]
        else:
            self.json = json.loads(data)
            self.buffers = [(path.parent / b["uri"]).read_bytes() for b in self.json["buffers"]]

    def accessor(self, index: int) -> np.ndarray:
        acc = self.json["accessors"][index]
        view = self.json["bufferViews"][acc["bufferView"]]
        dtype = np.dtype(_COMPONENTS[acc["componentType"]])
        width = _WIDTH[acc["type"]]
        stride = view.get("byteStride", dtype.itemsize * width)
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        buf = self.buffers[view["buffer"]]
        rows = [np.frombuffer(buf, dtype, width, start + i * stride) for i in range(acc["count"])]
        out = np.stack(rows).astype(np.float64)
        return out.reshape(-1, 4, 4).transpose(0, 2, 1) if acc["type"] == "MAT4" else out  # column-major


def skinned_node(scene) -> int:
    return next(i for i, n in enumerate(scene.nodes) if n.skin is not None)


def skin_mesh(scene, node: int, pose: NodePose | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Bone matrices and the skinned positions of the first primitive of ``node`` under ``pose``."""
    world = world_matrices(scene, local_matrices(scene, pose))
    bones = skin_joint_matrices(scene, scene.nodes[node].skin, world)
    prim = scene.meshes[scene.nodes[node].mesh].primitives[0]
    return bones, skin_positions(prim.positions, blend_skin_matrix(prim.joints, prim.weights, bone_texture_data(bones)))


def raw_positions(raw: RawGltf, node: int) -> np.ndarray:
    prim = raw.json["meshes"][raw.json["nodes"][node]["mesh"]]["primitives"][0]
    return raw.accessor(prim["attributes"]["POSITION"])


@pytest.mark.parametrize("path", [SIMPLE_SKIN, RIGGED_SIMPLE_GLB, RIGGED_SIMPLE_GLTF, RIGGED_FIGURE],
                         ids=lambda p: p.name)
def test_rest_pose_with_ibms_is_the_bind_pose(path):
    # glTF: S_j = World(joint_j) · IBM_j. These files are saved in their bind pose, so every joint's S_j must be the
    # same rigid matrix B (no joint bends the mesh) and the skinned mesh is the file's mesh moved by B.
    scene, raw = load_scene(path), RawGltf(path)
    node = skinned_node(scene)
    bones, skinned = skin_mesh(scene, node)
    bind = bones[0]
    assert np.abs(bones - bind).max() < BIND_TOL, "joints disagree at rest: FK or IBM order is wrong"
    np.testing.assert_allclose(bind[:3, :3] @ bind[:3, :3].T, np.eye(3), atol=BIND_TOL)
    assert np.linalg.det(bind[:3, :3]) == pytest.approx(1.0, abs=BIND_TOL)
    v = raw_positions(raw, node)
    np.testing.assert_allclose(skinned, v @ bind[:3, :3].T + bind[:3, 3], atol=BIND_TOL)
    # glTF is +Y up: each of these models stands upright, so its tallest extent is along world y.
    extent = skinned.max(axis=0) - skinned.min(axis=0)
    assert np.argmax(extent) == 1, f"extent {extent}: the model is lying down"


def test_simple_skin_bind_pose_is_the_file_positions():
    scene, raw = load_scene(SIMPLE_SKIN), RawGltf(SIMPLE_SKIN)
    _, skinned = skin_mesh(scene, 0)
    np.testing.assert_allclose(skinned, raw_positions(raw, 0), atol=BIND_TOL)


def test_skinned_mesh_node_transform_is_ignored():
    # RiggedSimple's mesh node sits under "Armature", a −90° turn about z: its world matrix is not the bind matrix.
    scene, raw = load_scene(RIGGED_SIMPLE_GLB), RawGltf(RIGGED_SIMPLE_GLB)
    node = skinned_node(scene)
    _, skinned = skin_mesh(scene, node)
    mesh_world = world_matrices(scene, local_matrices(scene))[node]
    v = raw_positions(raw, node)
    naive = v @ mesh_world[:3, :3].T + mesh_world[:3, 3]
    assert np.abs(naive - skinned).max() > MISTAKE_MIN  # the check below can tell the two apart
    pose = NodePose.rest(scene)
    pose.translation[node] = [10.0, -3.0, 2.0]
    pose.rotation[node] = Rotation.from_euler("xyz", [0.4, 1.0, -0.2]).as_quat()
    pose.scale[node] = [2.0, 2.0, 2.0]
    _, moved = skin_mesh(scene, node, pose)
    np.testing.assert_allclose(moved, skinned, atol=BIND_TOL)


def test_simple_skin_animation_turns_the_top_as_the_keyframes_say():
    # SimpleSkin: joint 0 (node 1) at the origin, joint 1 (node 2) at (0, 1, 0) and IBM_1 = translate(−1 y); the
    # animation turns joint 1 about z. A vertex with weights (w0, w1) must land at
    #     w0 · v + w1 · (R_k (v − pivot) + pivot),   R_k from the key's quaternion (scipy),
    # so the top row (w1 = 1) swings rigidly round the pivot. By hand at t = 1 s (key 2, +90° about z):
    # (−0.5, 2, 0) → R (−0.5, 1, 0) + (0, 1, 0) = (−1, −0.5, 0) + (0, 1, 0) = (−1, 0.5, 0).
    scene, raw = load_scene(SIMPLE_SKIN), RawGltf(SIMPLE_SKIN)
    gltf = raw.json
    pivot = np.array(gltf["nodes"][2]["translation"])
    np.testing.assert_allclose(raw.accessor(gltf["skins"][0]["inverseBindMatrices"])[1][:3, 3], -pivot)
    sampler = gltf["animations"][0]["samplers"][0]
    times, quats = raw.accessor(sampler["input"])[:, 0], raw.accessor(sampler["output"])
    prim = gltf["meshes"][0]["primitives"][0]
    v = raw.accessor(prim["attributes"]["POSITION"])
    joints = raw.accessor(prim["attributes"]["JOINTS_0"]).astype(int)
    w = raw.accessor(prim["attributes"]["WEIGHTS_0"])
    w1 = np.where(joints == 1, w, 0.0).sum(axis=1, keepdims=True)
    top = np.flatnonzero(w1[:, 0] == 1.0)
    assert len(top) == 2
    for t, q in zip(times, quats):
        _, skinned = skin_mesh(scene, 0, sample_animation(scene, 0, t))
        expected = (1 - w1) * v + w1 * (Rotation.from_quat(q).apply(v - pivot) + pivot)
        np.testing.assert_allclose(skinned, expected, atol=BIND_TOL)
        np.testing.assert_allclose(skinned[top], Rotation.from_quat(q).apply(v[top] - pivot) + pivot,
                                   atol=BIND_TOL)
    _, at_one = skin_mesh(scene, 0, sample_animation(scene, 0, 1.0))
    np.testing.assert_allclose(at_one[8], [-1.0, 0.5, 0.0], atol=BIND_TOL)


@pytest.mark.parametrize("path", [RIGGED_FIGURE, ROBOT], ids=lambda p: p.name)
def test_animation_at_key_times_equals_the_keyframes(path):
    scene, raw = load_scene(path), RawGltf(path)
    rest = NodePose.rest(scene)
    checked = 0
    for a, anim in enumerate(raw.json["animations"]):
        channels = []
        for ch in anim["channels"]:
            s = anim["samplers"][ch["sampler"]]
            assert s.get("interpolation", "LINEAR") == "LINEAR"
            times = raw.accessor(s["input"])[:, 0]
            # Weights outputs are scalars, T per key (one per morph target).
            values = raw.accessor(s["output"]).reshape(len(times), -1)
            channels.append((ch["target"]["node"], ch["target"]["path"], times, values))
        for t in np.unique(np.concatenate([c[2] for c in channels])):
            pose = sample_animation(scene, a, t, base=rest)
            for node, target, times, values in channels:
                for k in np.flatnonzero(times == t):
                    got = getattr(pose, target)[node]
                    want = values[k]
                    if target == "rotation":
                        want = want / np.linalg.norm(want)
                        if np.dot(got, want) < 0:
                            want = -want
                    np.testing.assert_allclose(got, want, atol=KEY_TOL, err_msg=f"animation {a} node {node} "
                                                                               f"{target} key {k}")
                    checked += 1
    assert checked == sum(raw.json["accessors"][s["input"]]["count"]
                          for anim in raw.json["animations"] for ch in anim["channels"]
                          for s in [anim["samplers"][ch["sampler"]]])
