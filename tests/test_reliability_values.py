"""Issue 20, values: every number that goes into a float32 accessor checked (a sculpt coordinate of 1e39 crashed the
save of ``example add``), non-finite or overflowing TRS values refused with their pointer (a rotation of
``[1e308, 0, 0, 1]`` was "normalised" to zeros: *silent loss*), a singular node transform posed and rendered (a
*traceback* in the normal matrix), and the result-size warning the docs promise (*absurd*).
"""

from __future__ import annotations

import shutil
import struct

import numpy as np
import pytest

from cli_fuzz import join_glb, split_glb
from rig_factory import write_chain_rig
from test_reliability_cli import one_error, ours_only, run
from viewer import paths
from viewer.core.skinning import normal_matrix, transform_normals
from viewer.errors import PsdError
from viewer.io.gltf_builder import GltfBuilder
from viewer.io.gltf_document import GltfDocument

SAMPLES = paths.assets_dir() / "samples"
CUBE = SAMPLES / "AnimatedMorphCube" / "glTF-Binary" / "AnimatedMorphCube.glb"  # unskinned, a node scale of 100
PRIMITIVES = SAMPLES / "MorphPrimitivesTest" / "glTF-Binary" / "MorphPrimitivesTest.glb"  # unskinned, 1.41 units


def node_edited(tmp_path, source, name, **node) -> str:
    doc, rest = split_glb(source.read_bytes())
    for key in ("rotation", "scale", "translation", "matrix"):
        doc["nodes"][0].pop(key, None)
    doc["nodes"][0].update(node)
    out = tmp_path / name
    out.write_bytes(join_glb(doc, rest))
    return str(out)


# ------------------------------------------------------------------------------ traceback: a singular transform
@pytest.mark.parametrize("node", [{"scale": [0.0, 0.0, 0.0]}, {"scale": [1.0, 0.0, 1.0]},
                                  {"matrix": [1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}],
                         ids=["zero scale", "flattened", "singular matrix"])
def test_traceback_a_singular_node_transform_on_an_unskinned_mesh_poses(tmp_path, capsys, node):
    """LinAlgError('Singular matrix') in the normal matrix of psd pose and psd render."""
    rig = node_edited(tmp_path, CUBE, "singular.glb", **node)
    code, _, err = run(capsys, "pose", rig, "--vertices", tmp_path / "v.npy")
    assert code == 0, err
    assert np.isfinite(np.load(tmp_path / "v.npy")).all()


@pytest.mark.gl
def test_traceback_a_singular_node_transform_on_an_unskinned_mesh_renders(tmp_path, capsys):
    rig = node_edited(tmp_path, CUBE, "flat.glb", scale=[1.0, 0.0, 1.0])
    code, _, err = run(capsys, "render", rig, "--out", tmp_path / "r.png", "--size", "64x64")
    assert code == 0, err
    assert (tmp_path / "r.png").is_file()


def test_the_normal_matrix_is_the_inverse_transpose_up_to_scale_and_exists_when_singular():
    rng = np.random.default_rng(20)
    normals = rng.normal(size=(50, 3))
    for _ in range(20):
        m = np.eye(4)
        m[:3, :3] = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-4, 4)
        want = normals @ np.linalg.inv(m[:3, :3])  # (M^-T n) as rows
        want /= np.linalg.norm(want, axis=1, keepdims=True)
        np.testing.assert_allclose(transform_normals(normal_matrix(m), normals), want, atol=2e-5)
    flat = np.diag([1.0, 0.0, 1.0, 1.0])  # a mesh flattened onto y = 0: every normal is ±y
    got = transform_normals(normal_matrix(flat), normals)
    np.testing.assert_allclose(np.abs(got[:, 1]), 1.0, atol=1e-6)
    assert not transform_normals(normal_matrix(np.diag([0.0, 0.0, 0.0, 1.0])), normals).any()


# ------------------------------------------------------------------------------ silent loss: TRS overflow
@pytest.mark.parametrize("rotation", [[1e308, 0.0, 0.0, 1.0], [0.0, -1e10, 0.0, 1.0]])
def test_silent_loss_an_overflowing_rotation_is_refused_with_its_pointer(tmp_path, capsys, rotation):
    """[1e308, 0, 0, 1] was 'normalised' to (0, 0, 0, 0): the node lost its rotation, with only a warning."""
    rig = node_edited(tmp_path, CUBE, "rot.glb", rotation=rotation)
    code, _, err = run(capsys, "pose", rig, "--vertices", tmp_path / "v.npy")
    line = one_error(code, err)
    assert "node 0 rotation holds" in line and "expected a unit quaternion [x, y, z, w]" in line
    assert "/nodes/0/rotation" in line and not (tmp_path / "v.npy").exists()


def test_silent_loss_a_non_unit_rotation_within_range_is_still_normalised_with_a_warning(tmp_path, capsys):
    rig = node_edited(tmp_path, CUBE, "rot2.glb", rotation=[0.0, 0.0, 0.0, 2.0])
    code, _, err = run(capsys, "pose", rig, "--vertices", tmp_path / "v.npy")
    assert code == 0 and any("ROTATION_NORMALISED: rotation had length 2" in w for w in ours_only(err))


def test_silent_loss_an_overflowing_rotation_key_is_refused_with_its_pointer(tmp_path, capsys):
    rig = tmp_path / "keys.glb"
    write_chain_rig(rig, rotation_animation=(2, np.array([0.0, 1.0]), np.array([[0, 0, 0, 1], [0, 0, 1e30, 1.0]])))
    code, _, err = run(capsys, "pose", rig, "--animation", "0", "--time", "0.5", "--vertices", tmp_path / "v.npy")
    line = one_error(code, err)
    assert "(rotation) holds 1e+30 (element 1)" in line and "/animations/0/samplers/0/output" in line


def test_memory_a_key_at_1e30_seconds_is_refused_at_load(tmp_path, capsys):
    """A key at 1e30 s asked psd render --fps for 2.4e31 frames (5.8 GB before 'out of memory')."""
    rig = tmp_path / "long.glb"
    write_chain_rig(rig, rotation_animation=(2, np.array([0.0, 1e30]), np.array([[0, 0, 0, 1.0], [0, 0, 1, 1]])))
    code, _, err = run(capsys, "info", rig)
    line = one_error(code, err)
    assert "keyframe times) holds 1e+30" in line and "seconds: expected a clip's length" in line


# ------------------------------------------------------------------------------ traceback: float32 overflow
def test_traceback_a_float_beyond_float32_is_refused_naming_what_is_written():
    """A float64 of 1e39 became infinity in the float32 accessor, and json.dumps raised 'out of range float'."""
    doc = GltfDocument(paths.bundled_rig("arm"))
    deltas = np.zeros((10, 3))
    deltas[7, 1] = 1e39
    with pytest.raises(PsdError, match=r"cannot store accessor 'psd: example smile POSITION': element 7 holds 1e\+39, "
                                       r"which is beyond float32's range") as info:
        doc.append_accessor(deltas, name="example smile POSITION")
    assert info.value.file == str(doc.path)
    mine = doc.append_accessor(np.zeros((10, 3)), name="example smile POSITION")
    deltas[7, 1] = np.nan
    with pytest.raises(PsdError, match=r"element 7 holds nan, which is not a number"):
        doc.overwrite_accessor(mine, deltas)
    assert not doc.read_floats(mine).any()  # nothing was written over it


def test_the_builder_refuses_a_finite_value_float32_cannot_hold_but_writes_nan_given_as_nan():
    builder = GltfBuilder()
    with pytest.raises(PsdError, match=r"accessor 0 \('POSITION'\): element 1 holds -4e\+38"):
        builder.add_accessor(np.array([[0.0, 0, 0], [0, -4e38, 0]]), name="POSITION")
    with pytest.raises(PsdError, match="beyond float32's range"):
        builder.add_accessor(np.eye(4)[None] * 1e300, matrix=True)
    index = builder.add_accessor(np.array([[np.nan, 0, 0]], np.float32), bounds=False)  # a loader test's bad file
    assert index == 0 and builder.json["accessors"][0]["count"] == 1


def test_traceback_a_sculpt_coordinate_beyond_float32_is_refused_naming_the_vertex(tmp_path, capsys):
    rig = tmp_path / "arm.glb"
    shutil.copy(paths.bundled_rig("arm"), rig)
    from viewer.io.rigs import load_rig

    sculpt = load_rig(str(rig)).geometry.positions.astype(np.float64)
    sculpt[5, 0] = 1e39
    np.save(tmp_path / "huge.npy", sculpt)
    code, _, err = run(capsys, "example", "add", rig, "e", "--pose", "elbow=30", "--sculpt", tmp_path / "huge.npy")
    line = one_error(code, err)
    assert "vertex 5 of the sculpt is at [1e+39" in line and "option --sculpt" in line
    assert rig.read_bytes() == paths.bundled_rig("arm").read_bytes()


# ------------------------------------------------------------------------------ absurd: the result-size warning
def with_target_delta(tmp_path, delta: float) -> str:
    doc, rest = split_glb(PRIMITIVES.read_bytes())
    accessor = doc["accessors"][doc["meshes"][0]["primitives"][0]["targets"][0]["POSITION"]]
    view = doc["bufferViews"][accessor["bufferView"]]
    blob = bytearray(rest)
    struct.pack_into("<3f", blob, 8 + view.get("byteOffset", 0) + accessor.get("byteOffset", 0), delta, 0.0, 0.0)
    accessor["max"][0] = max(accessor["max"][0], delta)
    out = tmp_path / "delta.glb"
    out.write_bytes(join_glb(doc, bytes(blob)))
    return str(out)


def test_absurd_a_morph_delta_far_larger_than_the_mesh_is_warned(tmp_path, capsys):
    """A delta of 1000 on a 1.4-unit mesh (mesh weight 0.5) spread its vertices over 500 units, with no warning:
    the world rest size was measured with the morph targets applied."""
    code, _, err = run(capsys, "pose", with_target_delta(tmp_path, 1000.0), "--vertices", tmp_path / "v.npy")
    assert code == 0, err
    warnings = ours_only(err)
    assert len(warnings) == 1 and "the morph targets at these weights move vertices up to 500 scene units" in \
        warnings[0] and "354x the mesh's size" in warnings[0]


def test_absurd_a_morph_delta_of_the_mesh_size_is_not_warned(tmp_path, capsys):
    code, _, err = run(capsys, "pose", with_target_delta(tmp_path, 1.0), "--vertices", tmp_path / "v.npy")
    assert code == 0 and ours_only(err) == []
