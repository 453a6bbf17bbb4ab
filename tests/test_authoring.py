"""Authoring through the command line on a real sample: an axis on a joint, a posed sculpt inverted into an
example, PSD reproducing the sculpt at its pose and leaving the default pose alone, the rest of the file kept."""

from __future__ import annotations

import json
import shutil

import numpy as np

from cli_fuzz import split_glb
from viewer import paths
from viewer.cli import main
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
    for key in ("nodes", "skins", "animations", "materials", "scenes"):
        assert json.dumps(after.get(key)) == json.dumps(before.get(key)), key
    assert len(after["accessors"]) > len(before["accessors"])
    run(capsys, "example", "remove", rig_path, "knee_90")
    assert "targets" not in split_glb(rig_path.read_bytes())[0]["meshes"][0]["primitives"][0]
