"""The rig layer end to end through the file format: modes, examples, joint axes, animation read-back."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rig_factory import write_chain_rig
from viewer.core.rig import IMPLICIT_DEFAULT_NAME
from viewer.io.rigs import load_rig
from viewer.errors import PsdError

#: float32 positions of a ~2 m rig: agreement to a few ulps of the coordinates.
POSITION_ATOL = 2e-5


@pytest.fixture
def chain(tmp_path):
    path = tmp_path / "chain.glb"
    write_chain_rig(path)
    return load_rig(path)


def test_rest_pose_ssd_is_bind_pose(chain):
    np.testing.assert_allclose(chain.deform(mode="ssd"), chain.geometry.positions, atol=POSITION_ATOL)


def test_default_pose_psd_equals_ssd(chain):
    np.testing.assert_allclose(chain.deform(mode="psd"), chain.deform(mode="ssd"), atol=POSITION_ATOL)


@pytest.mark.parametrize("kernel", ["gaussian", "multiquadric", "inverse_multiquadric", "thin_plate", "linear",
                                    "cubic"])
def test_every_example_reproduces_its_corrective(chain, kernel):
    rig = chain.with_solver(kernel=kernel, polynomial=1 if kernel in ("thin_plate", "linear", "cubic") else -1)
    for k, e in enumerate(rig.pose_space.examples):
        pose = rig.example_pose(e.name)
        onehot = np.eye(len(rig.pose_space.examples))[k]
        expected = rig.deform(pose, mode="blend", weights=onehot)  # rest + target, skinned at the same pose
        np.testing.assert_allclose(rig.deform(pose, mode="psd"), expected, atol=POSITION_ATOL, err_msg=e.name)


def test_implicit_default_example_is_added(chain):
    assert chain.solved.names[0] == IMPLICIT_DEFAULT_NAME
    assert len(chain.solved.centers) == len(chain.pose_space.examples) + 1


def test_example_at_default_pose_replaces_implicit_default(tmp_path):
    path = tmp_path / "r.glb"
    write_chain_rig(path, examples=[("neutral_fix", {}), ("bend_120", {"bend": 120.0})])
    rig = load_rig(path)
    assert IMPLICIT_DEFAULT_NAME not in rig.solved.names
    np.testing.assert_allclose(rig.deform({}, mode="psd"), rig.deform({}, mode="blend", weights=[1, 0]),
                               atol=POSITION_ATOL)


def test_bend_axis_rotates_the_tip_analytically(chain):
    # Tip ring vertices are weighted 1.0 to the tip joint. Bending the mid joint 90° about z carries the tip joint from
    # (L, 0, 0) to (L/2, L/2, 0) and turns its frame by 90°: local offset (0, y, z) -> (-y, 0, z).
    g = chain.geometry
    length = float(g.positions[:, 0].max())
    tip = np.isclose(g.positions[:, 0], length)
    out = chain.deform({"bend": 90.0}, mode="ssd")[tip]
    y, z = g.positions[tip, 1], g.positions[tip, 2]
    expected = np.stack([length / 2 - y, np.full_like(y, length / 2), z], axis=-1)
    np.testing.assert_allclose(out, expected, atol=POSITION_ATOL)


def test_abstract_axis_moves_no_joint(chain):
    np.testing.assert_allclose(chain.deform({"tension": 1.0}, mode="ssd"), chain.deform(mode="ssd"), atol=0)


def test_activations_are_cardinal(chain):
    for e in chain.pose_space.examples:
        act = chain.example_activations(chain.example_pose(e.name))
        for name, value in act.items():
            assert value == pytest.approx(1.0 if name == e.name else 0.0, abs=1e-8)


def test_shepard_reproduces_examples(chain):
    rig = chain.with_solver(method="shepard")
    for k, e in enumerate(rig.pose_space.examples):
        pose = rig.example_pose(e.name)
        expected = rig.deform(pose, mode="blend", weights=np.eye(len(rig.pose_space.examples))[k])
        np.testing.assert_allclose(rig.deform(pose, mode="psd"), expected, atol=POSITION_ATOL, err_msg=e.name)


def test_weighted_reproduces_examples_where_the_vertex_can_tell_them_apart(chain):
    """Weighted PSD is exact at a vertex when its weighted distance separates the example from every other; where
    two examples coincide for that vertex (it has no weight on the axis they differ in) it returns their mean."""
    rig = chain.with_solver(weighted=True)
    s = rig.solved
    aw = rig.axis_weights().astype(np.float64)
    examples = rig.pose_space.examples
    for k, e in enumerate(examples):
        pose = rig.example_pose(e.name)
        # Rest-space corrective at the example pose, before skinning.
        d = rig.corrective(pose, mode="psd")
        i = s.names.index(e.name)
        diff2 = ((s.centers[i][None, None, :] - s.centers[None, :, :]) ** 2 * aw[:, None, :]).sum(-1)  # (V, N)
        coincident = diff2 < 1e-12  # includes itself
        targets = np.concatenate([np.zeros((1,) + rig.geometry.targets.shape[1:]), rig.geometry.targets])
        order = [0] + [1 + ex.target for ex in examples]  # solve order: implicit default, then examples
        expected = np.einsum("vn,nvc->vc", coincident / coincident.sum(1, keepdims=True), targets[order])
        np.testing.assert_allclose(d, expected, atol=POSITION_ATOL, err_msg=e.name)
        if e.name == "twist_90":  # the twist joint is the tip: root vertices cannot tell twist_90 from the default
            assert coincident.sum(1).max() >= 2 and coincident.sum(1).min() == 1


def test_duplicate_example_poses_are_named_and_refused(tmp_path):
    path = tmp_path / "dup.glb"
    write_chain_rig(path, examples=[("a", {"bend": 60.0}), ("b", {"bend": 60.0}), ("c", {"twist": 40.0})])
    rig = load_rig(path)
    with pytest.raises(PsdError) as info:
        rig.deform({"bend": 30.0}, mode="psd")
    assert "a" in str(info.value) and "b" in str(info.value)
    smoothed = rig.with_solver(smoothing=1e-3)
    assert np.all(np.isfinite(smoothed.deform({"bend": 30.0}, mode="psd")))


def test_rig_format_errors_name_the_pointer(tmp_path):
    path = tmp_path / "bad.glb"
    psd = write_chain_rig(path)
    cases = [
        (lambda p: p["examples"][0].update(target=9), "/extras/psd/examples/0/target"),
        (lambda p: p["axes"][0].update(max=-5), "/extras/psd/axes/0/max"),
        (lambda p: p["axes"][1].update(name="bend"), "/extras/psd/axes/1/name"),
        (lambda p: p["examples"][1]["pose"].update(nope=1), "/extras/psd/examples/1/pose/nope"),
        (lambda p: p["solver"].update(kernel="sinc"), "/extras/psd/solver/kernel"),
        (lambda p: p["solver"].update(sigma=-1), "/extras/psd/solver/sigma"),
        (lambda p: p.update(mesh_node=99), "/extras/psd/mesh_node"),
        (lambda p: p["axes"][0].update(joint=1000), "/extras/psd/axes/0/joint"),
    ]
    for mutate, pointer in cases:
        bad = json.loads(json.dumps(psd))
        mutate(bad)
        write_chain_rig(path, extra_psd=bad)
        with pytest.raises(PsdError) as info:
            load_rig(path).solved
        assert pointer in str(info.value) and str(path) in str(info.value)


def test_unknown_fields_warn(tmp_path):
    path = tmp_path / "extra.glb"
    write_chain_rig(path, extra_psd={"future_thing": {"a": 1}})
    rig = load_rig(path)
    assert any(w.code == "RIG_UNKNOWN_FIELD" and "future_thing" in w.message for w in rig.warnings)


def test_bad_pose_values_are_refused(chain):
    with pytest.raises(PsdError, match="unknown pose axis 'elbow'"):
        chain.deform({"elbow": 3.0})
    with pytest.raises(PsdError, match="finite"):
        chain.deform({"bend": float("nan")})
    with pytest.raises(PsdError, match="4 morph targets"):
        chain.deform(mode="blend", weights=[1.0])


def test_animation_drives_joint_axis_by_twist_readback(tmp_path):
    """An animated rotation of the tip about x is read back as the twist axis value, so PSD follows it."""
    path = tmp_path / "anim.glb"
    angle = np.radians(60.0)
    quats = np.array([[0, 0, 0, 1], [np.sin(angle / 2), 0, 0, np.cos(angle / 2)]])
    write_chain_rig(path, rotation_animation=(3, np.array([0.0, 1.0]), quats))
    rig = load_rig(path)
    _, values = rig.node_pose(animation=0, time=1.0)
    assert values["twist"] == pytest.approx(60.0, abs=1e-4)
    # Sampling the animation gives the same geometry as posing the axis directly, in every mode.
    for mode in ("ssd", "psd"):
        np.testing.assert_allclose(rig.deform(animation=0, time=1.0, mode=mode),
                                   rig.deform({"twist": 60.0}, mode=mode), atol=POSITION_ATOL)


def test_with_solver_keeps_each_geometry_warning_once(tmp_path):
    from viewer.core.model import MorphTarget, Primitive
    from viewer.io.rigs import rig_from_scene
    from viewer.io.gltf import load_scene

    path = tmp_path / "chain.glb"
    write_chain_rig(path)
    scene = load_scene(path)
    mesh = scene.meshes[scene.nodes[load_rig(path).mesh_node].mesh]
    first = mesh.primitives[0]
    # A second primitive without JOINTS_0/WEIGHTS_0 on the skinned node: the geometry warns PRIMITIVE_NOT_SKINNED.
    mesh.primitives.append(Primitive(positions=first.positions.copy(), normals=None, indices=first.indices.copy(),
                                     targets=[MorphTarget(np.zeros_like(t.position)) for t in first.targets]))
    rig = rig_from_scene(scene)
    count = [w.code for w in rig.warnings].count("PRIMITIVE_NOT_SKINNED")
    assert count == 1
    again = rig.with_solver(sigma=0.5).with_solver(kernel="linear", polynomial=1)
    assert [w.code for w in again.warnings] == [w.code for w in rig.warnings]
