"""Authoring through the command line on a real sample: an axis on a joint, a posed sculpt inverted into an
example, PSD reproducing the sculpt at its pose and leaving the default pose alone, the rest of the file kept."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from cli_fuzz import split_glb
from rig_factory import flat_pose_space
from viewer import paths
from viewer.commands.main import main
from viewer.io.rigs import load_rig

FIGURE = paths.assets_dir() / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


def test_a_posed_sculpt_becomes_an_example_that_reproduces_it(tmp_path, capsys):
    rig_path = tmp_path / "figure.glb"
    shutil.copy(FIGURE, rig_path)
    before, _ = split_glb(FIGURE.read_bytes())
    run(capsys, "axis", "add", rig_path, "knee_L", "--joint", "leg_joint_L_2", "--rotation-axis", "0,0,1",
        "--min", "0", "--max", "120")
    run(capsys, "pose", rig_path, "--pose", "knee_L=90", "--obj", tmp_path / "posed.obj")
    lines = [ln for ln in (tmp_path / "posed.obj").read_text().splitlines() if ln.startswith("v ")]
    posed = np.array([[float(x) for x in ln.split()[1:]] for ln in lines])
    sculpt = posed.copy()
    sculpt[:, 2] += 0.02 * np.exp(-((posed[:, 1] - 0.25) / 0.1) ** 2)  # the artist's bulge behind the knee
    np.save(tmp_path / "sculpt.npy", sculpt)
    run(capsys, "example", "add", rig_path, "knee_90", "--pose", "knee_L=90", "--sculpt", tmp_path / "sculpt.npy")

    rig = load_rig(str(rig_path))
    diagonal = float(np.linalg.norm(np.ptp(sculpt, axis=0)))
    assert np.abs(rig.deform({"knee_L": 90.0}, mode="psd") - sculpt).max() <= 1e-5 * diagonal
    original = load_rig(str(FIGURE))
    np.testing.assert_allclose(rig.deform(None, mode="psd"), original.deform(None), atol=1e-6 * diagonal)
    after, _ = split_glb(rig_path.read_bytes())
    for key in ("nodes", "skins", "animations", "materials"):
        assert json.dumps(after.get(key)) == json.dumps(before.get(key)), key
    # the scene gains the pose space's copy (version 2, so Blender keeps it), nothing else
    assert after["scenes"][0].pop("extras")["psd"]["version"] == 2 and after["scenes"] == before["scenes"]
    assert len(after["accessors"]) > len(before["accessors"])
    run(capsys, "example", "remove", rig_path, "knee_90")
    assert "targets" not in split_glb(rig_path.read_bytes())[0]["meshes"][0]["primitives"][0]


# ------------------------------------------------------------------------------------------------ helpers
ARM = paths.assets_dir() / "rigs" / "arm.glb"


def posed_vertices(capsys, rig_path, tmp_path, *argv, name="posed.npy"):
    """What ``psd pose --vertices`` writes at a pose (the mesh an artist sculpts on)."""
    out = tmp_path / name
    run(capsys, "pose", rig_path, *argv, "--vertices", out)
    return np.load(out).astype(np.float64)


def bump(points, centre, radius, height, axis=2):
    """A smooth sculpted bulge: the artist's stroke, reproducible in a test."""
    shaped = points.copy()
    d2 = ((points - np.asarray(centre)) ** 2).sum(axis=1)
    shaped[:, axis] += height * np.exp(-d2 / radius ** 2)
    return shaped


def diagonal_of(points):
    return float(np.linalg.norm(np.ptp(points, axis=0)))


# ------------------------------------------------------------------------------------------------ the arm
def test_arm_sculpt_at_a_new_pose_is_reproduced_there_and_nothing_moves_at_the_default(tmp_path, capsys):
    """The arm already has four examples; a fifth sculpted at elbow 100, twist 45 (between them) is inverted
    through the blended skin matrices and reproduced at its pose; the default pose and the other examples' poses
    keep their shapes (cardinal weights 1 there, 0 elsewhere)."""
    rig_path = tmp_path / "arm.glb"
    shutil.copy(ARM, rig_path)
    before = load_rig(str(ARM))
    pose = {"elbow": 100.0, "twist": 45.0}
    posed = posed_vertices(capsys, rig_path, tmp_path, "--pose", "elbow=100", "--pose", "twist=45")
    centre = posed[np.argmax(posed[:, 1])]  # the inside of the bend
    sculpt = bump(posed, centre, 0.15 * diagonal_of(posed), 0.03 * diagonal_of(posed), axis=1)
    np.save(tmp_path / "sculpt.npy", sculpt)
    out = run(capsys, "example", "add", rig_path, "elbow_100_twist_45", "--pose", "elbow=100", "--pose", "twist=45",
              "--sculpt", tmp_path / "sculpt.npy")
    assert "matches the sculpt" in out

    after = load_rig(str(rig_path))
    diagonal = diagonal_of(sculpt)
    assert np.abs(after.deform(pose, mode="psd") - sculpt).max() <= 1e-5 * diagonal
    np.testing.assert_allclose(after.deform(None, mode="psd"), before.deform(None, mode="psd"), atol=1e-6 * diagonal)
    for e in before.pose_space.examples:
        np.testing.assert_allclose(after.deform(dict(e.pose), mode="psd"), before.deform(dict(e.pose), mode="psd"),
                                   atol=1e-5 * diagonal, err_msg=e.name)
    # The stored delta is the inverse-skinned difference: re-skinning rest + delta with SSD gives the sculpt.
    rest = after.geometry.positions.astype(np.float64)
    k = after.example_names.index("elbow_100_twist_45")
    target = after.geometry.targets[after.pose_space.examples[k].target].astype(np.float64)
    reskinned = after.deform(pose, mode="ssd") + _skinned_delta(after, pose, target)
    np.testing.assert_allclose(reskinned, sculpt, atol=1e-5 * diagonal)
    assert np.abs(target).max() > 0.01 * diagonal_of(rest)


# ------------------------------------------------------------------------------------------------ layering
def test_three_layered_examples_each_reproduced_at_its_pose(tmp_path, capsys):
    """Iterative refinement: each sculpt starts from what PSD shows at its pose (earlier examples acting there),
    and after each add every example so far is reproduced exactly at its own pose."""
    rig_path = tmp_path / "figure.glb"
    shutil.copy(FIGURE, rig_path)
    run(capsys, "axis", "add", rig_path, "knee_L", "--joint", "leg_joint_L_2", "--rotation-axis", "0,0,1",
        "--min", "0", "--max", "120")
    # tension shapes the knee (examples at knee and tension together): one driver, so --driver puts it with knee_L
    run(capsys, "axis", "add", rig_path, "tension", "--min", "0", "--max", "1", "--driver", "pose")
    layers = [("knee_60", {"knee_L": 60.0}), ("knee_110", {"knee_L": 110.0}),
              ("knee_110_tense", {"knee_L": 110.0, "tension": 1.0})]
    sculpts = {}
    for n, (name, pose) in enumerate(layers):
        args = [a for k, v in pose.items() for a in ("--pose", f"{k}={v:g}")]
        shown = posed_vertices(capsys, rig_path, tmp_path, *args, name=f"shown_{n}.npy")
        centre = shown[np.argsort(shown[:, 1])[len(shown) // 4 + 40 * n]]
        sculpt = bump(shown, centre, 0.08 * diagonal_of(shown), 0.01 * (n + 1) * diagonal_of(shown), axis=n % 3)
        np.save(tmp_path / f"{name}.npy", sculpt)
        run(capsys, "example", "add", rig_path, name, *args, "--sculpt", tmp_path / f"{name}.npy")
        sculpts[name] = (pose, sculpt)
        rig = load_rig(str(rig_path))
        for done, (p, s) in sculpts.items():
            full = rig.pose_space.complete(p)
            assert np.abs(rig.deform(full, mode="psd") - s).max() <= 1e-5 * diagonal_of(s), (name, done)
    # The third layer sits at the same knee angle as the second: its stored corrective is the whole correction
    # from the skinned mesh (not a difference from the second layer's sculpt).
    rig = load_rig(str(rig_path))
    ssd = rig.deform({"knee_L": 110.0, "tension": 1.0}, mode="ssd")
    assert np.abs(ssd - sculpts["knee_110_tense"][1]).max() > 0.01 * diagonal_of(ssd)
    original = load_rig(str(FIGURE))
    np.testing.assert_allclose(rig.deform(None, mode="psd"), original.deform(None), atol=1e-6 * diagonal_of(ssd))


# ------------------------------------------------------------------------------------------------ rest space
def test_a_rest_space_sculpt_is_stored_as_it_is(tmp_path, capsys):
    """--space rest: the sculpt is the rest-frame shape; the target is sculpt - rest with no inversion, and at
    the pose PSD is the skinning of that shape."""
    rig_path = tmp_path / "arm.glb"
    shutil.copy(ARM, rig_path)
    rest = load_rig(str(ARM)).geometry.positions.astype(np.float64)
    sculpt = bump(rest, rest[np.argmax(rest[:, 1])], 0.2 * diagonal_of(rest), 0.02 * diagonal_of(rest), axis=1)
    obj = tmp_path / "rest_sculpt.obj"
    obj.write_text("".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in sculpt) + "f 1 2 3\n")
    run(capsys, "example", "add", rig_path, "elbow_120", "--pose", "elbow=120", "--sculpt", obj, "--space", "rest")
    rig = load_rig(str(rig_path))
    k = rig.example_names.index("elbow_120")
    target = rig.geometry.targets[rig.pose_space.examples[k].target].astype(np.float64)
    np.testing.assert_allclose(target, sculpt - rest, atol=1e-6)
    # At the pose, the corrected mesh is the SSD of the rest-space sculpt: compare with a rig whose rest
    # positions are the sculpt (same file, the sculpt's deltas applied through psd mode at weight 1).
    pose = {"elbow": 120.0, "twist": 0.0}
    ssd_of_sculpt = rig.deform(pose, mode="ssd") + _skinned_delta(rig, pose, target)
    np.testing.assert_allclose(rig.deform(pose, mode="psd"), ssd_of_sculpt, atol=1e-5 * diagonal_of(rest))


def _skinned_delta(rig, pose, delta):
    """Σ_j w_j M_j applied to a rest-frame delta (linear part only): what skinning does to a corrective."""
    from viewer.core import skeleton
    from viewer.core.inverse_skinning import blended_skin_matrices

    node_pose, _ = rig.node_pose(pose)
    world = skeleton.world_matrices(rig.scene, skeleton.local_matrices(rig.scene, node_pose))
    bones = skeleton.skin_joint_matrices(rig.scene, rig.skin_index, world) if rig.palette is None \
        else rig.palette.matrices(world)
    m = blended_skin_matrices(rig.geometry.joints, rig.geometry.weights, bones)
    return np.einsum("vij,vj->vi", np.asarray(m)[:, :3, :3], delta)


# ------------------------------------------------------------------------------------------------ readers
def test_sculpt_readers_agree_obj_glb_npy(tmp_path, capsys):
    """The same sculpt as OBJ (from psd pose --obj, faces kept), GLB (a node transform applied: world space)
    and .npy gives the same example."""
    from viewer.io.gltf_builder import ARRAY_BUFFER, GltfBuilder
    from viewer.io.sculpts import read_sculpt

    rig_path = tmp_path / "arm.glb"
    shutil.copy(ARM, rig_path)
    run(capsys, "pose", rig_path, "--pose", "elbow=90", "--obj", tmp_path / "posed.obj",
        "--vertices", tmp_path / "posed.npy")
    posed = np.load(tmp_path / "posed.npy").astype(np.float64)
    from_obj = read_sculpt(tmp_path / "posed.obj", len(posed))
    np.testing.assert_allclose(from_obj, posed, atol=1e-6 * diagonal_of(posed))
    faces = [ln for ln in (tmp_path / "posed.obj").read_text().splitlines() if ln.startswith("f ")]
    assert len(faces) == len(load_rig(str(ARM)).geometry.indices) // 3 or len(faces) == len(
        load_rig(str(ARM)).geometry.indices)

    # A GLB whose node is translated and scaled: the reader applies the node's world transform.
    b = GltfBuilder()
    local = (posed - [1.0, 2.0, 3.0]) / 2.0
    b.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": b.add_accessor(local.astype(np.float32),
                                                                                    target=ARRAY_BUFFER)}, "mode": 0}]}]
    b.json["nodes"] = [{"name": "decoy", "mesh": 1}, {"mesh": 0, "translation": [1.0, 2.0, 3.0],
                                                      "scale": [2.0, 2.0, 2.0]}]
    b.json["meshes"].append({"primitives": [{"attributes": {
        "POSITION": b.add_accessor(np.eye(3, dtype=np.float32), target=ARRAY_BUFFER)}, "mode": 0}]})
    b.json["scenes"] = [{"nodes": [0, 1]}]
    b.json["scene"] = 0
    b.write(tmp_path / "sculpt.glb")
    from_glb = read_sculpt(tmp_path / "sculpt.glb", len(posed))  # the node whose vertex count matches
    np.testing.assert_allclose(from_glb, posed, atol=1e-5 * diagonal_of(posed))

    sculpt = bump(posed, posed[0], 0.2 * diagonal_of(posed), 0.02 * diagonal_of(posed))
    np.save(tmp_path / "s.npy", sculpt)
    (tmp_path / "s.obj").write_text("".join(f"v {x:.12g} {y:.12g} {z:.12g}\n" for x, y, z in sculpt))
    for ext in ("npy", "obj"):
        out = tmp_path / f"rig_{ext}.glb"
        run(capsys, "example", "add", rig_path, "elbow_90", "--pose", "elbow=90", "--sculpt", tmp_path / f"s.{ext}",
            "-o", out)
    a, b2 = load_rig(str(tmp_path / "rig_npy.glb")), load_rig(str(tmp_path / "rig_obj.glb"))
    np.testing.assert_allclose(a.geometry.targets[-1], b2.geometry.targets[-1], atol=1e-6)
    assert rig_path.read_bytes() == ARM.read_bytes()  # -o leaves the input alone


def refused(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code != 0, out
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) >= 1 and "Traceback" not in err, err
    return lines[0]


def test_bad_sculpts_are_refused_in_one_line_and_the_rig_is_untouched(tmp_path, capsys):
    rig_path = tmp_path / "arm.glb"
    shutil.copy(ARM, rig_path)
    v = load_rig(str(ARM)).vertex_count
    posed = posed_vertices(capsys, rig_path, tmp_path, "--pose", "elbow=90")
    cases = {}
    np.save(tmp_path / "welded.npy", posed[: v - 17])
    cases["welded.npy"] = [str(v - 17), str(v)]
    (tmp_path / "welded.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in posed[:100]))
    cases["welded.obj"] = ["100", str(v)]
    nan = posed.copy()
    nan[123, 1] = np.nan
    np.save(tmp_path / "nan.npy", nan)
    cases["nan.npy"] = ["123", "not finite"]
    (tmp_path / "inf.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in posed).replace(
        f"v {posed[5, 0]} ", "v inf ", 1))
    cases["inf.obj"] = ["not finite"]
    np.save(tmp_path / "flat.npy", np.ones((v, 3)))
    cases["flat.npy"] = ["degenerate"]
    np.save(tmp_path / "shape.npy", np.ones((v, 2)))
    cases["shape.npy"] = ["(V, 3)"]
    (tmp_path / "garbage.obj").write_text("v 1 2\n")
    cases["garbage.obj"] = ["line 1"]
    (tmp_path / "empty.obj").write_text("# nothing\n")
    cases["empty.obj"] = ["no 'v' lines"]
    (tmp_path / "text.npy").write_text("not numpy")
    cases["text.npy"] = [".npy"]
    (tmp_path / "bad.glb").write_bytes(b"glTF\x02\x00\x00\x00garbage")
    cases["bad.glb"] = ["bad.glb"]
    (tmp_path / "sculpt.fbx").write_text("")
    cases["sculpt.fbx"] = [".fbx"]
    cases["missing.obj"] = ["not found"]
    original = rig_path.read_bytes()
    for name, expected in cases.items():
        line = refused(capsys, "example", "add", rig_path, "e", "--pose", "elbow=90", "--sculpt", tmp_path / name)
        assert name in line, line
        for text in expected:
            assert text in line, (name, line)
        assert rig_path.read_bytes() == original, name


@pytest.mark.slow
def test_the_readme_rigger_workflow_runs_end_to_end(tmp_path):
    """tools/rigger_workflow.sh (the README's section, command for command) on a fresh copy of RiggedFigure: every
    step succeeds, the example reproduces the artist's OBJ at its pose, and the mirror exists."""
    import subprocess
    import sys

    from viewer.io.sculpts import read_sculpt

    root = paths.assets_dir().parent
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}:{os.environ['PATH']}")
    done = subprocess.run(["bash", str(root / "tools" / "rigger_workflow.sh"), str(tmp_path)], cwd=root, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    rig = load_rig(str(tmp_path / "figure.glb"))
    assert rig.example_names == ["knee_100", "knee_100_mirrored"]
    sculpt = read_sculpt(tmp_path / "knee_100_sculpt.obj", rig.vertex_count)
    assert np.abs(rig.deform({"knee_L": 100.0}, mode="psd") - sculpt).max() <= 1e-5 * diagonal_of(sculpt)
    assert (tmp_path / "knee.png").stat().st_size > 10_000


ROBOT = paths.assets_dir() / "samples" / "RobotExpressive" / "RobotExpressive.glb"


def test_mesh_option_picks_the_deformed_mesh_of_a_multi_mesh_character(tmp_path, capsys):
    """RobotExpressive has 14 mesh nodes; --mesh chooses the one the pose space deforms (a joint and its mesh node
    share names there: --mesh prefers the node with a mesh); once chosen, another --mesh is refused."""
    rig_path = tmp_path / "robot.glb"
    shutil.copy(ROBOT, rig_path)
    line = refused(capsys, "axis", "add", rig_path, "smile_L", "--min", "0", "--max", "1", "--mesh", "Nope")
    assert "mesh nodes are" in line and "Head" in line
    line = refused(capsys, "axis", "add", rig_path, "smile_L", "--min", "0", "--max", "1", "--mesh", "6")
    assert "node 6 has no mesh" in line
    assert rig_path.read_bytes() == ROBOT.read_bytes()
    run(capsys, "axis", "add", rig_path, "smile_L", "--min", "0", "--max", "1", "--mesh", "Head")
    doc, _ = split_glb(rig_path.read_bytes())
    head = next(i for i, n in enumerate(doc["nodes"]) if n.get("name") == "Head" and "mesh" in n)
    assert flat_pose_space(doc)["mesh_node"] == head
    line = refused(capsys, "axis", "add", rig_path, "wide", "--min", "0", "--max", "1", "--mesh", "Torso")
    assert "deforms node" in line

    # An example on the head, then its mirror: smile_L -> smile_R through the names, a new abstract axis.
    posed = posed_vertices(capsys, rig_path, tmp_path, "--pose", "smile_L=1")
    left = posed[:, 0] > 0.3 * posed[:, 0].max()
    sculpt = posed.copy()
    sculpt[left, 1] += 0.05
    np.save(tmp_path / "smile.npy", sculpt)
    run(capsys, "example", "add", rig_path, "smile_L", "--pose", "smile_L=1", "--sculpt", tmp_path / "smile.npy")
    code = main(["mirror", str(rig_path)])
    out, err = capsys.readouterr()
    assert code == 0 and "smile_R" in out and "have no mirror vertex" in err  # the head is not exactly symmetric
    rig = load_rig(str(rig_path))
    assert rig.example_names == ["smile_L", "smile_R"] and rig.pose_space.axis_names == ["smile_L", "smile_R"]


def test_mirror_of_an_example_on_an_unsided_axis_is_not_made(tmp_path, capsys):
    """An abstract axis with no side in its name: the mirror would sit at the same pose (a singular solve); it is
    skipped with a warning, and nothing is written."""
    rig_path = tmp_path / "arm.glb"
    shutil.copy(ARM, rig_path)
    # tension shapes the knee (examples at knee and tension together): one driver, so --driver puts it with knee_L
    run(capsys, "axis", "add", rig_path, "tension", "--min", "0", "--max", "1", "--driver", "pose")
    rest = load_rig(str(rig_path)).geometry.positions.astype(np.float64)
    np.save(tmp_path / "t.npy", bump(rest, rest[0], 0.2 * diagonal_of(rest), 0.01 * diagonal_of(rest)))
    run(capsys, "example", "add", rig_path, "tense_L", "--pose", "tension=1", "--sculpt", tmp_path / "t.npy",
        "--space", "rest")
    before = rig_path.read_bytes()
    code = main(["mirror", str(rig_path), "--plane", "z"])
    out, err = capsys.readouterr()
    assert code == 0 and "tense_R" in err and "same pose" in err
    # The wrist twist (a centre joint through the z plane) reverses: the mirror of twist=+90 is the existing
    # twist=-90 example, found by its pose; the elbow bend maps onto itself.
    assert "twist_pos90_mirrored (= twist_neg90, at its pose)" in out and "its own mirror" in out and "elbow_70" in out
    assert rig_path.read_bytes() == before


def test_mirror_of_a_centre_joint_axis_negates_a_twist_and_keeps_a_bend(tmp_path, capsys):
    """A joint on the plane (the spine): a twist about the vertical reflects to its opposite, so the mirror of
    twist=30 is twist=-30 on the same axis; a bend about the plane's normal maps onto itself, so its mirror would
    be the same pose and is not made."""
    from viewer.core import skeleton
    from viewer.io.gltf import load_scene

    rig_path = tmp_path / "figure.glb"
    shutil.copy(FIGURE, rig_path)
    scene = load_scene(str(FIGURE))
    spine = next(i for i, n in enumerate(scene.nodes) if n.name == "torso_joint_2")
    world = skeleton.world_matrices(scene, skeleton.local_matrices(scene))[spine][:3, :3]
    vertical = np.linalg.solve(world, [0.0, 1.0, 0.0])
    across = np.linalg.solve(world, [1.0, 0.0, 0.0])
    fmt = lambda v: ",".join(f"{x:.9g}" for x in v / np.linalg.norm(v))  # noqa: E731
    run(capsys, "axis", "add", rig_path, "spine_twist", "--joint", "torso_joint_2", "--rotation-axis", fmt(vertical),
        "--min", "-45", "--max", "45")
    run(capsys, "axis", "add", rig_path, "spine_bend", "--joint", "torso_joint_2", "--rotation-axis", fmt(across),
        "--min", "-45", "--max", "45")
    for name, pose in (("twist_30", "spine_twist=30"), ("bend_20", "spine_bend=20")):
        shown = posed_vertices(capsys, rig_path, tmp_path, "--pose", pose, name=f"{name}_shown.npy")
        left = shown[:, 0] > 0.05
        sculpt = shown.copy()
        sculpt[left, 2] += 0.01
        np.save(tmp_path / f"{name}.npy", sculpt)
        run(capsys, "example", "add", rig_path, name, "--pose", pose, "--sculpt", tmp_path / f"{name}.npy")
    code = main(["mirror", str(rig_path)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "twist_30_mirrored" in out and "its own mirror" in out and "bend_20" in out
    rig = load_rig(str(rig_path))
    assert rig.example_names == ["twist_30", "bend_20", "twist_30_mirrored"]
    assert rig.pose_space.complete(rig.example_pose("twist_30_mirrored")) == {"spine_twist": -30.0, "spine_bend": 0.0}
    assert [a.name for a in rig.pose_space.axes] == ["spine_twist", "spine_bend"]  # no new axis


def test_singular_blended_skinning_is_solved_by_least_squares_and_reported(tmp_path, capsys):
    """The candy wrapper: at a 180° twist a ring weighted half mid, half tip has a blended skin matrix of rank 1
    (its y and z columns cancel). Those vertices cannot be inverted; they are solved by least squares, reported with
    their count and the worst ones, and every other vertex is inverted exactly."""
    from rig_factory import flat_pose_space, AXES, write_chain_rig

    rig_path = tmp_path / "chain.glb"
    axes = [dict(a, min=-180.0, max=180.0) if a["name"] == "twist" else a for a in AXES]
    write_chain_rig(rig_path, axes=axes, n_along=13, examples=[("tense", {"tension": 1.0})])
    rig = load_rig(str(rig_path))
    ring = np.flatnonzero(np.isclose(rig.geometry.weights[:, 1], 0.5, atol=1e-4) &
                          np.isclose(rig.geometry.weights[:, 2], 0.5, atol=1e-4))  # half mid, half tip
    assert len(ring) == 6  # one ring of the tube
    shown = posed_vertices(capsys, rig_path, tmp_path, "--pose", "twist=180")
    sculpt = bump(shown, shown[ring[0]], 0.5, 0.05, axis=1)
    np.save(tmp_path / "s.npy", sculpt)
    code = main(["example", "add", str(rig_path), "twist_180", "--pose", "twist=180", "--sculpt", str(tmp_path / "s.npy")])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "6 of 78 vertices have a singular or ill-conditioned blended skin matrix" in err
    assert f"vertex {ring[0]}" in err or any(f"vertex {v} " in err for v in ring)
    after = load_rig(str(rig_path))
    k = after.example_names.index("twist_180")
    delta = after.geometry.targets[after.pose_space.examples[k].target].astype(np.float64)
    assert np.isfinite(delta).all()
    psd = after.deform({"twist": 180.0}, mode="psd")
    others = np.setdiff1d(np.arange(after.vertex_count), ring)
    assert np.abs(psd[others] - sculpt[others]).max() <= 1e-5 * diagonal_of(sculpt)
    # the ring: the smallest rest change that reaches the sculpt where skinning can (along x), nothing amplified
    assert np.abs(delta[ring]).max() <= 2 * np.abs(sculpt[ring] - shown[ring]).max() + 1e-6
    np.testing.assert_allclose(psd[ring, 0], sculpt[ring, 0], atol=1e-5 * diagonal_of(sculpt))


MORPH_ANIMATED = paths.assets_dir() / "samples" / "AnimatedMorphCube" / "glTF-Binary" / "AnimatedMorphCube.glb"
TEXTURED = paths.assets_dir() / "samples" / "MorphPrimitivesTest" / "glTF-Binary" / "MorphPrimitivesTest.glb"


@pytest.mark.parametrize("sample", [TEXTURED, MORPH_ANIMATED], ids=lambda p: p.stem)
def test_a_files_own_blend_shapes_still_act_in_psd_mode(tmp_path, capsys, sample):
    """A character's own morph targets (no example uses them) keep their file and animation weights once the
    file is a rig; the correctives come on top. MorphPrimitivesTest's weight is 0.5, AnimatedMorphCube's are
    animated."""
    rig_path = tmp_path / sample.name
    shutil.copy(sample, rig_path)
    run(capsys, "axis", "add", rig_path, "smile", "--min", "0", "--max", "1")
    original, rig = load_rig(str(sample)), load_rig(str(rig_path))
    zero = [0.0] * original.geometry.target_count
    times = [(None, 0.0)] + [(a, t) for a in range(len(original.scene.animations)) for t in (0.3, 0.9)]
    moved = 0.0
    for animation, t in times:
        expected = original.deform(None, animation=animation, time=t)
        moved = max(moved, float(np.abs(expected - original.deform(None, weights=zero, mode="blend")).max()))
        np.testing.assert_allclose(rig.deform(None, mode="psd", animation=animation, time=t), expected, atol=1e-6)
    assert moved > 0.05  # the shapes really are at work
    # and an example's corrective adds to them at its pose
    posed = posed_vertices(capsys, rig_path, tmp_path, "--pose", "smile=1")
    sculpt = bump(posed, posed[0], 0.3 * diagonal_of(posed), 0.02 * diagonal_of(posed))
    np.save(tmp_path / "s.npy", sculpt)
    run(capsys, "example", "add", rig_path, "smile", "--pose", "smile=1", "--sculpt", tmp_path / "s.npy")
    after = load_rig(str(rig_path))
    assert np.abs(after.deform({"smile": 1.0}, mode="psd") - sculpt).max() <= 1e-5 * diagonal_of(sculpt)
    np.testing.assert_allclose(after.deform(None, mode="psd"), original.deform(None), atol=1e-6)


def test_a_sculpt_of_another_mesh_with_the_same_vertex_count_is_reported(tmp_path, capsys):
    """RobotExpressive's LowerLeg.L happens to have RiggedFigure's 370 vertices: the GLB reader takes it (the node
    whose count matches), and the example is added as asked, but a corrective that size is called out."""
    rig_path = tmp_path / "figure.glb"
    shutil.copy(FIGURE, rig_path)
    run(capsys, "axis", "add", rig_path, "knee_L", "--joint", "leg_joint_L_2", "--rotation-axis", "-1,0,0",
        "--min", "0", "--max", "120")
    # a real sculpt is not called out
    posed = posed_vertices(capsys, rig_path, tmp_path, "--pose", "knee_L=60")
    np.save(tmp_path / "s.npy", bump(posed, posed[0], 0.1 * diagonal_of(posed), 0.05 * diagonal_of(posed)))
    code = main(["example", "add", str(rig_path), "fine", "--pose", "knee_L=60", "--sculpt", str(tmp_path / "s.npy")])
    out, err = capsys.readouterr()
    assert code == 0 and "the sculpt moves" not in err
    code = main(["example", "add", str(rig_path), "odd", "--pose", "knee_L=40", "--sculpt", str(ROBOT)])
    out, err = capsys.readouterr()
    assert code == 0 and "odd" in out
    assert "RobotExpressive.glb: the sculpt moves vertices up to" in err and "this vertex order" in err


@pytest.mark.parametrize("argv", [["axis", "add", "{rig}", "t", "--min", "0", "--max", "1"],
                                  ["example", "add", "{rig}", "e", "--pose", "elbow=30", "--sculpt", "{sculpt}"]])
def test_an_output_that_cannot_be_written_is_one_line_and_nothing_changes(tmp_path, capsys, argv):
    rig_path = tmp_path / "arm.glb"
    shutil.copy(ARM, rig_path)
    rest = load_rig(str(ARM)).geometry.positions
    np.save(tmp_path / "s.npy", rest)
    (tmp_path / "a_file").write_text("not a folder")
    out = tmp_path / "a_file" / "out.glb"  # its folder is a file: nothing can be written there
    line = refused(capsys, *[a.format(rig=rig_path, sculpt=tmp_path / "s.npy") for a in argv], "-o", out)
    assert "cannot write there" in line and "nothing was written" in line and str(out) in line
    assert rig_path.read_bytes() == ARM.read_bytes() and (tmp_path / "a_file").read_text() == "not a folder"


def test_a_large_sculpt_is_inverse_skinned_over_the_cores_row_for_row(tmp_path, monkeypatch):
    """Ranges of vertices on the worker pool give the rows one thread gives, bit for bit, and one report (its worst
    vertices numbered as the mesh's), for a whole sculpt and for the vertices a save moved."""
    from viewer.authoring import examples
    from viewer.core import inverse_skinning
    from viewer.io.rigs import load_rig
    from viewer.io.synthetic import write_synthetic_rig

    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 40_000, 3)
    rig = load_rig(path)
    pose = rig.example_pose("example_1")
    rng = np.random.default_rng(9)
    sculpt = rig.deform(pose).astype(np.float64) + rng.normal(scale=1e-3, size=(rig.vertex_count, 3))
    monkeypatch.setattr(inverse_skinning, "CONDITION_LIMIT", 1.0 + 1e-9)  # most vertices "ill-conditioned"
    moved = np.sort(rng.choice(rig.vertex_count, 35_000, replace=False))
    for vertices in (None, moved):
        delta, report = examples.sculpt_to_delta(rig, pose, sculpt, "posed", vertices=vertices)
        one, alone = examples._sculpt_rows_to_delta(rig, pose, sculpt, "posed", vertices)
        np.testing.assert_array_equal(delta, one)
        assert (report.vertex_count, report.ill_conditioned) == (alone.vertex_count, alone.ill_conditioned)
        assert report.ill_conditioned > 0
        assert sorted(c for _, c in report.worst) == sorted(c for _, c in alone.worst)
        assert set(v for v, _ in report.worst) <= set(range(rig.vertex_count) if vertices is None else vertices)
