"""`psd info` and `psd pose` work on every bundled sample model and both bundled rigs."""

from __future__ import annotations

import numpy as np
import pytest

from viewer import paths
from viewer.commands.main import main
from viewer.core.geometry import bbox_diagonal

SAMPLES = sorted(p for p in (paths.assets_dir() / "samples").rglob("*") if p.suffix in (".glb", ".gltf"))
RIGS = [paths.bundled_rig("arm"), paths.bundled_rig("face")]


def test_the_samples_are_there():
    names = {p.stem for p in SAMPLES}
    for expected in ("SimpleSkin", "RiggedSimple", "RiggedFigure", "RobotExpressive", "SimpleMorph",
                     "AnimatedMorphCube", "MorphPrimitivesTest", "ICTFaceModel_ARKit53"):
        assert expected in names


@pytest.mark.parametrize("path", SAMPLES + RIGS, ids=lambda p: p.name)
def test_info_and_pose(path, tmp_path, capsys):
    assert main(["info", str(path)]) == 0
    info = capsys.readouterr().out
    assert "deformed node" in info
    out = tmp_path / "v.npy"
    assert main(["pose", str(path), "--vertices", str(out)]) == 0
    v = np.load(out)
    assert v.dtype == np.float32 and v.ndim == 2 and v.shape[1] == 3 and np.isfinite(v).all()
    assert bbox_diagonal(v) > 0


@pytest.mark.parametrize("path", [p for p in SAMPLES if p.stem in ("SimpleSkin", "RiggedFigure", "RobotExpressive",
                                                                   "AnimatedMorphCube", "SimpleMorph")],
                         ids=lambda p: p.name)
def test_animated_pose_moves_the_mesh(path, tmp_path, capsys):
    rest, moved = tmp_path / "a.npy", tmp_path / "b.npy"
    assert main(["pose", str(path), "--animation", "0", "--time", "0", "--vertices", str(rest)]) == 0
    # Somewhere inside the first animation the mesh must differ from its first frame (some loop back by the middle).
    from viewer.io.rigs import load_rig

    duration = load_rig(path).scene.animations[0].duration
    change = 0.0
    for fraction in (0.25, 0.5):
        assert main(["pose", str(path), "--animation", "0", "--time", str(duration * fraction),
                     "--vertices", str(moved)]) == 0
        change = max(change, float(np.abs(np.load(rest) - np.load(moved)).max()))
    capsys.readouterr()
    assert change > 1e-4
