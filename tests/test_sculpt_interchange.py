"""What a DCC round trip (Blender, ZBrush) does to a sculpt, and what ``psd`` says about it: a Z-up export refused
naming the setting, a wrong vertex count explained from the numbers, OBJ with its UVs and textures out, a shape key
(an existing morph target) made an example, and the pose space kept where Blender keeps extras (scene extras).

Oracles: the transforms are written here (a quarter turn about X, welded or split vertex lists); the OBJ is read
back by a parser written here; texture bytes are compared with the file's own image.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from cli_fuzz import join_glb, split_glb
from cli_runner import refused, run
from viewer import paths
from viewer.commands.main import main
from viewer.io.rigs import load_rig

FIGURE = paths.assets_dir() / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb"
MORPHS = paths.assets_dir() / "samples" / "MorphPrimitivesTest" / "glTF-Binary" / "MorphPrimitivesTest.glb"
ROBOT = paths.assets_dir() / "samples" / "RobotExpressive" / "RobotExpressive.glb"




@pytest.fixture
def knee(tmp_path, capsys):
    rig = tmp_path / "figure.glb"
    shutil.copy(FIGURE, rig)
    run(capsys, "axis", "add", rig, "knee_L", "--joint", "leg_joint_L_2", "--rotation-axis", "-1,0,0", "--min", "0",
        "--max", "120")
    posed = tmp_path / "posed.npy"
    run(capsys, "pose", rig, "--pose", "knee_L=100", "--vertices", posed)
    return rig, np.load(posed).astype(np.float64)


def test_a_z_up_export_is_refused_naming_the_export_setting(knee, tmp_path, capsys):
    rig, shown = knee
    before = rig.read_bytes()
    sculpt = shown.copy()
    sculpt[shown[:, 1] > 0.3, 2] += 0.01
    for turn in (np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]), np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])):
        np.save(tmp_path / "zup.npy", sculpt @ turn.T)  # Blender's Forward Y, Up Z: (x, y, z) -> (x, -z, y)
        line = refused(capsys, "example", "add", rig, "k", "--pose", "knee_L=100", "--sculpt", tmp_path / "zup.npy")
        assert "90 degrees about X" in line and "Up Y" in line and "zup.npy" in line
    assert rig.read_bytes() == before
    np.save(tmp_path / "ok.npy", sculpt)  # the same sculpt Y-up is accepted
    run(capsys, "example", "add", rig, "k", "--pose", "knee_L=100", "--sculpt", tmp_path / "ok.npy")


def test_a_wrong_vertex_count_says_its_likely_cause(knee, tmp_path, capsys):
    rig, shown = knee
    welded = np.unique(np.round(shown, 6), axis=0)  # Merge by Distance: the seams' duplicates gone
    assert len(welded) < len(shown)
    np.save(tmp_path / "welded.npy", welded)
    line = refused(capsys, "example", "add", rig, "k", "--pose", "knee_L=100", "--sculpt", tmp_path / "welded.npy")
    assert f"{len(welded)} vertices" in line and "fewer" in line and "Merge by Distance" in line
    split = np.repeat(shown, 3, axis=0)  # a glTF export split at every flat-shaded face
    np.save(tmp_path / "split.npy", split)
    line = refused(capsys, "example", "add", rig, "k", "--pose", "knee_L=100", "--sculpt", tmp_path / "split.npy")
    assert "many more" in line and "Shade Smooth" in line


def test_a_sculpt_holding_another_objects_vertices_too_says_export_the_selection(tmp_path, capsys):
    rig = tmp_path / "robot.glb"
    shutil.copy(ROBOT, rig)
    run(capsys, "axis", "add", rig, "smile", "--min", "0", "--max", "1", "--mesh", "Head")
    r = load_rig(rig)
    other = next(sum(len(p.positions) for p in r.scene.meshes[r.scene.nodes[n].mesh].primitives)
                 for n in r.scene.mesh_nodes() if n != r.mesh_node)
    extra = np.zeros((r.vertex_count + other, 3))
    extra[:, 0] = np.arange(len(extra))
    np.save(tmp_path / "two.npy", extra)
    line = refused(capsys, "example", "add", rig, "s", "--pose", "smile=1", "--sculpt", tmp_path / "two.npy")
    assert f"{other} more, another object's worth" in line and "selection" in line


def read_obj_here(path):
    """v, vt and f (with their vt indices) of an OBJ, and its mtllib and usemtl lines, by a parser written here."""
    v, vt, f, ft, mtl, use = [], [], [], [], None, []
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            v.append([float(x) for x in parts[1:4]])
        elif parts[0] == "vt":
            vt.append([float(x) for x in parts[1:3]])
        elif parts[0] == "f":
            f.append([int(x.split("/")[0]) - 1 for x in parts[1:]])
            ft.append([int(x.split("/")[1]) - 1 for x in parts[1:]] if "/" in parts[1] else None)
        elif parts[0] == "mtllib":
            mtl = parts[1]
        elif parts[0] == "usemtl":
            use.append(parts[1])
    return np.array(v), np.array(vt), np.array(f), ft, mtl, use


def test_pose_obj_keeps_uvs_and_the_texture_without_changing_the_vertices(tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "posed.obj"
    text = run(capsys, "pose", MORPHS, "--obj", out)
    rig = load_rig(MORPHS)
    v, vt, f, ft, mtl, use = read_obj_here(out)
    assert len(v) == rig.vertex_count and len(vt) == rig.vertex_count and len(f) == len(rig.geometry.indices)
    np.testing.assert_allclose(vt[:, 0], rig.geometry.uv[:, 0], atol=1e-7)
    np.testing.assert_allclose(vt[:, 1], 1.0 - rig.geometry.uv[:, 1], atol=1e-7)  # OBJ's v runs up
    assert all(a == b for a, b in zip(f.tolist(), [t for t in ft]))  # vt index = v index: one-to-one
    assert mtl == "posed.mtl" and use and "posed.mtl" in text
    library = (tmp_path / mtl).read_text()
    image_name = next(line.split()[1] for line in library.splitlines() if line.startswith("map_Kd"))
    with Image.open(tmp_path / image_name) as im:
        np.testing.assert_array_equal(np.asarray(im.convert("RGBA")), rig.geometry.textures[0].image)
    # the positions are the posed mesh's, in its order: the vertex order is the contract
    np.testing.assert_allclose(v, rig.deform(), atol=1e-6)


def test_a_shape_key_becomes_an_example(tmp_path, capsys):
    """A Blender rigger sculpts correctives as shape keys: --target makes an existing morph target the example."""
    rig = tmp_path / "morphs.glb"
    shutil.copy(MORPHS, rig)
    run(capsys, "axis", "add", rig, "puff", "--min", "0", "--max", "1")
    names = load_rig(rig).geometry.target_names
    out = run(capsys, "example", "add", rig, "puffed", "--pose", "puff=1", "--target", names[0])
    assert "target 0" in out
    r = load_rig(rig)
    np.testing.assert_allclose(r.corrective({"puff": 1.0}), r.geometry.targets[0], atol=1e-6)
    assert np.abs(r.corrective({"puff": 0.0})).max() < 1e-6
    assert "no morph target" in refused(capsys, "example", "add", rig, "x", "--pose", "puff=0.5", "--target", "nope")
    assert "--sculpt FILE or --target" in refused(capsys, "example", "add", rig, "x", "--pose", "puff=0.5")


def test_a_shape_key_example_keeps_its_helper_joint_offsets(knee, tmp_path, capsys):
    knee = knee[0]
    """--target with --helper: the helper's offset is the example's, as with a sculpt (it was dropped)."""
    from scipy.spatial.transform import Rotation

    run(capsys, "pose", knee, "--pose", "knee_L=60", "--vertices", tmp_path / "at60.npy")
    np.save(tmp_path / "at60.npy", np.load(tmp_path / "at60.npy") + [0.0, 0.0, 0.01])
    run(capsys, "example", "add", knee, "knee_60", "--pose", "knee_L=60", "--sculpt", tmp_path / "at60.npy")
    names = load_rig(knee).geometry.target_names
    run(capsys, "example", "add", knee, "knee_90", "--pose", "knee_L=90", "--target", names[-1],
        "--helper", "leg_joint_L_3=20,0,0")
    rig = load_rig(knee)
    (example,) = [e for e in rig.pose_space.examples if e.name == "knee_90"]
    assert len(example.helpers) == 1 and example.helpers[0].joint == rig.joint_index("leg_joint_L_3")
    np.testing.assert_allclose(Rotation.from_quat(example.helpers[0].rotation).as_euler("xyz", degrees=True),
                               [20.0, 0.0, 0.0], atol=1e-9)


def test_a_pose_space_only_in_scene_extras_is_read_and_renumbered_nodes_found_by_name(knee, tmp_path, capsys):
    """After a Blender export: the root's extras are gone, the scene's kept (version 2 writes both), and the nodes
    renumbered. The rig is still a rig, with a warning that says so."""
    rig, shown = knee
    sculpt = shown.copy()
    sculpt[shown[:, 1] > 0.3, 2] += 0.01
    np.save(tmp_path / "s.npy", sculpt)
    run(capsys, "example", "add", rig, "k100", "--pose", "knee_L=100", "--sculpt", tmp_path / "s.npy")
    run(capsys, "mirror", rig)  # a second driver: version 2
    doc, rest = split_glb(rig.read_bytes())
    assert doc["scenes"][0]["extras"]["psd"]["version"] == 2
    expected = load_rig(rig).deform({"knee_L": 100.0, "knee_R": 40.0})
    del doc["extras"]["psd"]
    # renumber: a new empty node in front, every index moved by one (as Blender's exporter reorders nodes)
    n = len(doc["nodes"])
    shift = lambda i: i + 1  # noqa: E731
    for node in doc["nodes"]:
        if "children" in node:
            node["children"] = [shift(c) for c in node["children"]]
    doc["nodes"].insert(0, {"name": "blender_root_helper"})
    for skin in doc["skins"]:
        skin["joints"] = [shift(j) for j in skin["joints"]]
        if "skeleton" in skin:
            skin["skeleton"] = shift(skin["skeleton"])
    for scene in doc["scenes"]:
        scene["nodes"] = [shift(x) for x in scene["nodes"]]
    for anim in doc.get("animations", []):
        for ch in anim["channels"]:
            ch["target"]["node"] = shift(ch["target"]["node"])
    assert len(doc["nodes"]) == n + 1
    moved = tmp_path / "from_blender.glb"
    moved.write_bytes(join_glb(doc, rest))
    code = main(["info", str(moved)])
    out, err = capsys.readouterr()
    assert code == 0 and "2 drivers" in out
    loaded = load_rig(moved)
    codes = {w.code for w in loaded.warnings}
    assert {"RIG_IN_SCENE_EXTRAS", "RIG_NODE_REFOUND"} <= codes
    np.testing.assert_allclose(loaded.deform({"knee_L": 100.0, "knee_R": 40.0}), expected, atol=1e-6)
