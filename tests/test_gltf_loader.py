"""viewer.io.gltf.load_scene on the Khronos/three.js/ICT sample models and on tiny files built here.

Oracles: the counts published with the sample models (assets/CREDITS.md, the glTF-Validator results quoted there),
two encodings of the same model agreeing (.gltf + .bin vs .glb vs data: URIs), the glTF 2.0 spec's formulas
(normalized integers, strip/fan triangulation) and scipy's Rotation for matrix decomposition.
"""

from __future__ import annotations

import base64
import json
import os
import struct

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from viewer.errors import PsdError
from viewer.io.gltf import WEIGHT_SUM_TOLERANCE, Limits, load_scene
from viewer.io.gltf_builder import GltfBuilder
from viewer.paths import assets_dir

SAMPLES = assets_dir() / "samples"
# float32 data compared after a float64 round trip through different containers: bit-identical expected.
EXACT = 0.0
# Matrix decomposition and recomposition in float64: a few ulps of 1.
DECOMPOSE_ATOL = 1e-12


def sample(*parts: str) -> str:
    return os.fspath(SAMPLES.joinpath(*parts))


def codes(scene) -> list[str]:
    return [w.code for w in scene.warnings]


# ---------------------------------------------------------------------------------------------------- samples
def test_simple_skin_both_encodings_agree():
    a = load_scene(sample("SimpleSkin", "glTF", "SimpleSkin.gltf"))
    b = load_scene(sample("SimpleSkin", "glTF-Embedded", "SimpleSkin.gltf"))
    for s in (a, b):
        prim = s.meshes[0].primitives[0]
        assert prim.positions.shape == (10, 3) and prim.positions.dtype == np.float32
        assert prim.indices.shape == (8, 3) and prim.indices.dtype == np.uint32
        assert prim.joints.shape == (10, 4) and prim.joints.dtype == np.uint16
        assert len(s.skins) == 1 and len(s.skins[0].joints) == 2
        assert s.skins[0].inverse_bind_matrices.shape == (2, 4, 4)
        np.testing.assert_allclose(prim.weights.sum(axis=1), 1.0, atol=1e-6)
        assert [c.path for c in s.animations[0].channels] == ["rotation"]
        assert s.warnings == []
    pa, pb = a.meshes[0].primitives[0], b.meshes[0].primitives[0]
    for name in ("positions", "indices", "joints", "weights"):
        np.testing.assert_array_equal(getattr(pa, name), getattr(pb, name))
    # the glTF tutorial's SimpleSkin (javagl): weight pairs step 1, 0.75, 0.5, 0.25, 0 along the strip; joint 1's
    # inverse bind matrix undoes its bind translation of +1 in y
    np.testing.assert_array_equal(pa.weights[::2, :2], [[1, 0], [0.75, 0.25], [0.5, 0.5], [0.25, 0.75], [0, 1]])
    np.testing.assert_array_equal(a.skins[0].inverse_bind_matrices[1][:3, 3], [0, -1, 0])
    np.testing.assert_array_equal(a.skins[0].inverse_bind_matrices[0], np.eye(4))
    # skinAnimation keys are unit quaternions after loading
    ch = a.animations[0].channels[0]
    np.testing.assert_allclose(np.linalg.norm(ch.values, axis=1), 1.0, atol=1e-12)
    assert np.all(np.diff(ch.times) > 0)


def test_rigged_simple_glb_equals_gltf_and_matrix_is_decomposed():
    a = load_scene(sample("RiggedSimple", "glTF-Binary", "RiggedSimple.glb"))
    b = load_scene(sample("RiggedSimple", "glTF", "RiggedSimple.gltf"))
    assert sum(len(p.positions) for m in a.meshes for p in m.primitives) == 160
    assert len(a.skins[0].joints) == 2 and a.skins[0].skeleton is not None
    np.testing.assert_array_equal(a.meshes[0].primitives[0].positions, b.meshes[0].primitives[0].positions)
    matrix_nodes = [n for n in a.nodes if n.matrix is not None]
    assert matrix_nodes
    for n in matrix_nodes:
        rebuilt = np.eye(4)
        rebuilt[:3, :3] = Rotation.from_quat(n.rotation).as_matrix() * n.scale
        rebuilt[:3, 3] = n.translation
        np.testing.assert_allclose(rebuilt, n.matrix, atol=DECOMPOSE_ATOL)
    skinned = [i for i, n in enumerate(a.nodes) if n.skin is not None]
    assert skinned and all(a.nodes[i].parent != -1 for i in skinned)  # the skinned node is not a root


def test_rigged_figure():
    s = load_scene(sample("RiggedFigure", "glTF-Binary", "RiggedFigure.glb"))
    assert sum(len(p.positions) for m in s.meshes for p in m.primitives) == 370
    assert [len(k.joints) for k in s.skins] == [19]
    assert len(s.animations) == 1 and s.animations[0].duration > 0
    for n in s.nodes:
        if n.parent != -1:
            assert s.nodes.index(n) in s.nodes[n.parent].children


def test_robot_expressive_renormalises_752_vertices():
    s = load_scene(sample("RobotExpressive", "RobotExpressive.glb"))
    assert len(s.meshes) == 14
    assert sum(len(p.positions) for m in s.meshes for p in m.primitives) == 7214
    assert [len(k.joints) for k in s.skins] == [43, 43]
    assert len(s.animations) == 14
    renorm = [w for w in s.warnings if w.code == "WEIGHTS_RENORMALISED"]
    # glTF-Validator: 752 ACCESSOR_WEIGHTS_NON_NORMALIZED errors (assets/CREDITS.md)
    assert sum(int(w.message.split("weights of ")[1].split()[0]) for w in renorm) == 752
    assert set(codes(s)) == {"WEIGHTS_RENORMALISED"}
    for m in s.meshes:
        for p in m.primitives:
            if p.weights is not None:
                np.testing.assert_allclose(p.weights.sum(axis=1), 1.0, atol=WEIGHT_SUM_TOLERANCE)
    head = next(m for m in s.meshes if m.target_names == ["Angry", "Surprised", "Sad"])
    assert all(len(p.targets) == 3 for p in head.primitives)


def test_simple_morph():
    s = load_scene(sample("SimpleMorph", "glTF", "SimpleMorph.gltf"))
    mesh = s.meshes[0]
    assert mesh.primitives[0].positions.shape == (3, 3)
    assert len(mesh.primitives[0].targets) == 2
    np.testing.assert_array_equal(mesh.weights, [0.5, 0.5])
    assert mesh.target_names == ["target_0", "target_1"]
    ch = s.animations[0].channels[0]
    assert ch.path == "weights" and ch.values.shape == (len(ch.times), 2)


def test_animated_morph_cube_has_normal_deltas():
    s = load_scene(sample("AnimatedMorphCube", "glTF-Binary", "AnimatedMorphCube.glb"))
    prim = s.meshes[0].primitives[0]
    assert prim.positions.shape == (24, 3) and len(prim.targets) == 2
    assert all(t.normal is not None and t.normal.shape == (24, 3) for t in prim.targets)
    np.testing.assert_allclose(np.linalg.norm(prim.normals, axis=1), 1.0, atol=1e-3)


def test_morph_primitives_test_two_primitives_one_target_each():
    s = load_scene(sample("MorphPrimitivesTest", "glTF-Binary", "MorphPrimitivesTest.glb"))
    mesh = s.meshes[0]
    assert len(mesh.primitives) == 2 and all(len(p.targets) == 1 for p in mesh.primitives)
    assert len(mesh.weights) == 1
    assert {p.material for p in mesh.primitives} == {0, 1}


def test_ict_face():
    s = load_scene(sample("ICTFaceKit", "ICTFaceModel_ARKit53.glb"))
    prim = s.meshes[0].primitives[0]
    assert prim.positions.shape == (18069, 3)
    assert prim.indices.shape == (34332, 3)
    assert len(prim.targets) == 53 and len(s.meshes[0].target_names) == 53
    assert {"jawOpen", "mouthSmile_L", "eyeBlink_L"} <= set(s.meshes[0].target_names)
    np.testing.assert_array_equal(s.nodes[0].scale, [0.01, 0.01, 0.01])
    assert s.roots == [0]


# ---------------------------------------------------------------------------------------------------- tiny files
def write_gltf(tmp_path, doc: dict, blob: bytes = b"", name: str = "t.gltf") -> str:
    """Write ``doc`` as .gltf with ``blob`` as buffer 0 in a data: URI."""
    doc = {"asset": {"version": "2.0"}, **doc}
    if blob:
        doc["buffers"] = [{"byteLength": len(blob),
                           "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}]
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return os.fspath(path)


def triangle_builder() -> GltfBuilder:
    b = GltfBuilder()
    pos = b.add_accessor(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32))
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": pos}}]}]
    b.json["nodes"] = [{"mesh": 0}]
    b.json["scenes"] = [{"nodes": [0]}]
    b.json["scene"] = 0
    return b


def test_non_indexed_triangle_gets_arange(tmp_path):
    b = triangle_builder()
    b.write(tmp_path / "t.glb")
    s = load_scene(tmp_path / "t.glb")
    np.testing.assert_array_equal(s.meshes[0].primitives[0].indices, [[0, 1, 2]])
    assert s.meshes[0].primitives[0].normals is None


@pytest.mark.parametrize("component, raw, expected", [
    # glTF 2.0 section 3.11: f = max(c / 127, -1) etc.
    (np.int8, [-128, -127, 0, 127], [-1.0, -1.0, 0.0, 1.0]),
    (np.uint8, [0, 51, 255, 255], [0.0, 0.2, 1.0, 1.0]),
    (np.int16, [-32768, -32767, 0, 32767], [-1.0, -1.0, 0.0, 1.0]),
    (np.uint16, [0, 13107, 65535, 65535], [0.0, 0.2, 1.0, 1.0]),
])
def test_normalized_weights_follow_spec_formulas(tmp_path, component, raw, expected):
    b = GltfBuilder()
    pos = b.add_accessor(np.zeros((3, 3), np.float32))
    # POSITION as a normalized integer (KHR_mesh_quantization style) decodes with the same formula
    qpos = b.add_accessor(np.array([raw[:3]] * 3, component), normalized=True, bounds=False)
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": qpos}]}]}]
    b.write(tmp_path / "n.glb")
    s = load_scene(tmp_path / "n.glb")
    np.testing.assert_allclose(s.meshes[0].primitives[0].targets[0].position[0], expected[:3], rtol=1e-6)


def test_normalized_uint8_weights(tmp_path):
    b = triangle_builder()
    joints = b.add_accessor(np.zeros((3, 4), np.uint8))
    weights = b.add_accessor(np.array([[255, 0, 0, 0], [128, 127, 0, 0], [51, 51, 153, 0]], np.uint8),
                             normalized=True)
    b.json["meshes"][0]["primitives"][0]["attributes"].update(JOINTS_0=joints, WEIGHTS_0=weights)
    b.json["skins"] = [{"joints": [0]}]
    b.json["nodes"][0]["skin"] = 0
    b.write(tmp_path / "w.glb")
    s = load_scene(tmp_path / "w.glb")
    np.testing.assert_allclose(s.meshes[0].primitives[0].weights[2], [0.2, 0.2, 0.6, 0.0], rtol=1e-6)
    assert "WEIGHTS_RENORMALISED" not in codes(s)


def test_sparse_accessor_with_and_without_bufferview(tmp_path):
    base = np.arange(12, dtype=np.float32).reshape(4, 3)
    idx = np.array([1, 3], np.uint16)
    vals = np.array([[10, 11, 12], [30, 31, 32]], np.float32)
    blob = base.tobytes() + vals.tobytes() + idx.tobytes() + b"\0\0"
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": 48}, {"buffer": 0, "byteOffset": 48, "byteLength": 24},
             {"buffer": 0, "byteOffset": 72, "byteLength": 4}]
    sparse = {"count": 2, "indices": {"bufferView": 2, "componentType": 5123}, "values": {"bufferView": 1}}
    accessors = [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "sparse": sparse},
                 {"componentType": 5126, "count": 4, "type": "VEC3", "sparse": sparse}]
    doc = {"bufferViews": views, "accessors": accessors,
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "targets": [{"POSITION": 1}],
                                       "mode": 0}]}]}
    s = load_scene(write_gltf(tmp_path, doc, blob))
    prim = s.meshes[0].primitives[0]
    expected = base.copy()
    expected[[1, 3]] = vals
    np.testing.assert_array_equal(prim.positions, expected)
    zeros = np.zeros((4, 3), np.float32)
    zeros[[1, 3]] = vals
    np.testing.assert_array_equal(prim.targets[0].position, zeros)
    assert prim.indices.shape == (0, 3)  # points keep vertices, no triangles
    # sparse indices out of range / not increasing
    for bad in ([1, 4], [3, 1]):
        blob2 = base.tobytes() + vals.tobytes() + np.array(bad, np.uint16).tobytes() + b"\0\0"
        with pytest.raises(PsdError, match=r"sparse index") as e:
            load_scene(write_gltf(tmp_path, doc, blob2))
        assert "/accessors/0/sparse/indices" in str(e.value)


def test_interleaved_stride_and_bounds_message(tmp_path):
    inter = np.zeros((3, 6), np.float32)
    inter[:, :3] = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    inter[:, 3:] = [[0, 0, 1]] * 3
    doc = {"bufferViews": [{"buffer": 0, "byteLength": 72, "byteStride": 24}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"},
                         {"bufferView": 0, "byteOffset": 12, "componentType": 5126, "count": 3, "type": "VEC3"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}}]}]}
    s = load_scene(write_gltf(tmp_path, doc, inter.tobytes()))
    np.testing.assert_array_equal(s.meshes[0].primitives[0].positions, inter[:, :3])
    np.testing.assert_array_equal(s.meshes[0].primitives[0].normals, inter[:, 3:])
    doc["accessors"][1]["count"] = 4
    doc["accessors"][0]["count"] = 4
    with pytest.raises(PsdError) as e:
        load_scene(write_gltf(tmp_path, doc, inter.tobytes()))
    assert "accessor 0 reads bytes 0..84 of bufferView 0, which has 72" in str(e.value)
    assert "t.gltf" in str(e.value) and "/accessors/0" in str(e.value)


def test_huge_count_refused_before_allocation(tmp_path):
    doc = {"accessors": [{"componentType": 5126, "count": 2**62, "type": "VEC3"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}]}
    with pytest.raises(PsdError, match="over the limit"):
        load_scene(write_gltf(tmp_path, doc))
    small = Limits(max_accessor_elements=8)
    doc["accessors"][0]["count"] = 3
    with pytest.raises(PsdError, match="over the limit of 8"):
        load_scene(write_gltf(tmp_path, doc), limits=small)


@pytest.mark.parametrize("mode, expected", [
    (5, [[0, 1, 2], [1, 3, 2], [2, 3, 4]]),  # strip: {v_i, v_(i+1+i%2), v_(i+2-i%2)}
    (6, [[1, 2, 0], [2, 3, 0], [3, 4, 0]]),  # fan: {v_(i+1), v_(i+2), v_0}
    (1, np.zeros((0, 3))),
])
def test_strip_and_fan_triangulation(tmp_path, mode, expected):
    b = GltfBuilder()
    pos = b.add_accessor(np.random.default_rng(0).random((5, 3)).astype(np.float32))
    ind = b.add_accessor(np.arange(5, dtype=np.uint16) if mode != 1 else np.arange(4, dtype=np.uint16))
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": pos}, "indices": ind, "mode": mode}]}]
    b.write(tmp_path / "s.glb")
    got = load_scene(tmp_path / "s.glb").meshes[0].primitives[0].indices
    np.testing.assert_array_equal(got, np.asarray(expected).reshape(-1, 3))


def test_index_out_of_range_names_index(tmp_path):
    b = triangle_builder()
    b.json["meshes"][0]["primitives"][0]["indices"] = b.add_accessor(np.array([0, 1, 3], np.uint16))
    b.write(tmp_path / "i.glb")
    with pytest.raises(PsdError, match=r"index 2 is 3, expected < vertex count 3") as e:
        load_scene(tmp_path / "i.glb")
    assert "/meshes/0/primitives/0/indices" in str(e.value)


def test_nan_position_rejected_with_accessor_and_element(tmp_path):
    b = GltfBuilder()
    pos = np.zeros((3, 3), np.float32)
    pos[2, 1] = np.nan
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": b.add_accessor(pos, bounds=False)}}]}]
    b.write(tmp_path / "nan.glb")
    with pytest.raises(PsdError, match=r"accessor 0 element 2 .*expected finite") as e:
        load_scene(tmp_path / "nan.glb")
    assert "nan.glb" in str(e.value) and "/accessors/0" in str(e.value)


@pytest.mark.parametrize("count", [500, 300_001])  # the second measures the bulk on every k-th vertex
def test_a_few_far_vertices_are_reported_and_a_clean_mesh_is_not(tmp_path, count):
    pos = np.random.default_rng(4).random((count, 3)).astype(np.float32)
    b = GltfBuilder()
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": b.add_accessor(pos)}, "mode": 0}]}]
    b.json["nodes"] = [{"mesh": 0}]
    b.write(tmp_path / "clean.glb")
    assert "POSITION_OUTLIERS" not in {w.code for w in load_scene(tmp_path / "clean.glb").warnings}
    far = pos.copy()
    far[[7, count // 2, count - 1]] = [[5e3, 0, 0], [0, -4e3, 0], [0, 0, 2e4]]  # > 1000 x the bulk's size away
    far[11] = [900.0, 0, 0]  # outside the bulk, but within 1000 x its size (1.6): not reported
    b = GltfBuilder()
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": b.add_accessor(far)}, "mode": 0}]}]
    b.json["nodes"] = [{"mesh": 0}]
    b.write(tmp_path / "far.glb")
    msgs = {w.code: w.message for w in load_scene(tmp_path / "far.glb").warnings}
    assert msgs["POSITION_OUTLIERS"].startswith(f"3 of {count} vertices of accessor 0 lie more than 1000 x")


def skinned(tmp_path, joints, weights, n_joints=2, name="sk.glb"):
    b = GltfBuilder()
    v = len(weights)
    pos = b.add_accessor(np.zeros((v, 3), np.float32))
    attrs = {"POSITION": pos}
    joints = np.asarray(joints, np.uint16)
    weights = np.asarray(weights, np.float32)
    for k in range(joints.shape[1] // 4):
        attrs[f"JOINTS_{k}"] = b.add_accessor(joints[:, 4 * k:4 * k + 4])
        attrs[f"WEIGHTS_{k}"] = b.add_accessor(weights[:, 4 * k:4 * k + 4])
    b.json["meshes"] = [{"primitives": [{"attributes": attrs, "mode": 0}]}]
    b.json["nodes"] = [{"mesh": 0, "skin": 0}] + [{} for _ in range(n_joints)]
    b.json["nodes"].append({"children": list(range(1, n_joints + 1))})
    b.json["skins"] = [{"joints": list(range(1, n_joints + 1))}]
    b.write(tmp_path / name)
    return os.fspath(tmp_path / name)


def test_weights_renormalised_and_zero_rows(tmp_path):
    s = load_scene(skinned(tmp_path, [[0, 1, 0, 0]] * 3, [[0.5, 0.25, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]]))
    p = s.meshes[0].primitives[0]
    np.testing.assert_allclose(p.weights, [[2 / 3, 1 / 3, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]], rtol=1e-6)
    np.testing.assert_array_equal(p.joints[2], [0, 0, 0, 0])
    msgs = {w.code: w.message for w in s.warnings}
    assert "weights of 1 vertices" in msgs["WEIGHTS_RENORMALISED"]
    assert "weights of 1 vertices sum to 0" in msgs["WEIGHTS_ZERO"]


def test_weights_are_divided_by_their_sum_in_float64_bit_for_bit(tmp_path):
    """Oracle: numpy's own row sums and division in float64, rounded once to float32; over more than one chunk of
    the loader, a zero row in the second."""
    from viewer.io.gltf import VERTEX_CHUNK

    v = VERTEX_CHUNK + 1000
    w = np.random.default_rng(8).random((v, 4)).astype(np.float32)
    w[VERTEX_CHUNK + 5] = 0
    s = load_scene(skinned(tmp_path, np.tile([0, 1, 0, 1], (v, 1)), w))
    w64 = w.astype(np.float64)
    sums = w64.sum(axis=1)
    expected = (w64 / np.where(sums > 0, sums, 1.0)[:, None]).astype(np.float32)
    expected[VERTEX_CHUNK + 5] = [1, 0, 0, 0]
    np.testing.assert_array_equal(s.meshes[0].primitives[0].weights, expected)
    assert {w.code for w in s.warnings} >= {"WEIGHTS_RENORMALISED", "WEIGHTS_ZERO"}


def test_a_normal_off_unit_length_past_the_first_chunk_is_renormalised(tmp_path):
    from viewer.io.gltf import VERTEX_CHUNK

    v = VERTEX_CHUNK + 500
    unit = np.tile(np.float32([0, 0, 1]), (v, 1))

    def loaded(length, name):
        n = unit.copy()
        n[VERTEX_CHUNK + 7, 2] = length
        b = GltfBuilder()
        b.json["meshes"] = [{"primitives": [{"attributes": {
            "POSITION": b.add_accessor(np.random.default_rng(9).random((v, 3)).astype(np.float32)),
            "NORMAL": b.add_accessor(n, bounds=False)}, "mode": 0}]}]
        b.json["nodes"] = [{"mesh": 0}]
        b.write(tmp_path / name)
        return load_scene(tmp_path / name)

    s = loaded(3.0, "off.glb")
    assert "1 normals were not unit length" in {w.code: w.message for w in s.warnings}["NORMALS_RENORMALISED"]
    np.testing.assert_array_equal(s.meshes[0].primitives[0].normals, unit)
    assert "NORMALS_RENORMALISED" not in {w.code for w in loaded(1.0005, "within.glb").warnings}  # tolerance 1e-3


def test_joints_keep_the_files_values_and_a_zero_weight_row_is_rebound_in_a_copy(tmp_path):
    from viewer.io.gltf import VERTEX_CHUNK

    v = VERTEX_CHUNK + 10
    joints = np.tile(np.uint16([1, 0, 1, 0]), (v, 1))
    w = np.tile(np.float32([0.5, 0.5, 0, 0]), (v, 1))
    clean = load_scene(skinned(tmp_path, joints, w, name="clean.glb")).meshes[0].primitives[0]
    np.testing.assert_array_equal(clean.joints, joints)
    assert clean.joints.dtype == np.uint16
    w[VERTEX_CHUNK + 3] = 0
    zero = load_scene(skinned(tmp_path, joints, w, name="zero.glb")).meshes[0].primitives[0]
    expected = joints.copy()
    expected[VERTEX_CHUNK + 3] = 0
    np.testing.assert_array_equal(zero.joints, expected)


def test_more_than_four_influences_reduced(tmp_path):
    joints = [[0, 1, 2, 3, 4, 5, 6, 7]]
    weights = [[0.05, 0.3, 0.05, 0.1, 0.2, 0.05, 0.2, 0.05]]
    s = load_scene(skinned(tmp_path, joints, weights, n_joints=8))
    p = s.meshes[0].primitives[0]
    assert p.joints.shape == (1, 4)
    np.testing.assert_array_equal(p.joints[0], [1, 4, 6, 3])
    np.testing.assert_allclose(p.weights[0], np.array([0.3, 0.2, 0.2, 0.1]) / 0.8, rtol=1e-6)
    assert "INFLUENCES_REDUCED" in codes(s)


def test_negative_weight_and_joint_out_of_range(tmp_path):
    with pytest.raises(PsdError, match=r"vertex 1 .*negative"):
        load_scene(skinned(tmp_path, [[0, 1, 0, 0]] * 2, [[1, 0, 0, 0], [1.2, -0.2, 0, 0]]))
    with pytest.raises(PsdError, match=r"vertex 1 .*joint 5.*2 joints") as e:
        load_scene(skinned(tmp_path, [[0, 0, 0, 0], [5, 0, 0, 0]], [[1, 0, 0, 0]] * 2))
    assert "JOINTS_0" in str(e.value)


def test_skin_faults(tmp_path):
    b = triangle_builder()
    b.json["nodes"] += [{}, {}]
    b.json["skins"] = [{"joints": [1, 1]}]
    b.write(tmp_path / "dup.glb")
    with pytest.raises(PsdError, match=r"lists node 1 twice") as e:
        load_scene(tmp_path / "dup.glb")
    assert "/skins/0/joints/1" in str(e.value)
    b.json["skins"] = [{"joints": [1, 2], "inverseBindMatrices": b.add_accessor(np.eye(4)[None], matrix=True)}]
    b.write(tmp_path / "ibm.glb")
    with pytest.raises(PsdError, match=r"2 joints but 1 inverse bind matrices"):
        load_scene(tmp_path / "ibm.glb")


def test_morph_target_count_mismatch_names_both_counts(tmp_path):
    b = GltfBuilder()
    pos = b.add_accessor(np.zeros((3, 3), np.float32))
    d = b.add_accessor(np.zeros((3, 3), np.float32))
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": d}] * 2},
                                        {"attributes": {"POSITION": pos}, "targets": [{"POSITION": d}]}]}]
    b.write(tmp_path / "m.glb")
    with pytest.raises(PsdError, match=r"primitive 1 has 1 morph targets but primitive 0 has 2"):
        load_scene(tmp_path / "m.glb")
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": d}]}],
                         "weights": [0, 0]}]
    b.write(tmp_path / "w.glb")
    with pytest.raises(PsdError, match=r"2 default weights but 1 morph targets"):
        load_scene(tmp_path / "w.glb")


def test_node_cycle_two_parents_and_rotation(tmp_path):
    for nodes, pattern in [([{"children": [1]}, {"children": [2]}, {"children": [1]}], "two parents"),
                           ([{"children": [1]}, {"children": [0]}], r"cycle: (0 -> 1 -> 0|1 -> 0 -> 1)"),
                           ([{"children": [0]}], "itself")]:
        with pytest.raises(PsdError, match=pattern):
            load_scene(write_gltf(tmp_path, {"nodes": nodes}))
    s = load_scene(write_gltf(tmp_path, {"nodes": [{"rotation": [0, 0, 2, 0]}, {"rotation": [0, 0, 0, 1]}]}))
    np.testing.assert_array_equal(s.nodes[0].rotation, [0, 0, 1, 0])
    assert codes(s) == ["ROTATION_NORMALISED"]
    assert s.roots == [0, 1]  # no scene: every parentless node


def test_long_chain_is_not_recursive(tmp_path):
    n = 5000  # deeper than Python's recursion limit
    nodes = [{"children": [i + 1]} for i in range(n - 1)] + [{}]
    s = load_scene(write_gltf(tmp_path, {"nodes": nodes}))
    assert s.nodes[-1].parent == n - 2 and s.roots == [0]


def test_animation_faults(tmp_path):
    times = np.array([0.0, 1.0, 1.0], np.float32)
    vals = np.zeros((3, 3), np.float32)
    blob = times.tobytes() + vals.tobytes()
    doc = {"nodes": [{}], "bufferViews": [{"buffer": 0, "byteLength": 12}, {"buffer": 0, "byteOffset": 12,
                                                                             "byteLength": 36}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "SCALAR"},
                         {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"}],
           "animations": [{"samplers": [{"input": 0, "output": 1}],
                           "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}]}]}
    with pytest.raises(PsdError, match=r"time 2 is 1.0 after 1.0, expected strictly increasing"):
        load_scene(write_gltf(tmp_path, doc, blob))
    doc["animations"][0]["samplers"][0]["interpolation"] = "CUBICSPLINE"
    blob = np.array([0.0, 1.0, 2.0], np.float32).tobytes() + vals.tobytes()
    with pytest.raises(PsdError, match=r"3 keyframes need 9"):
        load_scene(write_gltf(tmp_path, doc, blob))


def test_json_container_faults(tmp_path):
    (tmp_path / "bom.gltf").write_bytes(b"\xef\xbb\xbf" + b'{"asset": {"version": "2.0"}}')
    with pytest.raises(PsdError, match="byte order mark"):
        load_scene(tmp_path / "bom.gltf")
    (tmp_path / "deep.gltf").write_text('{"asset": {"version": "2.0"}, "extras": ' + "[" * 100000 + "]" * 100000
                                        + "}")
    with pytest.raises(PsdError, match="nesting"):
        load_scene(tmp_path / "deep.gltf")
    (tmp_path / "d70.gltf").write_text('{"asset": {"version": "2.0"}, "extras": ' + "[" * 70 + "]" * 70 + "}")
    with pytest.raises(PsdError, match="deeper than 64"):
        load_scene(tmp_path / "d70.gltf")
    (tmp_path / "nan.gltf").write_text('{"asset": {"version": "2.0"}, "nodes": [{"translation": [NaN, 0, 0]}]}')
    with pytest.raises(PsdError, match="NaN"):
        load_scene(tmp_path / "nan.gltf")
    with pytest.raises(PsdError, match="cannot open"):
        load_scene(tmp_path / "missing.glb")
    with pytest.raises(PsdError, match="over the limit"):
        load_scene(tmp_path / "bom.gltf", limits=Limits(max_file_bytes=10))


def test_glb_unknown_chunk_ignored_and_bin_padding(tmp_path):
    glb = bytearray(triangle_builder().to_glb())
    extra = struct.pack("<I4s", 4, b"XTRA") + b"\0" * 4
    glb += extra
    struct.pack_into("<I", glb, 8, len(glb))
    (tmp_path / "x.glb").write_bytes(bytes(glb))
    s = load_scene(tmp_path / "x.glb")
    assert codes(s) == ["GLB_UNKNOWN_CHUNK"]


def test_extensions_required(tmp_path):
    doc = {"extensionsRequired": ["KHR_draco_mesh_compression"], "extensionsUsed": ["KHR_draco_mesh_compression"]}
    with pytest.raises(PsdError, match="KHR_draco_mesh_compression") as e:
        load_scene(write_gltf(tmp_path, doc))
    assert "/extensionsRequired/0" in str(e.value)
    s = load_scene(write_gltf(tmp_path, {"extensionsRequired": ["KHR_materials_variants"]}))
    assert codes(s) == ["EXTENSION_REQUIRED_IGNORED"]


def test_base_color(tmp_path):
    b = triangle_builder()
    b.json["materials"] = [{"pbrMetallicRoughness": {"baseColorFactor": [0.25, 0.5, 0.75, 1.0]}}]
    b.json["meshes"][0]["primitives"][0]["material"] = 0
    b.write(tmp_path / "c.glb")
    assert load_scene(tmp_path / "c.glb").meshes[0].primitives[0].base_color == (0.25, 0.5, 0.75, 1.0)


# ---------------------------------------------------------------------------------------------------- URIs
def external_doc(uri: str) -> dict:
    return {"buffers": [{"byteLength": 36, "uri": uri}],
            "bufferViews": [{"buffer": 0, "byteLength": 36}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}]}


def test_relative_uri_with_percent_encoding_loads(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "my data.bin").write_bytes(np.ones((3, 3), np.float32).tobytes())
    s = load_scene(write_gltf(tmp_path, external_doc("sub/my%20data.bin")))
    np.testing.assert_array_equal(s.meshes[0].primitives[0].positions, np.ones((3, 3)))


@pytest.mark.parametrize("uri, why", [
    ("../secret.bin", "'..' segments"), ("sub/../../secret.bin", "'..' segments"),
    ("%2e%2e/secret.bin", "'..' segments"), ("..%2fsecret.bin", "'..' segments"), ("SECRET_ABS", "absolute"),
    ("file:///etc/passwd", "schemes"), ("http://example.com/a.bin", "schemes"), ("C:/a.bin", "drive letters"),
    ("\\\\server\\a.bin", "backslashes"), ("link.bin", "outside the asset's folder"),
    ("~/secret.bin", "not found"), ("$HOME/secret.bin", "not found"),  # taken literally, never expanded
    ("data:image/png;base64,AAAA", "media type"), ("data:application/octet-stream,AAAA", "malformed"),
])
def test_uri_escapes_refused(tmp_path, uri, why):
    asset = tmp_path / "asset"
    asset.mkdir()
    secret = tmp_path / "secret.bin"
    secret.write_bytes(b"\0" * 36)
    os.symlink(secret, asset / "link.bin")
    if uri == "SECRET_ABS":
        uri = os.fspath(secret)
    with pytest.raises(PsdError) as e:
        load_scene(write_gltf(asset, external_doc(uri)))
    assert "/buffers/0/uri" in str(e.value) and why in str(e.value)


def test_missing_buffer_file_names_uri(tmp_path):
    with pytest.raises(PsdError, match=r"'gone.bin' not found") as e:
        load_scene(write_gltf(tmp_path, external_doc("gone.bin")))
    assert "/buffers/0/uri" in str(e.value)


def _morphed(tmp_path, targets, name="m.glb", **extra):
    """A point mesh with the given POSITION targets, each its own accessor (the builder lays them out one after
    another, as writers of large rigs do)."""
    b = GltfBuilder()
    pos = b.add_accessor(np.random.default_rng(1).random((len(targets[0]), 3)).astype(np.float32))
    ids = [b.add_accessor(np.asarray(t, np.float32), bounds=False) for t in targets]
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": pos}, "mode": 0,
                                         "targets": [{"POSITION": i} for i in ids]}]}]
    b.json["nodes"] = [{"mesh": 0}]
    b.json.update(extra)
    b.write(tmp_path / name)
    return tmp_path / name, ids


def test_morph_targets_laid_out_in_a_row_are_checked_in_one_pass_with_the_same_ranges(tmp_path, monkeypatch):
    """Oracle: each target's own value_range, and the loader with the one-pass measurement switched off."""
    from viewer.core.geometry import value_range
    from viewer.io import gltf_accessors

    rng = np.random.default_rng(2)
    targets = [rng.normal(scale=0.01, size=(3000, 3)).astype(np.float32) for _ in range(5)]
    path, ids = _morphed(tmp_path, targets)
    measured = []
    real = gltf_accessors.AccessorReader.measure_ranges

    def spy(self, indices):
        real(self, indices)
        measured.extend(i for i in indices if i in self._ranges)

    monkeypatch.setattr(gltf_accessors.AccessorReader, "measure_ranges", spy)
    scene = load_scene(path)
    assert measured == ids  # the blocked pass took all five
    got = [t.largest for t in scene.meshes[0].primitives[0].targets]
    assert got == [max(-value_range(t)[0], value_range(t)[1]) for t in targets]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_bad_value_found_by_the_one_pass_check_is_refused_as_before(tmp_path, monkeypatch, bad):
    from viewer.io import gltf_accessors

    rng = np.random.default_rng(3)
    targets = [rng.normal(scale=0.01, size=(3000, 3)).astype(np.float32) for _ in range(4)]
    targets[2][1234, 1] = bad
    path, ids = _morphed(tmp_path, targets)
    with pytest.raises(PsdError) as blocked:
        load_scene(path)
    monkeypatch.setattr(gltf_accessors.AccessorReader, "measure_ranges", lambda self, indices: None)
    with pytest.raises(PsdError) as alone:
        load_scene(path)
    assert str(blocked.value) == str(alone.value)
    assert f"accessor {ids[2]} element 1234 is" in str(blocked.value) and "expected finite" in str(blocked.value)


def test_targets_not_laid_out_at_one_step_are_checked_one_by_one(tmp_path):
    """Targets whose accessors are interleaved with other data, or one accessor named by two targets: the loader
    falls back to one pass each, with the same results and refusals."""
    rng = np.random.default_rng(5)
    t = [rng.normal(scale=0.01, size=(500, 3)).astype(np.float32) for _ in range(3)]
    b = GltfBuilder()
    pos = b.add_accessor(rng.random((500, 3)).astype(np.float32))
    a0 = b.add_accessor(t[0], bounds=False)
    b.add_accessor(np.zeros((7, 3), np.float32), bounds=False)  # something else between the targets
    a1 = b.add_accessor(t[1], bounds=False)
    a2 = b.add_accessor(t[2], bounds=False)
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": pos}, "mode": 0,
                                         "targets": [{"POSITION": a0}, {"POSITION": a1}, {"POSITION": a2},
                                                     {"POSITION": a1}]}]}]
    b.json["nodes"] = [{"mesh": 0}]
    b.write(tmp_path / "gaps.glb")
    prim = load_scene(tmp_path / "gaps.glb").meshes[0].primitives[0]
    np.testing.assert_array_equal([p.position for p in prim.targets], [t[0], t[1], t[2], t[1]])
    assert [p.largest for p in prim.targets] == [float(np.abs(x).max()) for x in (t[0], t[1], t[2], t[1])]
