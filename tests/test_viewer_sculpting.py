"""The viewer's rigging tools without a display, through the ViewerState methods the widgets call: the skeleton
sliders (psd --joint semantics), export of the posed mesh, an example added at the shown pose from a sculpt file,
and the live link that re-imports the sculpt when it is saved again."""

from __future__ import annotations

import shutil
import time

import numpy as np
import pytest

from viewer import paths
from viewer.app.state import ViewerState
from viewer.commands.main import main
from viewer.io.rigs import load_rig
from viewer.io.sculpts import read_sculpt

FIGURE = paths.assets_dir() / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb"


def open_state(path) -> ViewerState:
    s = ViewerState(load_rig(str(path), whole_scene=True), str(path))
    s.wait_idle()
    return s


def settle(state: ViewerState) -> None:
    state.wait_idle()
    assert state.error is None, state.error


@pytest.fixture
def figure_rig(tmp_path, capsys):
    """RiggedFigure with one joint axis (the knee), as psd axis add makes it."""
    path = tmp_path / "figure.glb"
    shutil.copy(FIGURE, path)
    assert main(["axis", "add", str(path), "knee_L", "--joint", "leg_joint_L_2", "--rotation-axis", "0,0,1",
                 "--min", "0", "--max", "120"]) == 0
    capsys.readouterr()
    return path


def test_skeleton_sliders_pose_the_mesh_as_the_joint_option_does(tmp_path):
    """Any glTF (here one without a pose space): a joint's three sliders rotate it as --joint does."""
    s = open_state(FIGURE)
    try:
        tree = s.joint_tree()
        assert len(tree) == len(s.base_rig.scene.nodes) and sorted(i for i, _, _ in tree) == list(range(len(tree)))
        names = {name: i for i, _, name in tree}
        knee, arm = names["leg_joint_L_2"], names["arm_joint_R_2"]
        s.select_joint(knee)
        s.set_joint_rotation(knee, (10.0, -20.0, 60.0))
        s.set_joint_rotation(arm, (0.0, 45.0, 0.0))
        p, frame = s.frame_inputs("main")
        shown = p.rig.deform(**s.deform_request(p))
        reference = load_rig(str(FIGURE)).deform(None, joints={"leg_joint_L_2": (10, -20, 60),
                                                              "arm_joint_R_2": (0, 45, 0)})
        np.testing.assert_allclose(shown, reference, atol=1e-6)
        assert np.abs(shown - load_rig(str(FIGURE)).deform(None)).max() > 0.05
        s.set_joint_rotation(arm, (0.0, 0.0, 0.0))  # back to rest: no longer listed
        assert list(s.joint_rotations) == [knee]
        s.set_joint_rotation(knee, (float("nan"), 0, 0))
        assert s.error and "finite" in s.error
        s.reset_joints()
        assert s.joint_rotations == {}
    finally:
        s.close()


def test_a_joint_an_axis_drives_is_left_to_the_axis(figure_rig):
    s = open_state(figure_rig)
    try:
        knee = next(i for i, _, n in s.joint_tree() if n == "leg_joint_L_2")
        assert s.axis_driving(knee) == "knee_L"
        s.set_joint_rotation(knee, (0, 0, 30))
        assert s.joint_rotations == {} and "knee_L" in s.error
    finally:
        s.close()


def test_export_posed_mesh_equals_psd_pose_obj(figure_rig, tmp_path, capsys):
    s = open_state(figure_rig)
    try:
        s.set_axis("knee_L", 75.0)
        s.set_joint_rotation(next(i for i, _, n in s.joint_tree() if n == "arm_joint_L_1"), (0, 0, -40))
        s.sculpting.export_obj(tmp_path / "viewer.obj")
        settle(s)
    finally:
        s.close()
    assert main(["pose", str(figure_rig), "--pose", "knee_L=75", "--joint", "arm_joint_L_1=0,0,-40", "--obj",
                 str(tmp_path / "cli.obj")]) == 0
    capsys.readouterr()
    v = load_rig(str(figure_rig)).vertex_count
    np.testing.assert_array_equal(read_sculpt(tmp_path / "viewer.obj", v), read_sculpt(tmp_path / "cli.obj", v))
    faces = lambda p: [ln for ln in p.read_text().splitlines() if ln.startswith("f ")]  # noqa: E731
    assert faces(tmp_path / "viewer.obj") == faces(tmp_path / "cli.obj") and faces(tmp_path / "cli.obj")


def _sculpt_of(posed: np.ndarray, height: float) -> np.ndarray:
    out = posed.copy()
    centre = posed[np.argsort(posed[:, 1])[len(posed) // 4]]
    out[:, 2] += height * np.exp(-((posed - centre) ** 2).sum(axis=1) / 0.1 ** 2)
    return out


def export_knee_sculpt(s: ViewerState, tmp_path, height: float = 0.02):
    """At knee 90 in the viewer: export the posed mesh (the Sculpt section), sculpt it (a bulge of ``height``)
    into knee.npy. Returns (posed vertices, sculpt path)."""
    s.set_axis("knee_L", 90.0)
    s.sculpting.export_obj(tmp_path / "posed.obj")
    settle(s)
    posed = read_sculpt(tmp_path / "posed.obj", s.base_rig.vertex_count)
    sculpt_path = tmp_path / "knee.npy"
    np.save(sculpt_path, _sculpt_of(posed, height))
    return posed, sculpt_path


def test_add_example_at_the_shown_pose_and_the_live_link(figure_rig, tmp_path):
    """Add from a sculpt file at the slider pose; then save the sculpt again (as a DCC would) and the example
    follows within a fraction of a second, the pose and camera kept, the file not growing."""
    s = open_state(figure_rig)
    try:
        posed, sculpt_path = export_knee_sculpt(s, tmp_path)
        camera = s.camera
        s.sculpting.add_example("knee_90", str(sculpt_path))
        settle(s)
        assert s.base_rig.example_names == ["knee_90"] and s.pose["knee_L"] == 90.0 and s.camera is camera
        on_disk = load_rig(str(figure_rig))
        assert on_disk.example_names == ["knee_90"]
        diagonal = float(np.linalg.norm(np.ptp(posed, axis=0)))
        assert np.abs(on_disk.deform({"knee_L": 90.0}, mode="psd") - _sculpt_of(posed, 0.02)).max() < 1e-5 * diagonal
        assert list(s.sculpting.links) == ["knee_90"]
        size = figure_rig.stat().st_size

        # The artist saves a stronger bulge.
        time.sleep(0.02)  # a new mtime even on coarse clocks
        np.save(sculpt_path, _sculpt_of(posed, 0.05))
        started = time.perf_counter()
        while s.sculpting.links["knee_90"].imports < 2 and time.perf_counter() - started < 30:
            s.poll()
            time.sleep(0.02)
        elapsed = time.perf_counter() - started
        settle(s)
        assert s.sculpting.links["knee_90"].imports == 2
        assert elapsed < 5.0, f"the live link took {elapsed:.2f} s"  # a fraction of a second here; 5 s: a loaded CI
        print(f"live link re-import: {elapsed:.2f} s")
        again = load_rig(str(figure_rig))
        assert again.example_names == ["knee_90"] and len(again.geometry.targets) == 1
        assert np.abs(again.deform({"knee_L": 90.0}, mode="psd") - _sculpt_of(posed, 0.05)).max() < 1e-5 * diagonal
        assert figure_rig.stat().st_size == size  # the target's bytes were replaced in place
        p = s.view("main")
        np.testing.assert_allclose(p.rig.deform(**s.deform_request(p)), again.deform({"knee_L": 90.0}, mode=p.mode.kind),
                                   atol=1e-6)

        # A half-written (welded) save is reported and the example kept; the next good save is imported.
        np.save(sculpt_path, posed[:100])
        while s.error is None and time.perf_counter() - started < 30:
            s.poll()
            time.sleep(0.02)
        s.wait_idle()
        assert "100 vertices" in (s.error or "") and "knee_90" in s.sculpting.links
        s.error = None
        assert load_rig(str(figure_rig)).example_names == ["knee_90"]
    finally:
        s.close()


def test_add_example_refusals_name_the_reason(figure_rig, tmp_path):
    s = open_state(figure_rig)
    try:
        s.set_axis("knee_L", 45.0)
        s.sculpting.add_example("", str(tmp_path / "x.npy"))
        assert "name" in s.error
        s.error = None
        s.set_joint_rotation(next(i for i, _, n in s.joint_tree() if n == "arm_joint_L_1"), (0, 0, 30))
        s.sculpting.add_example("e", str(tmp_path / "x.npy"))
        assert "arm_joint_L_1" in s.error
        s.reset_joints()
        s.error = None
        s.sculpting.add_example("e", str(tmp_path / "missing.npy"))
        s.wait_idle()
        assert "not found" in s.error and load_rig(str(figure_rig)).example_names == []
        assert s.sculpting.links == {}
    finally:
        s.close()


def test_a_new_axis_from_the_joint_sliders_keeps_the_pose_and_makes_a_rig(tmp_path):
    """A plain glTF: turn the knee with its X slider, make an axis of it (psd axis add --joint); the file becomes a
    rig, the angle moves to the new axis's slider and the mesh does not move."""
    path = tmp_path / "figure.glb"
    shutil.copy(FIGURE, path)
    s = open_state(path)
    try:
        knee = next(i for i, _, n in s.joint_tree() if n == "leg_joint_L_2")
        s.select_joint(knee)
        s.set_joint_rotation(knee, (-80.0, 0.0, 0.0))
        p = s.view("main")
        before = p.rig.deform(**s.deform_request(p))
        s.sculpting.suggest_axis(knee)
        assert s.sculpting.axis_local == 0 and s.sculpting.axis_range == (-100.0, 0.0)
        assert s.sculpting.axis_name == "leg_joint_L_2_x"
        s.sculpting.add_joint_axis(knee, "knee_L", s.sculpting.axis_local, *s.sculpting.axis_range)
        settle(s)
        rig = load_rig(str(path))
        axis = rig.pose_space.axis("knee_L")
        assert axis.joint == knee and list(axis.rotation_axis) == [1.0, 0.0, 0.0] and (axis.min, axis.max) == (-100, 0)
        assert s.joint_rotations == {} and s.pose == {"knee_L": -80.0}
        p = s.view("main")
        np.testing.assert_allclose(p.rig.deform(**s.deform_request(p)), before, atol=1e-6)
        s.sculpting.add_joint_axis(knee, "knee_again", 0, -10.0, 10.0)  # the same joint and axis: refused
        s.wait_idle()
        assert "already turns joint" in (s.error or "")
    finally:
        s.close()


def test_remove_example_from_the_viewer(figure_rig, tmp_path):
    s = open_state(figure_rig)
    try:
        _, sculpt_path = export_knee_sculpt(s, tmp_path)
        s.sculpting.add_example("knee_90", str(sculpt_path))
        settle(s)
        assert "knee_90" in s.sculpting.links
        s.sculpting.remove_example("knee_90")
        settle(s)
        assert s.base_rig.example_names == [] and load_rig(str(figure_rig)).example_names == []
        assert s.sculpting.links == {} and s.pose["knee_L"] == 90.0
    finally:
        s.close()
