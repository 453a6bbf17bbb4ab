"""``psd fit`` end to end: the command line (``viewer.commands.main.main``), the written GLB through the Khronos
glTF-Validator, and the file posed by the runtime (``viewer.io.rigs.load_rig(path).deform``, what ``psd pose
--animation 0 --time T`` does) against the fit's own reconstruction and against the input sequence."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from gltf_validator import validate
from test_fit_sequences import FIGURE, arm_sequence, figure_sequence, rigid_pieces, write_obj_frames
from viewer.commands.fit import FitOptions, fit_sequence, replay
from viewer.commands.main import main
from viewer.core import ssdr
from viewer.io.fitted_rig import write_fitted_rig
from viewer.io.rigs import load_rig
from viewer.io.sequences import MeshSequence

#: The replay promise: psd poses the file at frame k to within this fraction of the bounding-box diagonal of the fit's
#: own reconstruction (float32 storage of positions, quaternions, weights and shapes: ~1e-7).
REPLAY_TOL = 1e-6
FPS = 24.0


def sequence(frames, rest, tris, name="test") -> MeshSequence:
    return MeshSequence(np.asarray(frames, np.float64), np.asarray(rest, np.float64), tris,
                        tuple(f"frame {f}" for f in range(len(frames))), name, "frame 0")


def fit_and_write(tmp_path, seq: MeshSequence, **options):
    result = fit_sequence(seq, FitOptions(**options))
    out = tmp_path / "fit.glb"
    write_fitted_rig(out, result.rig)
    return result, out


def replay_error(out, result, seq) -> float:
    posed = replay(out, seq.frame_count, result.rig.fps)
    diagonal = np.linalg.norm(seq.rest.max(0) - seq.rest.min(0))
    return float(np.abs(posed - result.reconstruction).max() / diagonal)


def test_command_line_writes_a_valid_rig_and_a_report(tmp_path, capsys):
    frames, rest, tris, _ = rigid_pieces(pieces=3, frames=5)
    write_obj_frames(tmp_path / "frames", frames, tris)
    out, report = tmp_path / "rig.glb", tmp_path / "report.json"
    code = main(["fit", str(tmp_path / "frames"), "-o", str(out), "--bones", "3", "--report", str(report)])
    assert code == 0
    text = capsys.readouterr().out
    assert "skinning (3 bones, K=3)" in text and f"wrote {out}" in text
    doc = json.loads(report.read_text())
    stages = {s["stage"].split(" (")[0]: s for s in doc["stages"]}
    assert stages["skinning"]["e_rms"] < 1e-4  # three rigid pieces, three bones: exact
    assert stages["replay"]["e_rms"] < 1e-3
    assert set(stages["skinning"]) >= {"seconds", "e_rms", "max_error", "worst_frame", "worst_frame_label"}
    summary = validate(out)
    assert summary["numErrors"] == 0, summary["errors"]
    rig = load_rig(out)
    assert [rig.scene.nodes[j].name for j in rig.scene.skins[0].joints] == ["bone_0", "bone_1", "bone_2"]
    assert len(rig.scene.animations) == 1 and rig.scene.animations[0].duration == pytest.approx(4 / FPS)


@pytest.mark.parametrize("keep", [["--correctives", "2"], ["--pose-space", "--examples", "3"]])
def test_the_same_seed_writes_the_same_file(tmp_path, keep):
    frames, rest, tris = arm_sequence(8, mode="psd")
    np.savez(tmp_path / "arm.npz", frames=frames, rest=rest, faces=tris)
    paths = []
    for name in ("a", "b"):
        paths.append(tmp_path / f"{name}.glb")
        assert main(["fit", str(tmp_path / "arm.npz"), "--bones", "4", "--iterations", "3", *keep,
                     "--seed", "5", "-o", str(paths[-1])]) == 0
    assert paths[0].read_bytes() == paths[1].read_bytes()


def test_progress_bar_shows_the_stage_and_the_error():
    import io

    from viewer.commands.fit import ProgressBar

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    bar = ProgressBar(term)
    bar("fit", 3, 12, 9.25)
    bar.close()
    assert "fit" in term.getvalue() and "3/12" in term.getvalue() and "E_RMS 9.250" in term.getvalue()
    quiet = io.StringIO()  # not a terminal (a log, CI): nothing
    ProgressBar(quiet)("fit", 3, 12, 9.25)
    assert quiet.getvalue() == ""


@pytest.mark.parametrize("argv, expected", [
    (["--bones", "100000"], "is more than the"),
    (["--bones", "0"], "expected at least 1 bone"),
    (["--bones", "2", "--correctives", "2", "--pose-space"], "choose one"),
    (["--bones", "2", "--examples", "3"], "--examples needs --pose-space"),
    (["--bones", "2", "--one-pose-space"], "--one-pose-space needs --pose-space"),
    (["--bones", "2", "--influences", "9"], "--influences 9"),
])
def test_bad_options_are_one_line(tmp_path, capsys, argv, expected):
    frames, rest, tris, _ = rigid_pieces(pieces=1, frames=3)
    write_obj_frames(tmp_path / "frames", frames, tris)
    code = main(["fit", str(tmp_path / "frames"), "-o", str(tmp_path / "o.glb"), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("psd: error: ") and expected in err[0]
    assert not (tmp_path / "o.glb").exists()


@pytest.mark.parametrize("case, expected", [
    ("counts", "vertices but frame 0"),
    ("nan", "not finite"),
    ("one", "at least 2 frames"),
    ("empty", "no .obj files"),
])
def test_bad_sequences_are_one_line(tmp_path, capsys, case, expected):
    frames, rest, tris, _ = rigid_pieces(pieces=1, frames=3)
    folder = tmp_path / "frames"
    folder.mkdir()
    if case != "empty":
        frames = list(frames)
        if case == "counts":
            frames[1] = frames[1][:-2]
        if case == "nan":
            frames[2] = frames[2].copy()
            frames[2][0, 0] = np.nan
        if case == "one":
            frames = frames[:1]
        for f, frame in enumerate(frames):
            np.savetxt(folder / f"f{f}.obj", frame, fmt="v %.9g %.9g %.9g")
    code = main(["fit", str(folder), "-o", str(tmp_path / "o.glb"), "--bones", "2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and expected in err[0] and "(file " in err[0]


def test_correctives_replay_the_fit_to_1e6_of_the_bbox(tmp_path):
    frames, rest, tris = figure_sequence(bulge=0.02, jiggle=0.01)
    seq = sequence(frames, rest, tris)
    result, out = fit_and_write(tmp_path, seq, bones=6, correctives=8, iterations=10)
    assert replay_error(out, result, seq) < REPLAY_TOL
    summary = validate(out)
    assert summary["numErrors"] == 0, summary["errors"]
    rig = load_rig(out)
    assert rig.geometry.target_count == 8
    assert rig.default_mode == "blend"  # a plain glTF: morph weights from the animation, then skinning


def test_more_than_four_influences_write_a_second_set(tmp_path):
    """K = 6 writes JOINTS_1 / WEIGHTS_1 (which most runtimes, this one included, reduce to the 4 largest)."""

    frames, rest, tris = arm_sequence(10, mode="psd")
    seq = sequence(frames, rest, tris)
    result, out = fit_and_write(tmp_path, seq, bones=7, influences=6, iterations=3)
    assert result.fit.joints.shape[1] == 6
    summary = validate(out)
    assert summary["numErrors"] == 0, summary["errors"]
    rig = load_rig(out)
    codes = {w.code for w in rig.warnings}
    if (result.fit.weights[:, 4:] > 0).any():
        assert "INFLUENCES_REDUCED" in codes
    attributes = _gltf_json(out)["meshes"][0]["primitives"][0]["attributes"]
    assert {"JOINTS_0", "WEIGHTS_0", "JOINTS_1", "WEIGHTS_1"} <= set(attributes)


def _gltf_json(path) -> dict:
    import struct

    data = path.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + length])


def test_gltf_animation_in_pose_space_out(tmp_path, capsys):
    out = tmp_path / "figure_fit.glb"
    code = main(["fit", str(FIGURE), "--animation", "0", "--fps", "12", "--bones", "8", "--pose-space",
                 "--examples", "6", "--iterations", "5", "-o", str(out)])
    assert code == 0, capsys.readouterr().err
    rig = load_rig(out)
    assert rig.pose_space is not None and rig.pose_space.version == 2
    assert all(1 <= len(d.examples) <= 6 for d in rig.pose_space.drivers)
    assert all(a.joint is not None for a in rig.pose_space.axes)
    summary = validate(out)
    assert summary["numErrors"] == 0, summary["errors"]
    # psd poses the joints with sliders: an axis value moves the mesh
    axis = rig.pose_space.axes[0]
    moved = rig.deform(pose={axis.name: axis.max}, mode="ssd")
    assert np.abs(moved - rig.deform(mode="ssd")).max() > 0


def held_out(tmp_path, frames, rest, tris, bones: int, examples: int, **options):
    """Fit the even frames with pose-space correctives; pose the odd ones through the fitted bones (fitted to them
    with the weights fixed) in the written file: psd mode and skinning alone, through the runtime."""
    even, odd = frames[0::2], frames[1::2]
    seq = sequence(even, rest, tris)
    result = fit_sequence(seq, FitOptions(bones=bones, pose_space=True, examples=examples, **options))
    fit = result.fit
    rot, trans = ssdr.fit_bones(rest, odd, fit.joints, fit.weights, bones)
    rotations = np.empty((len(frames), bones, 3, 3))
    translations = np.empty((len(frames), bones, 3))
    rotations[0::2], rotations[1::2] = fit.rotations, rot
    translations[0::2], translations[1::2] = fit.translations, trans
    weights = np.zeros((len(frames), len(result.rig.targets)))
    weights[0::2] = result.rig.target_weights
    both = dataclasses.replace(result.rig, fit=dataclasses.replace(fit, rotations=rotations,
                                                                   translations=translations),
                               target_weights=weights)
    out = tmp_path / "held_out.glb"
    write_fitted_rig(out, both)
    rig = load_rig(out)
    times = [k / both.fps for k in range(1, len(frames), 2)]
    psd = np.stack([rig.deform(animation=0, time=t) for t in times])
    lbs = np.stack([rig.deform(animation=0, time=t, mode="ssd") for t in times])
    return ssdr.e_rms(rest, odd, psd), ssdr.e_rms(rest, odd, lbs)


@pytest.mark.slow
def test_sixteen_correctives_cut_e_rms_to_a_third_and_replay_exactly(tmp_path):
    frames, rest, tris = figure_sequence(bulge=0.03, jiggle=0.015)
    seq = sequence(frames, rest, tris)
    lbs = fit_sequence(seq, FitOptions(bones=10))
    result, out = fit_and_write(tmp_path, seq, bones=10, correctives=16)
    e_lbs = ssdr.e_rms(rest, frames, lbs.reconstruction)
    e_corr = ssdr.e_rms(rest, frames, result.reconstruction)
    assert e_corr <= e_lbs / 3, (e_corr, e_lbs)
    assert replay_error(out, result, seq) < REPLAY_TOL
    # and what psd replays is the input to the same third
    assert ssdr.e_rms(rest, frames, replay(out, len(frames), FPS)) <= e_lbs / 3


@pytest.mark.slow
def test_a_multi_piece_character_clip_becomes_bones(tmp_path, capsys):
    """RobotExpressive's Wave (every mesh node of the file as one multi-piece mesh, skinned and morphed) sampled at
    8 fps: exactly the bones asked for, a valid file, and a replay equal to the fit."""
    from test_fit_sequences import ROBOT

    out, report = tmp_path / "robot.glb", tmp_path / "robot.json"
    code = main(["fit", str(ROBOT), "--animation", "Wave", "--fps", "8", "--bones", "12", "--iterations", "8",
                 "--correctives", "4", "-o", str(out), "--report", str(report)])
    assert code == 0, capsys.readouterr().err
    doc = json.loads(report.read_text())
    skinning = next(s for s in doc["stages"] if s["stage"].startswith("skinning"))
    corrected = next(s for s in doc["stages"] if s["stage"].startswith("correctives"))
    replayed = next(s for s in doc["stages"] if s["stage"].startswith("replay"))
    assert corrected["e_rms"] < skinning["e_rms"]
    assert replayed["e_rms"] == pytest.approx(corrected["e_rms"], rel=1e-3, abs=1e-3)
    rig = load_rig(out)
    assert len(np.unique(rig.geometry.joints[rig.geometry.weights > 0])) == 12
    summary = validate(out)
    assert summary["numErrors"] == 0, summary["errors"]
