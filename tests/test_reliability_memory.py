"""Issue 20, memory: a bound on the frames and pixels of an animation render (they were unbounded and all held in
memory), and sculpt sizes checked against the rig before reading (an ``.npy`` header claiming 10^12 rows was
allocated); with the messages for a sculpt path that is a folder or a FIFO (it said "sculpt file not found").
"""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from test_reliability_cli import one_error, run
from viewer import paths
from viewer.errors import PsdError
from viewer.io.sculpts import read_sculpt

ROBOT = paths.assets_dir() / "samples" / "RobotExpressive" / "RobotExpressive.glb"  # animation 0: Dance, 3.33 s
ARM = paths.bundled_rig("arm")


def listing(folder) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# ------------------------------------------------------------------------------ memory: animation renders
def test_memory_a_clip_over_the_frame_limit_is_refused_before_any_frame(tmp_path, capsys, monkeypatch):
    from viewer.commands import render

    monkeypatch.setattr(render, "clip_times", lambda *a: pytest.fail("the frames were planned"))
    code, _, err = run(capsys, "render", ROBOT, "--animation", "0", "--fps", "1000", "--max-frames", "100",
                       "--out", tmp_path / "frames" / "f_%04d.png")
    line = one_error(code, err)
    assert "--fps 1000 over clip 'Dance' (3.33333 s) is 3334 frames, more than the limit of 100" in line
    assert "raise the limit with --max-frames N" in line and listing(tmp_path) == []


def test_memory_an_animated_file_over_the_pixel_limit_is_refused_before_any_frame(tmp_path, capsys):
    """`--fps 1000 --size 16x8192` held 4.7 GB of frames; an animated file is built in memory, so it is bounded."""
    code, _, err = run(capsys, "render", ROBOT, "--animation", "0", "--fps", "1000", "--size", "16x8192",
                       "--out", tmp_path / "clip.gif")
    line = one_error(code, err)
    assert "an animated .gif is built in memory, and 3334 frames of 16x8192 are 437 Mpx, over its limit" in line
    assert "write numbered frames instead (--out frames/clip_%04d.png" in line and listing(tmp_path) == []


@pytest.mark.gl
def test_memory_numbered_frames_are_streamed_and_a_failure_half_way_leaves_none(tmp_path, capsys, monkeypatch):
    from viewer.commands import pictures  # where render_frames takes frame_image from when it runs

    held = []
    real = pictures.frame_image

    def frame(*args, **kwargs):
        held.append(1)
        if len(held) == 4:
            raise PsdError("the GPU went away")  # half-way through the clip
        return real(*args, **kwargs)

    monkeypatch.setattr(pictures, "frame_image", frame)
    out = tmp_path / "frames" / "f_%03d.png"
    code, _, err = run(capsys, "render", ROBOT, "--animation", "1", "--fps", "6", "--size", "32x32", "--out", out)
    assert "the GPU went away" in one_error(code, err)
    assert listing(tmp_path) == []  # no frame, no temporary, not even the folder made for them
    monkeypatch.setattr(pictures, "frame_image", real)
    code, printed, err = run(capsys, "render", ROBOT, "--animation", "1", "--fps", "6", "--size", "32x32", "--out", out)
    assert code == 0, err
    assert listing(tmp_path / "frames") == [f"f_{k:03d}.png" for k in range(6)] and "wrote 6 frames" in printed


def test_memory_max_frames_must_be_positive(tmp_path, capsys):
    code, _, err = run(capsys, "render", ROBOT, "--animation", "0", "--fps", "1", "--max-frames", "0",
                       "--out", tmp_path / "f_%d.png")
    assert "--max-frames 0: expected a positive number of frames" in one_error(code, err)


# ------------------------------------------------------------------------------ memory: sculpt sizes
def npy_header_only(path, shape, descr="<f8"):
    """An .npy file whose header claims ``shape`` but holds no data."""
    with open(path, "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": descr, "fortran_order": False, "shape": shape})


def test_memory_an_npy_header_claiming_1e12_rows_is_refused_before_reading(tmp_path, capsys):
    """The header's 10^12 x 3 float64 (24 TB) was allocated, and the message named neither file nor option."""
    rig = tmp_path / "arm.glb"
    shutil.copy(ARM, rig)
    npy_header_only(tmp_path / "huge.npy", (10**12, 3))
    code, _, err = run(capsys, "example", "add", rig, "e", "--pose", "elbow=30", "--sculpt", tmp_path / "huge.npy")
    line = one_error(code, err)
    assert "the sculpt has 1000000000000 vertices (the rows its .npy header declares; nothing was read)" in line
    assert f"file {tmp_path / 'huge.npy'}, option --sculpt" in line
    assert rig.read_bytes() == ARM.read_bytes()


def test_memory_an_npy_shorter_than_its_header_is_refused(tmp_path):
    npy_header_only(tmp_path / "short.npy", (5, 3))
    with pytest.raises(PsdError, match=r"the file is 128 bytes, but its header's \(5, 3\) float64 array needs 248"):
        read_sculpt(tmp_path / "short.npy", 5)


def test_memory_an_obj_with_more_vertices_than_the_rig_keeps_only_the_rigs_count(tmp_path):
    """The positions past the rig's count are counted, not kept (the refusal says how many, and what it means)."""
    (tmp_path / "big.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "v 1 1 1\n" * 1000)
    with pytest.raises(PsdError, match=r"the sculpt has 1003 vertices but the rig's mesh has 3, many more: the export "
                                       r"split vertices"):
        read_sculpt(tmp_path / "big.obj", 3)


def test_a_sculpt_path_that_is_a_folder_says_so(tmp_path):
    """It said 'sculpt file not found' for a path that exists."""
    (tmp_path / "sculpt.obj").mkdir()
    with pytest.raises(PsdError) as info:
        read_sculpt(tmp_path / "sculpt.obj", 3)
    assert str(info.value).startswith("the sculpt path is a folder, not a file: expected a .obj, .glb, .gltf, .npy "
                                      "file (export the sculpt to a file and give its name)")


def test_a_sculpt_path_that_is_a_fifo_says_so_and_does_not_wait_for_a_writer(tmp_path):
    os.mkfifo(tmp_path / "sculpt.npy")
    with pytest.raises(PsdError, match=r"the sculpt path is a FIFO \(a named pipe\), not a file") as info:
        read_sculpt(tmp_path / "sculpt.npy", 3, option=None)
    assert "option" not in str(info.value)  # the viewer gives no option


def test_a_missing_sculpt_is_still_not_found(tmp_path):
    with pytest.raises(PsdError, match=r"^sculpt file not found \(file .*nothing.obj, option --sculpt\)$"):
        read_sculpt(tmp_path / "nothing.obj", 3)


@pytest.mark.parametrize("ext, fps, longest", [(".gif", "1e-3", "655.35 s"), (".apng", "0.002", "65.535 s")])
def test_traceback_an_animated_file_at_a_rate_its_delay_field_cannot_hold_is_refused(tmp_path, capsys, ext, fps,
                                                                                      longest):
    """Found by the extended fuzz campaign: `--fps 1e-3 --out clip.gif` raised OverflowError in Pillow's writer."""
    code, _, err = run(capsys, "render", ROBOT, "--animation", "1", "--fps", fps, "--size", "32x32",
                       "--out", tmp_path / f"clip{ext}")
    line = one_error(code, err)
    assert f"a frame of an animated {ext} lasts at most {longest} (its delay field)" in line
    assert listing(tmp_path) == []
