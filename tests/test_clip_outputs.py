"""``psd pose --animation --fps`` (every frame of a clip as one ``(frames, V, 3)`` array, streamed) and ``psd render
--reference`` (a frame coloured by each vertex's distance to a reference mesh): the checks ``psd fit``'s output is
judged by (docs/fit.md).

Oracles: the frames equal ``psd pose --time`` at each frame's time, one by one; the reference heat map's largest
distance is an offset the test makes, and its colours are the ramp's (``viewer.core.shading.heat_ramp``' ends are
documented: dark blue at 0, red at 1).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from cli_runner import refused, run
from viewer import paths
from viewer.io.images import load_png

FIGURE = paths.assets_dir() / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb"




def test_pose_fps_writes_every_frame_of_the_clip(tmp_path, capsys):
    out = tmp_path / "clip.npy"
    text = run(capsys, "pose", FIGURE, "--animation", "0", "--fps", "24", "--vertices", out)
    clip = np.load(out)
    assert clip.dtype == np.float32 and clip.shape == (31, 370, 3)  # 1.25 s at 24 fps: 0, 1/24 .. 30/24
    assert "31 frames x 370 vertices" in text
    for k in (0, 7, 30):
        one = tmp_path / f"t{k}.npy"
        run(capsys, "pose", FIGURE, "--animation", "0", "--time", repr(k / 24), "--vertices", one)
        np.testing.assert_array_equal(clip[k], np.load(one))
    assert not np.array_equal(clip[0], clip[15])


def test_pose_fps_refusals(tmp_path, capsys):
    out = tmp_path / "clip.npy"
    assert "--animation" in refused(capsys, "pose", FIGURE, "--fps", "24", "--vertices", out)
    assert "--vertices" in refused(capsys, "pose", FIGURE, "--animation", "0", "--fps", "24", "--obj",
                                   tmp_path / "x.obj")
    line = refused(capsys, "pose", FIGURE, "--animation", "0", "--fps", "1000", "--max-frames", "100",
                   "--vertices", out)
    assert "more than the limit of 100" in line and "--max-frames" in line
    assert "(0, 1000]" in refused(capsys, "pose", FIGURE, "--animation", "0", "--fps", "0", "--vertices", out)
    assert not out.exists()


@pytest.mark.gl
def test_render_reference_colours_the_distance_to_a_mesh(tmp_path, capsys):
    posed = tmp_path / "posed.npy"
    run(capsys, "pose", FIGURE, "--animation", "0", "--time", "0.5", "--vertices", posed)
    shown = np.load(posed)
    # the same mesh: every vertex at distance 0, the ramp's dark end everywhere on the figure
    same = tmp_path / "same.png"
    text = run(capsys, "render", FIGURE, "--animation", "0", "--time", "0.5", "--reference", posed, "--out", same,
               "--size", "200x200")
    assert "largest 0," in text or "largest 0 " in text
    # the upper body moved 5 cm: the largest distance is 5 cm, the legend says it, and red appears
    moved = shown.copy()
    top = shown[:, 1] > np.median(shown[:, 1])
    moved[top, 0] += 0.05
    np.save(tmp_path / "moved.npy", moved)
    out = tmp_path / "moved.png"
    text = run(capsys, "render", FIGURE, "--animation", "0", "--time", "0.5", "--reference", tmp_path / "moved.npy",
               "--out", out, "--size", "200x200")
    assert float(re.search(r"largest (\S+),", text).group(1)) == pytest.approx(0.05, rel=1e-5)
    image = load_png(out)[:150].astype(int)  # above the legend
    reddish = (image[..., 0] > 150) & (image[..., 2] < 90)
    bluish = (image[..., 2] > image[..., 0] + 40)
    assert reddish.sum() > 50 and bluish.sum() > 50
    plain = load_png(same)[:150].astype(int)
    assert ((plain[..., 0] > 150) & (plain[..., 2] < 90)).sum() == 0
    line = refused(capsys, "render", FIGURE, "--reference", posed, "--sheet", "--out", tmp_path / "s.png")
    assert "--sheet" in line
    assert "vertices" in refused(capsys, "render", "arm", "--reference", posed, "--out", tmp_path / "a.png")
