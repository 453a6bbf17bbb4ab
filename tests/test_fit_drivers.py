"""``psd fit --pose-space``: a driver per fitted bone (rig format version 2), each reading its bone's rotation in the
format's swing–twist chart, its correctives a share of the residual on the bones its joint connects.

Oracles: the swing and twist values against scipy's ``Rotation`` by the docs' definition (the shortest arc from the
twist axis, then the rotation about it); sliders at an example's values pose the bone as the sequence did at that
frame; a driver's shapes are zero wherever neither bone of its joint weighs a vertex (read from the written skin);
the additive fit recovers shapes that generate the data exactly; the bone direction of a straight tube is its axis;
held out, the file posed through the runtime against the sequence itself.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gltf_validator import validate
from test_drivers import swing_reference
from test_fit_command import FPS, REPLAY_TOL, fit_and_write, held_out, replay_error, sequence
from test_fit_sequences import FIGURE, arm_sequence, figure_sequence, snake_sequence
from viewer.commands.main import main
from viewer.core import fit_correctives as fc
from viewer.core.ssdr import SkinningFit
from viewer.io.rigs import load_rig

#: Values psd reads back from the written (float32) quaternions agree with the fit's float64 ones to this (degrees).
ANGLE_TOL = 1e-3


def twist_reference(relative: Rotation, twist_axis) -> float:
    """The twist (degrees) about ``t`` left once the shortest-arc swing is taken off: ``swing⁻¹ · R``."""
    t = np.asarray(twist_axis, float) / np.linalg.norm(twist_axis)
    moved = relative.apply(t)
    axis = np.cross(t, moved)
    s = np.linalg.norm(axis)
    swing = Rotation.from_rotvec(axis / s * np.arctan2(s, float(t @ moved)) if s > 1e-12 else np.zeros(3))
    rest = (swing.inv() * relative).as_rotvec()
    return float(np.degrees(rest @ t))


@pytest.fixture(scope="module")
def figure_rig(tmp_path_factory):
    """RiggedFigure's walk through the command line: 8 bones, 6 examples per driver, at 12 fps."""
    out = tmp_path_factory.mktemp("drivers") / "figure_fit.glb"
    assert main(["fit", str(FIGURE), "--animation", "0", "--fps", "12", "--bones", "8", "--pose-space",
                 "--examples", "6", "--iterations", "5", "-o", str(out)]) == 0
    return out


def test_a_driver_per_turning_child_bone_with_its_swing_and_twist(figure_rig):
    rig = load_rig(figure_rig)
    space = rig.pose_space
    assert space.version == 2 and len(space.drivers) >= 2
    nodes = rig.scene.nodes
    bone_nodes = {n.name: i for i, n in enumerate(nodes) if n.name.startswith("bone_")}
    parent_of = {c: i for i, n in enumerate(nodes) for c in n.children}
    for driver in space.drivers:
        node = bone_nodes[driver.name]
        assert nodes[parent_of[node]].name.startswith("bone_")  # a child bone: its rotation relative to its parent
        assert {a.joint for a in driver.axes} == {node}
        kinds = sorted((a.kind, a.swing) for a in driver.axes if a.kind == "swing")
        assert kinds == [("swing", "x"), ("swing", "y")]
        for a in driver.axes:
            if a.kind == "twist":  # about the swing's own twist axis: one chart
                np.testing.assert_allclose(a.rotation_axis, driver.axes[0].twist_axis, atol=1e-12)
        assert 1 <= len(driver.examples) <= 6
    summary = validate(figure_rig)
    assert summary["numErrors"] == 0 and summary["numWarnings"] == 0, (summary["errors"], summary["warnings"])
    # every driver's solve within the solver's bounds: sliders anywhere in the ranges, nothing to warn about
    assert not rig.warnings and not rig.solved.warnings, (rig.warnings, rig.solved.warnings)


def test_example_poses_are_the_swing_and_twist_of_their_frame(figure_rig):
    """Each example's pose is what the format's definition (scipy, here) reads from the bone's animated rotation at
    that frame; and the sliders set to it pose the bone as that frame does (up to the axes left out for turning
    less than a degree)."""
    rig = load_rig(figure_rig)
    for driver in rig.pose_space.drivers:
        t = np.asarray(driver.axes[0].twist_axis)
        for example in driver.examples:
            frame = int(example.name.rsplit("frame_", 1)[1])
            animated, _ = rig.node_pose(animation=0, time=frame / 12.0)
            joint = driver.axes[0].joint
            relative = Rotation.from_quat(animated.rotation[joint])  # the rest rotation is the identity
            x, y = swing_reference(relative, t)
            expected = {"x": x, "y": y, "twist": twist_reference(relative, t)}
            for a in driver.axes:
                assert example.pose[a.name] == pytest.approx(expected[a.name.rsplit(".", 1)[1]], abs=ANGLE_TOL)
            slid, _ = rig.node_pose(pose=dict(example.pose))
            apart = (Rotation.from_quat(slid.rotation[joint]).inv() * relative).magnitude()
            assert np.degrees(apart) < 2 * fc.AXIS_MIN_RANGE_DEG


def test_a_drivers_corrective_stays_on_the_bones_of_its_joint(figure_rig):
    """Each driver's targets are zero wherever neither its bone nor its bone's parent weighs the vertex (the skin
    read back from the file), and posing its bone alone changes the corrective there by nothing, while it does
    change it on its joint."""
    rig = load_rig(figure_rig)
    geometry = rig.geometry
    skin = np.asarray(rig.scene.skins[0].joints)
    nodes = rig.scene.nodes
    parent_of = {c: i for i, n in enumerate(nodes) for c in n.children}
    weight = np.zeros((geometry.vertex_count, len(nodes)))
    for k in range(geometry.joints.shape[1]):
        np.add.at(weight, (np.arange(geometry.vertex_count), skin[geometry.joints[:, k]]), geometry.weights[:, k])
    at_rest = rig.corrective({})
    assert np.abs(at_rest).max() <= 1e-4 * np.abs(geometry.targets).max()  # each driver's default pose: nothing
    for driver in rig.pose_space.drivers:
        node = driver.axes[0].joint
        outside = (weight[:, node] + weight[:, parent_of[node]]) == 0
        assert outside.any()
        for e in driver.examples:
            (target,) = e.targets
            assert not geometry.targets[target][outside].any(), (driver.name, e.name)
        e = max(driver.examples, key=lambda e: np.abs(geometry.targets[e.targets[0]]).max())
        change = rig.corrective(dict(e.pose)) - at_rest
        assert not change[outside].any(), driver.name
        assert np.abs(change[~outside]).max() > 0, driver.name


def test_pose_space_replays_the_fit_and_psd_pose_reproduces_a_frame(tmp_path, capsys):
    frames, rest, tris = figure_sequence(bulge=0.03)
    seq = sequence(frames, rest, tris)
    result, out = fit_and_write(tmp_path, seq, bones=6, pose_space=True, examples=6, iterations=8)
    assert result.rig.pose_space.version == 2
    assert replay_error(out, result, seq) < REPLAY_TOL
    k = 17
    npy = tmp_path / "f17.npy"
    assert main(["pose", str(out), "--animation", "0", "--time", repr(k / FPS), "--vertices", str(npy)]) == 0
    diagonal = np.linalg.norm(rest.max(0) - rest.min(0))
    assert np.abs(np.load(npy) - result.reconstruction[k]).max() < REPLAY_TOL * diagonal
    summary = validate(out)
    assert summary["numErrors"] == 0, summary["errors"]


def test_one_pose_space_writes_version_1(tmp_path, capsys):
    frames, rest, tris = arm_sequence(10, mode="psd")
    seq = sequence(frames, rest, tris)
    result, out = fit_and_write(tmp_path, seq, bones=3, pose_space=True, one_pose_space=True, examples=4,
                                iterations=3)
    rig = load_rig(out)
    assert rig.pose_space.version == 1 and len(rig.pose_space.drivers) == 1
    assert all(a.kind == "twist" for a in rig.pose_space.axes) and 1 <= len(rig.pose_space.examples) <= 4
    assert replay_error(out, result, seq) < REPLAY_TOL


def test_the_additive_fit_recovers_shapes_that_generate_the_frames():
    """Residuals made exactly as Σ_i ℓ_i(f) D_i over two overlapping drivers (random cardinal weights, more frames
    than shapes), each D_i with no corrective at its default pose (Σ_k ℓ_ik(0) D_ik = 0): the fit gives back the
    D_i, up to its small pull towards the prior."""
    rng = np.random.default_rng(3)
    f, v = 40, 30
    prior = np.zeros((v, 2))
    prior[:20, 0] = 1.0
    prior[10:, 1] = 1.0  # vertices 10..19 on both
    prior /= prior.sum(axis=1, keepdims=True)
    interpolants, truth = [], []
    for i, n in enumerate((4, 3)):
        weights, at_rest = rng.normal(size=(f, n)), rng.normal(size=n)
        shapes = rng.normal(size=(n, v, 3)) * (prior[:, i] > 0)[None, :, None]
        shapes -= np.einsum("k,vc->kvc", at_rest, np.einsum("k,kvc->vc", at_rest, shapes)) / (at_rest @ at_rest)
        interpolants.append((weights, np.arange(n) + 5 * i, at_rest))
        truth.append(shapes)
    residuals = sum(np.einsum("fk,kvc->fvc", w, s) for (w, _, _), s in zip(interpolants, truth))
    got = fc.additive_shapes(residuals, prior, interpolants, ridge=1e-9)
    for g, s, (_w, _frames, at_rest) in zip(got, truth, interpolants):
        np.testing.assert_allclose(g, s, atol=1e-6)
        np.testing.assert_allclose(np.einsum("k,kvc->vc", at_rest, g), 0.0, atol=1e-9)


def test_a_straight_tubes_bone_points_along_it():
    """The twist axis of a bone is its segment's long axis: a tube along z, one bone, points along +z."""
    _frames, rest, _tris = snake_sequence(frames=2, rings=20, around=12, segments=1)
    fit = SkinningFit(np.zeros((len(rest), 1), np.int64), np.ones((len(rest), 1)), np.tile(np.eye(3), (2, 1, 1, 1)),
                      np.zeros((2, 1, 3)))
    np.testing.assert_allclose(fc.bone_directions(rest, fit), [[0.0, 0.0, 1.0]], atol=1e-9)


def test_held_out_poses_of_the_arm_are_corrected_by_drivers_and_by_one_pose_space(tmp_path):
    """The issue's criterion, both layouts: fit the even frames, pose the odd ones through the fitted bones."""
    frames, rest, tris = arm_sequence(24, mode="psd")
    drivers, lbs = held_out(tmp_path, frames, rest, tris, bones=4, examples=8)
    one, _ = held_out(tmp_path, frames, rest, tris, bones=4, examples=8, one_pose_space=True)
    assert drivers <= 0.6 * lbs and one <= 0.6 * lbs, (drivers, one, lbs)


@pytest.mark.slow
def test_drivers_correct_held_out_poses_of_a_walk_better_than_one_pose_space(tmp_path):
    """A bulge that follows one knee: its driver alone answers to it (docs/fit.md: 1.1 % of LBS against 6.4 %)."""
    frames, rest, tris = figure_sequence(bulge=0.03)
    drivers, lbs = held_out(tmp_path, frames, rest, tris, bones=10, examples=12)
    one, _ = held_out(tmp_path, frames, rest, tris, bones=10, examples=12, one_pose_space=True)
    assert drivers <= 0.6 * lbs and one <= 0.6 * lbs, (drivers, one, lbs)
    assert drivers < one, (drivers, one)
