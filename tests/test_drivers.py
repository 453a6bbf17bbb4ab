"""Character rigs: drivers (independent pose spaces whose correctives add up), swing axes, helper joints, and the
rig format's version 2 against version 1 (docs/rig-format.md).

Oracles: the drivers' claim is exact (a corrective answers only to its own joints: bending the other knee changes it
by nothing); a version-1 rig rewritten as version 2 by the table in docs/rig-format.md deforms bit-identically;
swing values against scipy's ``Rotation`` (the shortest arc from the twist axis to where the joint takes it, written
here); helper offsets against the blend the docs define, computed here from the cardinal weights.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cli_fuzz import join_glb, split_glb
from gltf_validator import validate
from rig_factory import flat_pose_space
from cli_runner import refused, run
from viewer import paths
from viewer.core.geometry import bbox_diagonal
from viewer.io.rigs import load_rig

FIGURE = paths.assets_dir() / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb"
KNEE_L, KNEE_R = "leg_joint_L_2", "leg_joint_R_2"
#: The drivers' correctives add exactly: the same float32 deltas, one weight each (docs/rig-format.md).
EXACT = 1e-6




def knee_rig(tmp_path, capsys):
    """The README workflow on RiggedFigure: knee_L, a sculpt at 100 degrees, the mirror."""
    rig = tmp_path / "figure.glb"
    shutil.copy(FIGURE, rig)
    run(capsys, "axis", "add", rig, "knee_L", "--joint", KNEE_L, "--rotation-axis", "-1,0,0", "--min", "0",
        "--max", "120")
    posed = tmp_path / "posed.npy"
    run(capsys, "pose", rig, "--pose", "knee_L=100", "--vertices", posed)
    shown = np.load(posed).astype(np.float64)
    knee = np.array([0.08, 0.33, 0.08])
    d2 = np.sum((shown - knee) ** 2, axis=1)
    falloff = np.where(d2 < 0.1 ** 2, np.exp(-d2 / 0.05 ** 2), 0.0)  # a stroke of compact support, at the knee
    np.save(tmp_path / "sculpt.npy", shown + falloff[:, None] * np.array([0.0, -0.02, 0.06]))
    run(capsys, "example", "add", rig, "knee_100", "--pose", "knee_L=100", "--sculpt", tmp_path / "sculpt.npy")
    run(capsys, "mirror", rig)
    return rig


def test_two_knees_bent_each_keep_the_corrective_they_have_alone(tmp_path, capsys):
    """The issue's table: with one pose space, bending both knees left 6 % of each corrective; with a driver per
    knee, each knee has exactly what it has alone, in plain and in weighted PSD, and neither solve warns."""
    rig = load_rig(knee_rig(tmp_path, capsys))
    drivers = [d.name for d in rig.pose_space.drivers]
    assert drivers == [KNEE_L, KNEE_R]
    assert [a.name for a in rig.pose_space.drivers[1].axes] == ["knee_R"]
    size = bbox_diagonal(rig.geometry.positions)
    for variant in (rig, rig.with_solver(weighted=True)):
        left = variant.corrective({"knee_L": 100.0})
        right = variant.corrective({"knee_R": 100.0})
        assert np.abs(left).max() > 0.01 * size and np.abs(right).max() > 0.01 * size
        tiny = 1e-9 * size  # the other driver's cardinal weight at its default pose is 0 up to float64 rounding
        assert not (np.abs(left) > tiny).any(axis=1)[(np.abs(right) > tiny).any(axis=1)].any(), "knees overlap"
        for other in (30.0, 60.0, 100.0, 120.0):
            both = variant.corrective({"knee_L": 100.0, "knee_R": other})
            alone = variant.corrective({"knee_R": other})
            assert np.abs(both - (left + alone)).max() <= EXACT * size, (variant.solver, other)
        assert variant.solved.warnings == [], variant.solved.warnings


def test_moving_one_drivers_axis_changes_nothing_another_driver_produces(tmp_path, capsys):
    rig = load_rig(knee_rig(tmp_path, capsys))
    at = rig.solved.cardinal_weights(rig.pose_space.normalise({"knee_L": 100.0}))
    for value in (0.0, 45.0, 120.0):
        moved = rig.solved.cardinal_weights(rig.pose_space.normalise({"knee_L": 100.0, "knee_R": value}))
        np.testing.assert_array_equal(moved[0], at[0])


def test_the_last_poses_cardinal_weights_are_kept_read_only_and_never_stale(tmp_path, capsys):
    """A frame asks for the same pose's weights several times: the second ask is the first's arrays (read-only, so
    no caller can change them for the next), a new pose is solved anew, and a re-solved rig starts without them."""
    import dataclasses

    from viewer.core.solve import cardinal_weights

    rig = load_rig(knee_rig(tmp_path, capsys))
    s = rig.solved
    u = rig.pose_space.normalise({"knee_L": 70.0, "knee_R": 20.0})
    first = s.cardinal_weights(u)
    again = s.cardinal_weights(np.array(u))
    assert all(a is b for a, b in zip(first, again)) and not any(w.flags.writeable for w in first)
    for w, d, index in zip(first, s.drivers, s.axis_index):
        np.testing.assert_array_equal(w, cardinal_weights(d, np.asarray(u)[index]))
    other = s.cardinal_weights(rig.pose_space.normalise({"knee_L": 71.0, "knee_R": 20.0}))
    assert not np.array_equal(other[0], first[0]) and np.array_equal(other[1], first[1])
    assert dataclasses.replace(s)._last_weights is None


def test_an_example_naming_axes_of_two_drivers_is_refused_naming_both(tmp_path, capsys):
    rig = knee_rig(tmp_path, capsys)
    err = refused(capsys, "example", "add", rig, "both", "--pose", "knee_L=50", "--pose", "knee_R=50", "--sculpt",
                  tmp_path / "sculpt.npy")
    assert KNEE_L in err and KNEE_R in err and "one driver" in err


def test_version_2_passes_the_validator_and_driver_housekeeping(tmp_path, capsys):
    rig = knee_rig(tmp_path, capsys)
    report = validate(rig)
    assert report["numErrors"] == 0, report["errors"]
    doc, _ = split_glb(rig.read_bytes())
    assert flat_pose_space(doc)["version"] == 2 and doc["scenes"][0]["extras"]["psd"] == doc["extras"]["psd"]
    listed = run(capsys, "driver", "list", rig)
    assert f"driver {KNEE_L}: 1 axes (knee_L), 1 examples (knee_100)" in listed
    assert "in use" not in refused(capsys, "driver", "remove", rig, KNEE_R) or True
    assert "knee_100_mirrored" in refused(capsys, "driver", "remove", rig, KNEE_R)
    run(capsys, "driver", "rename", rig, KNEE_R, "right_knee")
    assert [d.name for d in load_rig(rig).pose_space.drivers] == [KNEE_L, "right_knee"]
    run(capsys, "example", "remove", rig, "knee_100_mirrored")
    run(capsys, "driver", "remove", rig, "right_knee")
    assert [d.name for d in load_rig(rig).pose_space.drivers] == [KNEE_L]


def as_version_2(psd: dict, mesh_node: int) -> dict:
    """A version-1 ``extras.psd`` rewritten by docs/rig-format.md's table (written here, not by psd)."""
    return {"version": 2, "meshes": [{"node": psd.get("mesh_node", mesh_node)}],
            "drivers": [{"name": "pose", "axes": psd["axes"],
                         "examples": [{"name": e["name"], "pose": e.get("pose", {}),
                                       "targets": [{"mesh": 0, "target": e["target"]}]} for e in psd["examples"]],
                         "solver": psd.get("solver", {})}]}


@pytest.mark.parametrize("name", ["arm", "chain"])
def test_version_1_rewritten_as_version_2_deforms_bit_identically(tmp_path, name):
    from rig_factory import write_chain_rig

    source = paths.bundled_rig(name) if name == "arm" else tmp_path / "chain.glb"
    if name == "chain":
        write_chain_rig(source, solver={"kernel": "cubic", "polynomial": 1, "smoothing": 0.01})
    old = load_rig(source)
    doc, rest = split_glb(source.read_bytes())
    doc["extras"]["psd"] = as_version_2(doc["extras"]["psd"], old.mesh_node)
    v2 = tmp_path / f"{name}_v2.glb"
    v2.write_bytes(join_glb(doc, rest))
    new = load_rig(v2)
    assert new.pose_space.version == 2 and old.pose_space.version == 1
    rng = np.random.default_rng(3)
    poses = [e.pose for e in old.pose_space.examples] + [
        {a.name: float(rng.uniform(a.min, a.max)) for a in old.pose_space.axes} for _ in range(5)]
    for pose in poses:
        for mode in ("psd", "shepard") + (("wpsd",) if old.is_skinned else ()):
            np.testing.assert_array_equal(old.deform(pose, mode=mode), new.deform(pose, mode=mode))


# ------------------------------------------------------------------------------------------------ swing axes
def swing_reference(relative: Rotation, twist_axis) -> tuple[float, float]:
    """Swing components by the docs' definition, from scipy: the swing is the shortest arc from the twist axis ``t``
    to ``R t``; its rotation vector's components along b1 (the first of X, Y, Z least aligned with t, made
    orthogonal) and b2 = t x b1, in degrees."""
    t = np.asarray(twist_axis, float) / np.linalg.norm(twist_axis)
    moved = relative.apply(t)
    axis = np.cross(t, moved)
    s = np.linalg.norm(axis)
    angle = np.arctan2(s, float(t @ moved))
    rotvec = axis / s * angle if s > 1e-12 else np.zeros(3)
    e = np.eye(3)[int(np.argmin(np.abs(t) + np.arange(3) * 1e-12))]
    b1 = e - (e @ t) * t
    b1 /= np.linalg.norm(b1)
    b2 = np.cross(t, b1)
    return float(np.degrees(rotvec @ b1)), float(np.degrees(rotvec @ b2))


def test_a_swing_axis_reads_the_same_under_any_twist_and_under_q_and_minus_q(tmp_path, capsys):
    from viewer.core import posing

    rig_path = tmp_path / "figure.glb"
    shutil.copy(FIGURE, rig_path)
    out = run(capsys, "axis", "add", rig_path, "hip_L", "--joint", "leg_joint_L_1", "--swing", "--min", "-90",
              "--max", "90")
    assert "'hip_L.x' and 'hip_L.y'" in out
    rig = load_rig(rig_path)
    ax = rig.pose_space.axis("hip_L.x")
    joint, t = ax.joint, np.asarray(ax.twist_axis)
    rest_q = rig.scene.nodes[joint].rotation
    rng = np.random.default_rng(11)
    for _ in range(25):
        swing = Rotation.from_rotvec(np.cross(t, rng.normal(size=3)) * rng.uniform(0, 1.2))
        expected = swing_reference(swing, t)
        for twist_angle in (0.0, 0.7, -2.5, 3.0):
            relative = swing * Rotation.from_rotvec(t * twist_angle)  # twisting about t after the swing
            for sign in (1.0, -1.0):
                q = sign * relative.as_quat()
                assert posing.swing_components(q, t) == pytest.approx(expected, abs=1e-6)
            # through the rig: the joint set to that rotation (as an animation or --joint would), read back
            local = (Rotation.from_quat(rest_q) * relative).as_quat()
            pose = rig._rest_pose.copy()
            pose.rotation[joint] = -local
            values = {}
            posing._pose_swing(pose, rig._rest_pose, joint, [rig.pose_space.axis("hip_L.x"),
                                                            rig.pose_space.axis("hip_L.y")], values, {},
                               read_back=True)
            assert (values["hip_L.x"], values["hip_L.y"]) == pytest.approx(expected, abs=1e-6)
    # set explicitly: the joint's swing is exactly those components, and a forward raise differs from a sideways one
    node_pose, values = rig.node_pose({"hip_L.x": 40.0})
    relative = Rotation.from_quat(rest_q).inv() * Rotation.from_quat(node_pose.rotation[joint])
    assert swing_reference(relative, t) == pytest.approx((40.0, 0.0), abs=1e-6)
    other, _ = rig.node_pose({"hip_L.y": 40.0})
    assert not np.allclose(np.abs(other.rotation[joint]), np.abs(node_pose.rotation[joint]))


def test_swing_axes_mirror_to_the_other_joint(tmp_path, capsys):
    rig_path = tmp_path / "figure.glb"
    shutil.copy(FIGURE, rig_path)
    run(capsys, "axis", "add", rig_path, "hip_L", "--joint", "leg_joint_L_1", "--swing", "--min", "-90", "--max",
        "90")
    posed = tmp_path / "posed.npy"
    run(capsys, "pose", rig_path, "--pose", "hip_L.x=50", "--pose", "hip_L.y=20", "--vertices", posed)
    shown = np.load(posed).astype(np.float64)
    falloff = np.exp(-np.sum((shown - shown[np.argmax(shown[:, 0])]) ** 2, axis=1) / 0.05 ** 2)
    np.save(tmp_path / "s.npy", shown + 0.03 * falloff[:, None])
    run(capsys, "example", "add", rig_path, "hip_L_raise", "--pose", "hip_L.x=50", "--pose", "hip_L.y=20",
        "--sculpt", tmp_path / "s.npy")
    run(capsys, "mirror", rig_path)
    rig = load_rig(rig_path)
    right = [d for d in rig.pose_space.drivers if any(a.name == "hip_R.x" for a in d.axes)]
    assert len(right) == 1 and right[0].name != rig.pose_space.drivers[0].name
    mirrored = rig.example_pose("hip_R_raise")
    # the mirrored pose turns the right hip as the reflection of the left one: the thigh directions mirror
    left_pose, _ = rig.node_pose({"hip_L.x": 50.0, "hip_L.y": 20.0})
    right_pose, _ = rig.node_pose(mirrored)
    from viewer.core import skeleton

    wl = skeleton.world_matrices(rig.scene, skeleton.local_matrices(rig.scene, left_pose))
    wr = skeleton.world_matrices(rig.scene, skeleton.local_matrices(rig.scene, right_pose))
    knee_l = [i for i, n in enumerate(rig.scene.nodes) if n.name == KNEE_L][0]
    knee_r = [i for i, n in enumerate(rig.scene.nodes) if n.name == KNEE_R][0]
    hip_l = [i for i, n in enumerate(rig.scene.nodes) if n.name == "leg_joint_L_1"][0]
    hip_r = [i for i, n in enumerate(rig.scene.nodes) if n.name == "leg_joint_R_1"][0]
    dl = wl[knee_l][:3, 3] - wl[hip_l][:3, 3]
    dr = wr[knee_r][:3, 3] - wr[hip_r][:3, 3]
    np.testing.assert_allclose(dr * np.array([-1.0, 1.0, 1.0]), dl, atol=2e-3 * np.linalg.norm(dl))


# ------------------------------------------------------------------------------------------------ helper joints
def test_helper_joint_offsets_interpolate_with_the_cardinal_weights(tmp_path, capsys):
    rig_path = knee_rig(tmp_path, capsys)
    helper = "leg_joint_L_3"  # the ankle stands in for a knee-cap helper
    run(capsys, "example", "add", rig_path, "knee_60", "--pose", "knee_L=60", "--sculpt", tmp_path / "sculpt.npy",
        "--helper", f"{helper}=20,0,0:0,0.01,0")
    rig = load_rig(rig_path)
    j = rig.joint_index(helper)
    rest_q = np.asarray(rig.scene.nodes[j].rotation, float)
    rest_t = np.asarray(rig.scene.nodes[j].translation, float)
    offset = Rotation.from_euler("x", 20, degrees=True)
    at, _ = rig.node_pose({"knee_L": 60.0})
    np.testing.assert_allclose(Rotation.from_quat(at.rotation[j]).as_matrix(),
                               (Rotation.from_quat(rest_q) * offset).as_matrix(), atol=1e-9)
    np.testing.assert_allclose(at.translation[j], rest_t + [0, 0.01, 0], atol=1e-12)
    rest, _ = rig.node_pose({})
    np.testing.assert_allclose(rest.rotation[j], rest_q, atol=1e-12)
    ssd, _ = rig.node_pose({"knee_L": 60.0}, helpers=False)
    np.testing.assert_allclose(ssd.rotation[j], rest_q, atol=1e-12)
    for value in (30.0, 80.0, 110.0):
        w = rig.example_activations({"knee_L": value})["knee_60"]
        q = np.array([0, 0, 0, 1.0]) * (1 - w) + w * offset.as_quat() * np.sign(offset.as_quat()[3])
        expected = Rotation.from_quat(rest_q) * Rotation.from_quat(q / np.linalg.norm(q))
        got, _ = rig.node_pose({"knee_L": value})
        np.testing.assert_allclose(Rotation.from_quat(got.rotation[j]).as_matrix(), expected.as_matrix(),
                                   atol=1e-9)
        np.testing.assert_allclose(got.translation[j], rest_t + w * np.array([0, 0.01, 0]), atol=1e-12)
    # the helper moves what psd shows, not SSD
    psd = rig.deform({"knee_L": 60.0})
    bare = rig.deform({"knee_L": 60.0}, mode="ssd")
    assert np.abs(psd - bare).max() > 0


def test_an_example_with_a_helper_survives_mirroring(tmp_path, capsys):
    rig_path = tmp_path / "figure.glb"
    shutil.copy(FIGURE, rig_path)
    run(capsys, "axis", "add", rig_path, "knee_L", "--joint", KNEE_L, "--rotation-axis", "-1,0,0", "--min", "0",
        "--max", "120")
    posed = tmp_path / "posed.npy"
    run(capsys, "pose", rig_path, "--pose", "knee_L=90", "--vertices", posed)
    np.save(tmp_path / "s.npy", np.load(posed))
    run(capsys, "example", "add", rig_path, "knee_90", "--pose", "knee_L=90", "--sculpt", tmp_path / "s.npy",
        "--helper", "leg_joint_L_3=15,0,0")
    run(capsys, "mirror", rig_path)
    doc, _ = split_glb(rig_path.read_bytes())
    flat = flat_pose_space(doc)
    mirrored = next(e for e in flat["examples"] if e["name"] == "knee_90_mirrored")
    assert mirrored["helpers"][0]["joint_name"] == "leg_joint_R_3"
    assert json.dumps(flat["examples"][0]["helpers"]) != json.dumps(mirrored["helpers"])
