"""The bundled robot rig (tools/make_robot.py): RobotExpressive with correctives at both knees and elbows (twist axes)
and both shoulders (swing axes), each side its own driver, the right side made by the mirror.

Oracles: the RobotExpressive sample the rig is made from (its JSON, its meshes' vertices and the Khronos
glTF-Validator's report on it), the stand-in artist's sculpts (``make_robot.sculpt``, the shapes the examples were
made from), exact identities (drivers add up; a mirror reflects through a plane), the rig format's swing rule
(rotation vector ``x b1 + y b2``) and twist rule through scipy's Rotation, nearest neighbours by scipy's cKDTree,
and closed meshes' volumes (the divergence theorem).
"""

from __future__ import annotations

import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from cli_runner import run
from gltf_validator import issue_set, validate_many
from tool_modules import load_tool
from viewer.core import skeleton
from viewer.io.gltf import load_scene
from viewer.io.rigs import load_rig
from viewer.paths import bundled_rig

ROBOT = bundled_rig("robot")
SAMPLE = Path(__file__).resolve().parent.parent / "assets" / "samples" / "RobotExpressive" / "RobotExpressive.glb"

make_robot = load_tool("make_robot")

DRIVERS = [f"{part}_{side}" for part in ("knee", "elbow", "shoulder") for side in ("L", "R")]
AXES = {"knee_L": ["knee_L"], "knee_R": ["knee_R"], "elbow_L": ["elbow_L"], "elbow_R": ["elbow_R"],
        "shoulder_L": ["shoulder_L.x", "shoulder_L.y"], "shoulder_R": ["shoulder_R.x", "shoulder_R.y"]}
JOINT = {"knee": "LowerLeg.{s}", "elbow": "LowerArm.{s}", "shoulder": "UpperArm.{s}"}
LEFT_EXAMPLES = [name for name, _pose in make_robot.EXAMPLES]
RIGHT_EXAMPLES = [name.replace("_L", "_R", 1) for name in LEFT_EXAMPLES]

# The issue's bound on drivers adding up: 1e-6 of the bounding-box diagonal (the rig is 5.3 across; the sum of two
# drivers' float32 rows against each one's: measured 0).
ADDITIVE_TOLERANCE = 1e-6
# PSD at an example pose against the sculpt it was made from: inverse skinning in float64, deltas stored in float32
# in the meshes' frames (scale 0.01 below their joints): measured 4e-8 of the diagonal.
EXAMPLE_TOLERANCE = 1e-6
# The issue's bound on the round trip through an OBJ (written with 9 significant digits): 1e-5 of its size.
ROUND_TRIP_TOLERANCE = 1e-5
# A corrective "present": the smallest the test expects at a bend (the robot's correctives are 0.7-6 cm on a 5.3
# diagonal at their examples; 1e-4 of it is 0.5 mm).
PRESENT = 1e-4
# Closed meshes keep their volume under the artist's strokes (a divergence-free flow, then the coarse mesh's residue
# taken back): float32 positions of meshes ~0.5 across give relative volume noise ~1e-7 (measured 5e-8).
VOLUME_TOLERANCE = 1e-6
# Rounding: a pure twist reads back a swing of ~1e-15 degrees, and a Gaussian driver's cardinal weights at its
# default pose are ~1e-17 rather than 0, hence correctives of ~1e-20 where none is meant.
ROUNDING = 1e-12
# The mirror matches a vertex to the mirror image of another within 1e-4 of the bounding-box diagonal of the rig's
# rest positions (docs/authoring.md); the test's own match uses the same bound.
MATCH_TOLERANCE = 1e-4
# Mirrored deltas against the test's reflection of the left deltas: the same float32 numbers, sign flipped
# (measured 0), relative to the largest delta.
MIRROR_TOLERANCE = 1e-6


@pytest.fixture(scope="module")
def rig():
    return load_rig(str(ROBOT))


@pytest.fixture(scope="module")
def diagonal(rig):
    """The bounding-box diagonal of the rig as shown at rest (world units)."""
    rest = rig.deform({}, mode="ssd").astype(np.float64)
    return float(np.linalg.norm(rest.max(axis=0) - rest.min(axis=0)))


@pytest.fixture(scope="module")
def rest_diagonal(rig):
    """The bounding-box diagonal of the rest vertices in their meshes' own frames, where correctives are stored
    (``Rig.corrective``): 0.01 of the world's below the robot's joints."""
    rest = rig.geometry.positions.astype(np.float64)
    return float(np.linalg.norm(rest.max(axis=0) - rest.min(axis=0)))


def world_corrective(rig, pose=None, **request) -> np.ndarray:
    """What the correctives move at a pose, in world units: psd mode minus ssd mode."""
    return (rig.deform(pose, mode="psd", **request).astype(np.float64)
            - rig.deform(pose, mode="ssd", **request).astype(np.float64))


def glb_json(path) -> dict:
    data = Path(path).read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + length])


def mesh_names(rig) -> list[str]:
    return [rig.scene.nodes[n].name for n in rig.pose_space.meshes]


def piece(rig, name: str) -> slice:
    return rig.parts.vertex_slices[mesh_names(rig).index(name)]


def sculpted_meshes(name: str) -> set[str]:
    """The meshes the artist sculpts for example (or driver) ``name``, by node name."""
    side = make_robot.side_of(name)
    return {m.format(s=side) for m in make_robot.JOINTS[make_robot.joint_of(name)]["meshes"]}


def moved_meshes(rig, delta: np.ndarray, floor: float = 0.0) -> set[str]:
    size = np.linalg.norm(delta, axis=1)
    return {n for n, s in zip(mesh_names(rig), rig.parts.vertex_slices) if size[s].max() > floor}


def skin_joint(scene, name: str) -> int:
    return next(j for skin in scene.skins for j in skin.joints if scene.nodes[j].name == name)


# ------------------------------------------------------------------------------------------ the file
def test_robot_is_robotexpressive_with_six_drivers(rig):
    doc, sample = glb_json(ROBOT), glb_json(SAMPLE)
    for key in ("nodes", "skins", "animations", "materials", "textures", "images", "samplers"):
        assert len(doc.get(key, [])) == len(sample.get(key, [])), key
    assert [n.get("name") for n in doc["nodes"]] == [n.get("name") for n in sample["nodes"]]
    assert doc["materials"] == sample["materials"]
    ps = doc["extras"]["psd"]
    assert ps["version"] == 2
    # every mesh node the scene draws (14, on two skins) is deformed
    assert len(ps["meshes"]) == 14 == sum(1 for n in sample["nodes"] if "mesh" in n)
    assert sorted(d["name"] for d in ps["drivers"]) == sorted(DRIVERS)
    for d in ps["drivers"]:
        assert [a["name"] for a in d["axes"]] == AXES[d["name"]]
        side = make_robot.side_of(d["name"])
        joint = JOINT[make_robot.joint_of(d["name"])].format(s=side)
        assert {a["joint_name"] for a in d["axes"]} == {joint}
        assert {doc["nodes"][a["joint"]]["name"] for a in d["axes"]} == {joint}
        assert all(("swing" in a) == d["name"].startswith("shoulder") for a in d["axes"])
        names = [e["name"] for e in d["examples"]]
        assert names and all(make_robot.joint_of(n) == make_robot.joint_of(d["name"]) and
                             make_robot.side_of(n) == side for n in names)
        for e in d["examples"]:  # each example owns a target on each mesh it sculpts, and on no other
            owners = {ps["meshes"][t["mesh"]]["name"] for t in e["targets"]}
            assert owners == sculpted_meshes(e["name"]), e["name"]
    examples = {e["name"] for d in ps["drivers"] for e in d["examples"]}
    assert examples == set(LEFT_EXAMPLES) | set(RIGHT_EXAMPLES)
    assert [a.name for a in rig.scene.animations] == [a["name"] for a in sample["animations"]]


def test_info_names_every_axis_and_driver(capsys):
    out = run(capsys, "info", "robot")
    for driver, axes in AXES.items():
        assert f"driver {driver}:" in out
        for axis in axes:
            assert f"axis {axis}:" in out


@pytest.mark.slow
def test_committed_robot_is_what_the_generator_writes(tmp_path):
    """``python tools/make_robot.py`` rewrites the committed file: same pose space, same morph targets."""
    out = tmp_path / "robot.glb"
    make_robot.build(out, verbose=False)
    if out.read_bytes() == ROBOT.read_bytes():
        return
    a, b = glb_json(ROBOT), glb_json(out)  # another machine's float rounding: the same to rounding

    def same(x, y, where="") -> None:
        if isinstance(x, float) or isinstance(y, float):
            assert y == pytest.approx(x, rel=1e-9, abs=1e-9), where
        elif isinstance(x, dict):
            assert x.keys() == y.keys(), where
            for k in x:
                same(x[k], y[k], f"{where}/{k}")
        elif isinstance(x, list):
            assert len(x) == len(y), where
            for k, (u, v) in enumerate(zip(x, y)):
                same(u, v, f"{where}/{k}")
        elif not where.endswith(("/byteLength", "/byteOffset")):
            assert x == y, where

    same(a["extras"], b["extras"], "/extras")
    sa, sb = load_scene(str(ROBOT)), load_scene(str(out))
    for ma, mb in zip(sa.meshes, sb.meshes):
        for pa, pb in zip(ma.primitives, mb.primitives):
            np.testing.assert_array_equal(pa.positions, pb.positions)
            for ta, tb in zip(pa.targets, pb.targets):
                np.testing.assert_allclose(ta.position, tb.position, rtol=0, atol=1e-6 * np.abs(ta.position).max())


def test_validator_reports_nothing_the_sample_does_not():
    """The sample's 752 non-normalised hand weights are stored renormalised (make_robot step 0): the rig has no
    errors, and no warning the sample lacks."""
    robot, sample = validate_many([ROBOT, SAMPLE])
    assert sample["numErrors"] == 752 and {code for code, _p, _m in issue_set(sample)} == {
        "ACCESSOR_WEIGHTS_NON_NORMALIZED"}
    assert robot["numErrors"] == 0 and issue_set(robot) == set()
    assert issue_set(robot, "warnings") <= issue_set(sample, "warnings")


def test_the_bundled_robot_loads_without_warnings(capsys):
    from viewer.commands.main import main

    assert main(["info", "robot"]) == 0
    assert "warning" not in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ examples
@pytest.mark.parametrize("name, pose", make_robot.EXAMPLES)
def test_each_example_reproduces_its_sculpt(rig, diagonal, name, pose):
    full = rig.example_pose(name)
    psd = rig.deform(full, mode="psd").astype(np.float64)
    ssd = rig.deform(full, mode="ssd").astype(np.float64)
    sculpt = make_robot.sculpt(rig, name, full)
    assert np.abs(psd - sculpt).max() <= EXAMPLE_TOLERANCE * diagonal
    assert np.linalg.norm(sculpt - ssd, axis=1).max() > 10 * PRESENT * diagonal
    assert moved_meshes(rig, sculpt - ssd) == sculpted_meshes(name)


@pytest.mark.parametrize("name", LEFT_EXAMPLES + RIGHT_EXAMPLES)
def test_correctives_keep_each_closed_mesh_volume(rig, name):
    """The artist's strokes fold and bulge without changing a closed mesh's volume (its signed tetrahedra)."""
    full = rig.example_pose(name)
    rest, psd = rig.deform({}, mode="ssd").astype(np.float64), rig.deform(full, mode="psd").astype(np.float64)
    triangles = rig.geometry.indices.reshape(-1, 3).astype(np.int64)

    def volume(p, own) -> float:
        a, b, c = (p[own[:, k]] for k in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)

    checked = 0
    for mesh in sculpted_meshes(name):
        s = piece(rig, mesh)
        own = triangles[(triangles[:, 0] >= s.start) & (triangles[:, 0] < s.stop)] - s.start
        _, weld = np.unique(rig.geometry.positions[s], axis=0, return_inverse=True)
        edges = np.sort(weld.reshape(-1)[own][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        if not np.all(np.unique(edges, axis=0, return_counts=True)[1] == 2):
            continue  # an open mesh (the torso) encloses no volume
        assert volume(psd[s], own) == pytest.approx(volume(rest[s], own), rel=VOLUME_TOLERANCE), mesh
        checked += 1
    assert checked == (0 if make_robot.joint_of(name) == "shoulder" else len(sculpted_meshes(name)))


def local_match(left: np.ndarray, right: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """For each right vertex, the left vertex at its mirror image through x = 0 (and whether one lies within
    ``limit``)."""
    distance, index = cKDTree(left).query(right * [-1.0, 1.0, 1.0])
    return index, distance <= limit


@pytest.mark.parametrize("left_name, right_name", list(zip(LEFT_EXAMPLES, RIGHT_EXAMPLES)))
def test_right_examples_mirror_the_left_ones(rig, left_name, right_name):
    """Each right example's corrective is its left one reflected through the plane x = 0 of the meshes' own frames
    (the sides' meshes are mirror images there), and its pose the left one's for the hinges."""
    g = rig.geometry
    limit = MATCH_TOLERANCE * float(np.linalg.norm(np.ptp(g.positions.astype(np.float64), axis=0)))
    names = rig.geometry.target_names
    for mesh in sculpted_meshes(left_name):
        other = mesh.replace(".L", ".R")
        sl, sr = piece(rig, mesh), piece(rig, other)
        tl = [k for k, n in enumerate(names) if n == f"{mesh}/{left_name}"]
        tr = [k for k, n in enumerate(names) if n == f"{other}/{right_name}"]
        assert len(tl) == len(tr) == 1, (mesh, names)
        dl = g.targets[tl[0], sl].astype(np.float64)
        dr = g.targets[tr[0], sr].astype(np.float64)
        pl, pr = g.positions[sl].astype(np.float64), g.positions[sr].astype(np.float64)
        index, matched = local_match(pl, pr, limit)
        expected = np.where(matched[:, None], dl[index] * [-1.0, 1.0, 1.0], 0.0)
        _, back = local_match(pr, pl, limit)
        assert back[np.linalg.norm(dl, axis=1) > 0].all()  # every sculpted vertex has a mirror image
        assert np.abs(dr - expected).max() <= MIRROR_TOLERANCE * np.abs(dl).max()
        assert np.abs(dr).max() > 0
    left, right = rig.example_pose(left_name), rig.example_pose(right_name)
    if make_robot.joint_of(left_name) in make_robot.HINGES:
        axis = left_name.rsplit("_", 1)[0]
        assert right[axis.replace("_L", "_R")] == left[axis]


# ------------------------------------------------------------------------------------------ drivers
def swing_direction(doc: dict, side: str, x: float, y: float, twist_axis) -> np.ndarray:
    """The world direction of the upper arm (joint → LowerArm) with its swing set to ``(x, y)`` degrees, by the
    rig format's rule from the file's JSON alone: ``q_local = q_rest · swing(x b1 + y b2)``, ``b1`` the first of the
    local X, Y, Z least aligned with the twist axis ``t`` made orthogonal to it, ``b2 = t × b1``."""
    nodes = doc["nodes"]
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    joint = next(i for i, n in enumerate(nodes) if n.get("name") == f"UpperArm.{side}")
    child = next(i for i, n in enumerate(nodes) if n.get("name") == f"LowerArm.{side}")
    t = np.asarray(twist_axis, float) / np.linalg.norm(twist_axis)
    e = np.eye(3)[int(np.argmin(np.abs(t)))]
    b1 = e - (e @ t) * t
    b1 /= np.linalg.norm(b1)
    b2 = np.cross(t, b1)
    swing = Rotation.from_rotvec(np.radians(x) * b1 + np.radians(y) * b2)

    def rotation(i) -> Rotation:
        return Rotation.from_quat(nodes[i].get("rotation", [0, 0, 0, 1]))

    world, i = rotation(joint) * swing, joint
    while i in parent:
        i = parent[i]
        world = rotation(i) * world
    return world.apply(np.asarray(nodes[child]["translation"], float) / np.linalg.norm(nodes[child]["translation"]))


@pytest.mark.parametrize("name", [n for n in LEFT_EXAMPLES + RIGHT_EXAMPLES if n.startswith("shoulder")])
def test_shoulder_examples_are_raises_by_the_swing_rule(rig, name):
    """A shoulder example's pose turns the upper arm by the rig format's swing rule, and the arm then points as the
    example says: sideways (out and above the horizontal), forwards (+Z, the robot's front) or backwards."""
    doc = glb_json(ROBOT)
    side = make_robot.side_of(name)
    pose = rig.example_pose(name)
    x, y = pose[f"shoulder_{side}.x"], pose[f"shoulder_{side}.y"]
    expected = swing_direction(doc, side, x, y, make_robot.TWIST_AXIS[side])
    node_pose, _ = rig.node_pose(pose)
    world = skeleton.world_matrices(rig.scene, skeleton.local_matrices(rig.scene, node_pose))
    j, c = skin_joint(rig.scene, f"UpperArm.{side}"), skin_joint(rig.scene, f"LowerArm.{side}")
    got = world[c][:3, 3] - world[j][:3, 3]
    np.testing.assert_allclose(got / np.linalg.norm(got), expected, atol=1e-6)
    outwards = 1.0 if side == "L" else -1.0
    kind = name.rsplit("_", 1)[1]
    if kind == "side":
        assert expected[0] * outwards > 0.8 and expected[1] > 0.1
    elif kind == "forward":
        assert expected[2] > 0.9
    else:
        assert expected[2] < -0.4 and expected[1] < 0.0


@pytest.mark.parametrize("side", ["L", "R"])
def test_shoulder_drivers_read_the_swing_and_ignore_the_twist(rig, rest_diagonal, side):
    """Turning the upper arm about its bone (local Y) moves no shoulder corrective; turning it about local X (swing
    x) or the swing's second direction (b2: -Z on the left, +Z on the right, twist axis +Y and -Y) gives the
    corrective of the swing axis set to that angle."""
    joint = f"UpperArm.{side}"
    twist = rig.corrective(joints={joint: (0.0, 60.0, 0.0)})
    assert np.abs(twist).max() <= ROUNDING * rest_diagonal
    b2 = -1.0 if side == "L" else 1.0
    for joints, pose in (((80.0, 0.0, 0.0), {f"shoulder_{side}.x": 80.0}),
                         ((0.0, 0.0, 70.0 * b2), {f"shoulder_{side}.y": 70.0}),
                         ((0.0, 0.0, -50.0 * b2), {f"shoulder_{side}.y": -50.0})):
        got = rig.corrective(joints={joint: joints}).astype(np.float64)
        expected = rig.corrective(pose).astype(np.float64)
        assert np.abs(expected).max() > PRESENT * rest_diagonal
        assert np.abs(got - expected).max() <= ADDITIVE_TOLERANCE * rest_diagonal
        assert moved_meshes(rig, got, ROUNDING * rest_diagonal) == {"Torso"}


@pytest.mark.parametrize("pose", [
    {"knee_L": 100.0, "knee_R": 100.0},
    {"elbow_L": 80.0, "elbow_R": 80.0},
    {"knee_L": 100.0, "elbow_L": 80.0},
    {"knee_R": 75.0, "elbow_L": 60.0, "shoulder_R.x": 40.0, "shoulder_R.y": 30.0},
], ids=lambda p: "+".join(p))
def test_drivers_add_up_exactly(rig, diagonal, rest_diagonal, pose):
    """``--pose knee_L=100 --pose knee_R=100`` gives each knee exactly the corrective it has alone: the correctives
    of the drivers add up, and so do the deformed meshes (no vertex follows two of these joints)."""
    drivers: dict[str, dict] = {}
    for axis, value in pose.items():
        drivers.setdefault(axis.split(".")[0], {})[axis] = value
    rest = rig.deform({}, mode="psd").astype(np.float64)
    both = rig.deform(pose, mode="psd").astype(np.float64)
    alone = [rig.deform(p, mode="psd").astype(np.float64) for p in drivers.values()]
    assert np.abs(both - (rest + sum(a - rest for a in alone))).max() <= ADDITIVE_TOLERANCE * diagonal
    corrective = rig.corrective(pose).astype(np.float64)
    parts = [rig.corrective(p).astype(np.float64) for p in drivers.values()]
    assert np.abs(corrective - sum(parts)).max() <= ADDITIVE_TOLERANCE * rest_diagonal
    supports = [np.linalg.norm(p, axis=1) > ROUNDING * rest_diagonal for p in parts]
    assert sum(k.astype(int) for k in supports).max() == 1  # no vertex gets two drivers' correctives
    for name, p in drivers.items():
        assert moved_meshes(rig, world_corrective(rig, p), PRESENT * diagonal) == sculpted_meshes(name)


# ------------------------------------------------------------------------------------------ animations
def twist_degrees(relative: Rotation, axis) -> float:
    """The twist of a rotation about ``axis`` (the swing-twist decomposition), in degrees."""
    q = relative.as_quat()
    q = q if q[3] >= 0 else -q
    return float(np.degrees(2.0 * np.arctan2(q[:3] @ np.asarray(axis, float), q[3])))


def swing_degrees(relative: Rotation, twist_axis) -> tuple[float, float]:
    """The swing components (x, y) of a rotation by the rig format's rule, in degrees."""
    t = np.asarray(twist_axis, float) / np.linalg.norm(twist_axis)
    q = relative.as_quat()
    q = q if q[3] >= 0 else -q
    twist = Rotation.from_quat(np.r_[(q[:3] @ t) * t, q[3]])
    s = (relative * twist.inv()).as_rotvec()
    e = np.eye(3)[int(np.argmin(np.abs(t)))]
    b1 = e - (e @ t) * t
    b1 /= np.linalg.norm(b1)
    return float(np.degrees(s @ b1)), float(np.degrees(s @ np.cross(t, b1)))


def animated_axes(rig, animation: int, time: float) -> dict[str, float]:
    """Every axis's value at an animation frame, read from the animated joint rotations with scipy."""
    rest = skeleton.NodePose.rest(rig.scene)
    node_pose, _ = rig.node_pose(animation=animation, time=time)
    values = {}
    for part, joint in JOINT.items():
        for side in ("L", "R"):
            j = skin_joint(rig.scene, joint.format(s=side))
            relative = Rotation.from_quat(rest.rotation[j]).inv() * Rotation.from_quat(node_pose.rotation[j])
            if part == "shoulder":
                values[f"shoulder_{side}.x"], values[f"shoulder_{side}.y"] = \
                    swing_degrees(relative, make_robot.TWIST_AXIS[side])
            else:
                values[f"{part}_{side}"] = twist_degrees(relative, make_robot.HINGE_AXIS)
    return values


@pytest.fixture(scope="module")
def frames(rig):
    """``(animation, time, axis values)`` of every animation at 24 frames per second."""
    out = []
    for a, clip in enumerate(rig.scene.animations):
        for time in np.arange(0.0, clip.duration, 1.0 / 24.0):
            out.append((a, float(time), animated_axes(rig, a, float(time))))
    return out


@pytest.mark.parametrize("driver", DRIVERS)
def test_animations_play_every_drivers_corrective(rig, diagonal, rest_diagonal, frames, driver):
    """At the animated frame where the driver's joint bends furthest (knee and elbow flexion, the shoulder's swing),
    psd mode shows that driver's corrective, on its meshes, and it is the corrective of the axis values the frame's
    rotations have (read with scipy): PSD follows the animations."""

    def bend(values) -> float:
        axes = AXES[driver]
        return values[axes[0]] if len(axes) == 1 else float(np.hypot(values[axes[0]], values[axes[1]]))

    animation, time, values = max(frames, key=lambda f: bend(f[2]))
    assert bend(values) > 25.0, (driver, rig.scene.animations[animation].name, time)
    animated = rig.corrective(animation=animation, time=time).astype(np.float64)
    assert np.abs(animated - rig.corrective(values)).max() <= ADDITIVE_TOLERANCE * rest_diagonal
    shown = world_corrective(rig, animation=animation, time=time)
    meshes = sculpted_meshes(driver)
    assert max(np.linalg.norm(shown[piece(rig, m)], axis=1).max() for m in meshes) > PRESENT * diagonal
    own = rig.corrective({a: values[a] for a in AXES[driver]}).astype(np.float64)
    assert moved_meshes(rig, own, ROUNDING * rest_diagonal) == meshes


@pytest.mark.parametrize("clip", ["Walking", "Running", "Sitting"])
def test_clips_play_with_psd_on_every_driver_at_once(rig, diagonal, rest_diagonal, frames, clip):
    """Through a whole clip the corrective is each driver's own corrective at its axes' animated values, added; the
    walk and the run bend both knees, and the sit both knees and elbows."""
    index = [a.name for a in rig.scene.animations].index(clip)
    active = set()
    for animation, time, values in frames:
        if animation != index:
            continue
        animated = rig.corrective(animation=animation, time=time).astype(np.float64)
        parts = [rig.corrective({a: values[a] for a in AXES[d]}).astype(np.float64) for d in DRIVERS]
        assert np.abs(animated - sum(parts)).max() <= ADDITIVE_TOLERANCE * rest_diagonal
        shown = world_corrective(rig, animation=animation, time=time)
        for d in DRIVERS:
            if max(np.linalg.norm(shown[piece(rig, m)], axis=1).max() for m in sculpted_meshes(d)) > \
                    PRESENT * diagonal:
                active.add(d)
    expected = {"knee_L", "knee_R"} | ({"elbow_L", "elbow_R"} if clip == "Sitting" else set())
    assert expected <= active, active


# ------------------------------------------------------------------------------------------ the command line
def test_multi_mesh_round_trip_through_the_command_line(tmp_path, capsys):
    """psd pose --obj, an OBJ edited on two of its objects, psd example add: the example owns targets on exactly
    those two meshes, and PSD at the pose reproduces the edited OBJ."""
    rig_path = tmp_path / "robot.glb"
    shutil.copyfile(ROBOT, rig_path)
    posed, edited, vertices = tmp_path / "posed.obj", tmp_path / "edited.obj", tmp_path / "psd.npy"
    run(capsys, "pose", rig_path, "--pose", "knee_L=75", "--obj", posed)
    lines, objects, points = posed.read_text().splitlines(), [], []
    current = None
    for k, line in enumerate(lines):
        if line.startswith("o "):
            current = line[2:].strip()
            objects.append(current)
        elif line.startswith("v "):
            points.append((k, current, np.array([float(v) for v in line.split()[1:4]])))
    assert len(objects) == 14 and len(points) == 7214
    knee = np.array([0.68, 0.9, 0.15])  # near the left knee joint: a stroke of the artist's brush, 3 cm
    for k, name, p in points:
        if name in ("Leg.L", "LowerLeg.L"):
            p = p + 0.03 * np.exp(-np.sum((p - knee) ** 2) / 0.2 ** 2) * np.array([0.0, 0.3, 1.0])
            lines[k] = f"v {p[0]:.9g} {p[1]:.9g} {p[2]:.9g}"
    edited.write_text("\n".join(lines) + "\n")
    sculpt = np.array([[float(v) for v in lines[k].split()[1:4]] for k, _, _ in points])
    run(capsys, "example", "add", rig_path, "knee_L_75", "--pose", "knee_L=75", "--sculpt", edited)
    ps = glb_json(rig_path)["extras"]["psd"]
    example = next(e for d in ps["drivers"] for e in d["examples"] if e["name"] == "knee_L_75")
    assert {ps["meshes"][t["mesh"]]["name"] for t in example["targets"]} == {"Leg.L", "LowerLeg.L"}
    run(capsys, "pose", rig_path, "--pose", "knee_L=75", "--vertices", vertices)
    got = np.load(vertices).astype(np.float64)
    size = float(np.linalg.norm(np.ptp(sculpt, axis=0)))
    assert np.abs(got - sculpt).max() <= ROUND_TRIP_TOLERANCE * size
    original = np.array([p for _, _, p in points])
    assert np.abs(sculpt - original).max() > 0.02  # the edit was there to reproduce
