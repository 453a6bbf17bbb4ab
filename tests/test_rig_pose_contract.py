"""The `psd pose` contract: float32 (V, 3) world positions, primitives concatenated in file order; an unskinned
node is placed by its world matrix; morph weights come from the animation, else the node, else the mesh; animated
weights (STEP, LINEAR, CUBICSPLINE) drive blend mode.

Oracles: the glTF 2.0 spec (Appendix C interpolation formulas, node transform = T·R·S, parent · child), scipy's
Rotation for the node rotation, and the SimpleMorph sample read here with plain ``json`` + ``numpy.frombuffer``
(independent of the project's reader).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from viewer.commands.main import main
from viewer.io.rigs import load_rig
from viewer.io.gltf_builder import GltfBuilder
from viewer.paths import assets_dir

# float32 positions of order 1 through a float32 pipeline: a few ulps.
POSITION_ATOL = 2e-6
SIMPLE_MORPH = assets_dir() / "samples" / "SimpleMorph" / "glTF" / "SimpleMorph.gltf"


def _read_accessor(doc: dict, folder, i: int) -> np.ndarray:
    """A float32 accessor of the SimpleMorph sample, read directly from its .bin file (the oracle's own reader)."""
    acc = doc["accessors"][i]
    view = doc["bufferViews"][acc["bufferView"]]
    data = (folder / doc["buffers"][view["buffer"]]["uri"]).read_bytes()
    width = {"SCALAR": 1, "VEC3": 3}[acc["type"]]
    stride = view.get("byteStride", 4 * width)
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    rows = [np.frombuffer(data, "<f4", width, start + k * stride) for k in range(acc["count"])]
    return np.array(rows, dtype=np.float64)


def test_simple_morph_weights_mesh_node_and_animation():
    doc = json.loads(SIMPLE_MORPH.read_text())
    folder = SIMPLE_MORPH.parent
    prim = doc["meshes"][0]["primitives"][0]
    rest = _read_accessor(doc, folder, prim["attributes"]["POSITION"])
    targets = [_read_accessor(doc, folder, t["POSITION"]) for t in prim["targets"]]
    sampler = doc["animations"][0]["samplers"][0]
    times = _read_accessor(doc, folder, sampler["input"])[:, 0]
    keys = _read_accessor(doc, folder, sampler["output"]).reshape(len(times), 2)

    rig = load_rig(SIMPLE_MORPH)
    assert rig.default_mode == "blend"
    # mesh.weights [0.5, 0.5] are the default.
    expected = rest + 0.5 * targets[0] + 0.5 * targets[1]
    np.testing.assert_allclose(rig.deform(), expected, atol=POSITION_ATOL)
    # --weights override.
    np.testing.assert_allclose(rig.deform(mode="blend", weights=[1.0, 0.0]), rest + targets[0], atol=POSITION_ATOL)
    # Animated weights, at keys and between them (LINEAR).
    for t in (times[0], times[1], 0.5 * (times[1] + times[2]), times[-1] + 1.0):
        w = np.array([np.interp(t, times, keys[:, k]) for k in range(2)])
        np.testing.assert_allclose(rig.deform(animation=0, time=t), rest + w[0] * targets[0] + w[1] * targets[1],
                                   atol=POSITION_ATOL, err_msg=f"t={t}")
    # ssd ignores morph weights.
    np.testing.assert_allclose(rig.deform(mode="ssd", animation=0, time=times[1]), rest, atol=POSITION_ATOL)


def _morph_file(path, *, node_weights=None, mesh_weights=(0.25, 0.0), interpolation=None, times=None, output=None,
                two_primitives=False):
    """A parent node (translated, rotated) over a scaled mesh node with one or two triangle primitives and two
    morph targets; optionally a weights animation of the mesh node."""
    b = GltfBuilder()
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    t0 = np.array([[0, 0, 1], [0, 0, 0], [0, 0, 0]], np.float32)
    t1 = np.array([[0, 0, 0], [0, 2, 0], [0, 0, 0]], np.float32)
    prims = []
    for k in range(2 if two_primitives else 1):
        offset = np.float32(3 * k)
        prims.append({"attributes": {"POSITION": b.add_accessor(tri + offset)},
                      "targets": [{"POSITION": b.add_accessor(t0 * (k + 1))},
                                  {"POSITION": b.add_accessor(t1 * (k + 1))}]})
    b.json["meshes"] = [{"primitives": prims, "weights": list(mesh_weights)}]
    mesh_node = {"mesh": 0, "scale": [2.0, 1.0, 0.5]}
    if node_weights is not None:
        mesh_node["weights"] = list(node_weights)
    b.json["nodes"] = [{"children": [1], "translation": [1.0, -2.0, 3.0],
                        "rotation": Rotation.from_rotvec([0.0, 0.0, np.pi / 2]).as_quat().tolist()}, mesh_node]
    b.json["scenes"] = [{"nodes": [0]}]
    b.json["scene"] = 0
    if interpolation is not None:
        ti = b.add_accessor(np.asarray(times, np.float32), bounds=True)
        oi = b.add_accessor(np.asarray(output, np.float32).reshape(-1))
        b.json["animations"] = [{"samplers": [{"input": ti, "output": oi, "interpolation": interpolation}],
                                 "channels": [{"sampler": 0, "target": {"node": 1, "path": "weights"}}]}]
    b.write(path)
    return tri, t0, t1


def _world(points: np.ndarray) -> np.ndarray:
    """parent (T·R) · child (S) applied to points: the spec's node transform, with scipy's rotation."""
    r = Rotation.from_rotvec([0.0, 0.0, np.pi / 2])
    return r.apply(points * [2.0, 1.0, 0.5]) + [1.0, -2.0, 3.0]


def test_unskinned_node_uses_its_world_matrix_and_primitives_concatenate_in_file_order(tmp_path, capsys):
    path = tmp_path / "m.glb"
    tri, t0, t1 = _morph_file(path, two_primitives=True)
    expected = np.concatenate([_world(tri + 0.25 * t0), _world(tri + 3 + 0.25 * 2 * t0)])
    out = tmp_path / "v.npy"
    assert main(["pose", str(path), "--vertices", str(out)]) == 0
    v = np.load(out)
    assert v.dtype == np.float32 and v.shape == (6, 3)
    np.testing.assert_allclose(v, expected, atol=POSITION_ATOL)
    assert main(["pose", str(path), "--mode", "blend", "--weights", "0,1", "--vertices", str(out)]) == 0
    np.testing.assert_allclose(np.load(out), np.concatenate([_world(tri + t1), _world(tri + 3 + 2 * t1)]),
                               atol=POSITION_ATOL)
    assert main(["pose", str(path), "--mode", "ssd", "--vertices", str(out)]) == 0
    np.testing.assert_allclose(np.load(out), np.concatenate([_world(tri), _world(tri + 3)]), atol=POSITION_ATOL)
    capsys.readouterr()


def test_node_weights_override_mesh_weights(tmp_path):
    path = tmp_path / "n.glb"
    tri, t0, t1 = _morph_file(path, node_weights=[0.0, 0.5])
    np.testing.assert_allclose(load_rig(path).deform(), _world(tri + 0.5 * t1), atol=POSITION_ATOL)


def _hermite(s, dt, v0, b0, v1, a1):
    """glTF 2.0 Appendix C cubic Hermite spline."""
    return ((2 * s**3 - 3 * s**2 + 1) * v0 + dt * (s**3 - 2 * s**2 + s) * b0 + (-2 * s**3 + 3 * s**2) * v1
            + dt * (s**3 - s**2) * a1)


TIMES = [0.0, 1.0, 3.0]
VALUES = np.array([[0.0, 1.0], [1.0, 0.25], [0.5, 0.5]])


@pytest.mark.parametrize("interpolation", ["STEP", "LINEAR", "CUBICSPLINE"])
def test_animated_weights_drive_blend_mode(tmp_path, interpolation):
    path = tmp_path / f"{interpolation}.glb"
    if interpolation == "CUBICSPLINE":
        # Per key: in-tangents for all targets, then values, then out-tangents (glTF 2.0, 3.11 / Appendix C).
        a = np.array([[0.3, -0.2], [0.1, 0.4], [-0.5, 0.2]])
        b = np.array([[0.7, 0.1], [-0.3, 0.6], [0.2, -0.1]])
        output = np.stack([a, VALUES, b], axis=1)  # (K, 3, T)
    else:
        output = VALUES
    tri, t0, t1 = _morph_file(path, interpolation=interpolation, times=TIMES, output=output)
    rig = load_rig(path)
    channel = rig.scene.animations[0].channels[0]
    assert channel.path == "weights" and channel.values.shape == (len(TIMES) * (3 if interpolation == "CUBICSPLINE"
                                                                               else 1), 2)
    for t in (0.0, 0.4, 1.0, 2.5, 3.0, 9.0):
        tc = min(t, TIMES[-1])
        i = min(int(np.searchsorted(TIMES, tc, side="right")) - 1, len(TIMES) - 2)
        dt = TIMES[i + 1] - TIMES[i]
        s = (tc - TIMES[i]) / dt
        if tc >= TIMES[-1]:
            w = VALUES[-1]
        elif interpolation == "STEP":
            w = VALUES[i]
        elif interpolation == "LINEAR":
            w = (1 - s) * VALUES[i] + s * VALUES[i + 1]
        else:
            w = _hermite(s, dt, VALUES[i], b[i], VALUES[i + 1], a[i + 1])
        np.testing.assert_allclose(rig.deform(animation=0, time=t, mode="blend"), _world(tri + w[0] * t0 + w[1] * t1),
                                   atol=POSITION_ATOL, err_msg=f"{interpolation} t={t}")
