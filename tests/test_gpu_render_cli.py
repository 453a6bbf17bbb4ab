"""``psd render``: exit codes, PNG sizes, every option (--size, --camera, --compare, --heatmap, --wireframe,
--sheet, --animation), labels, the default framing; bad --size / --camera / --sheet input is one line and status 2.
Each command makes (and releases) its own headless context, as a user's run does."""

from __future__ import annotations

import numpy as np
import pytest

from viewer import paths
from viewer.commands.main import main
from viewer.core.camera import TIGHT_FRAMING_MARGIN, frame_points
from viewer.io.rigs import load_rig
from viewer.commands import framing, pictures
from viewer.commands.compose import LABEL_HEIGHT, PANEL_GAP
from viewer.io.images import load_png

pytestmark = pytest.mark.gl

BACKGROUND = np.array([43, 46, 51])  # DrawStyle().background (0.17, 0.18, 0.20) in 8-bit sRGB
ROBOT = paths.assets_dir() / "samples" / "RobotExpressive" / "RobotExpressive.glb"
MORPH_ONLY = paths.assets_dir() / "samples" / "SimpleMorph" / "glTF" / "SimpleMorph.gltf"


@pytest.fixture(autouse=True)
def _egl(gl):
    """Skip without EGL; the ``gl`` fixture also makes the session context current again afterwards."""


def render(capsys, tmp_path, *argv, name="out.png"):
    out = tmp_path / name
    try:
        code = main(["render", *[str(a) for a in argv], "--out", str(out)])
    except SystemExit as error:  # argparse usage errors
        code = error.code
    captured = capsys.readouterr()
    return code, out, captured.out, captured.err


def covered(image: np.ndarray) -> np.ndarray:
    """Pixels that are not the clear colour (the mesh)."""
    return np.abs(image[..., :3].astype(int) - BACKGROUND).max(axis=2) > 6


def test_single_frame_size_label_and_framing(capsys, tmp_path):
    """--size is the written image's size; the caption is drawn inside it, and only with --label."""
    code, out, stdout, err = render(capsys, tmp_path, "arm", "--pose", "elbow=120", "--size", "240x180")
    assert code == 0 and err == "" and "240x180" in stdout
    frame = load_png(out)
    assert frame.shape == (180, 240, 4)
    code, labelled, _, _ = render(capsys, tmp_path, "arm", "--pose", "elbow=120", "--size", "240x180", "--label",
                                  name="labelled.png")
    image = load_png(labelled)
    assert image.shape == (180, 240, 4)
    changed = np.abs(image.astype(int) - frame.astype(int)).max(axis=2) > 0
    assert changed[:LABEL_HEIGHT].sum() > 50 and not changed[LABEL_HEIGHT:].any(), "the caption band, nothing else"
    mesh = covered(frame)
    rows, cols = np.nonzero(mesh)
    # The camera frames the mesh: it fills the frame on its tighter side and is cut nowhere.
    assert max((rows.max() - rows.min()) / frame.shape[0], (cols.max() - cols.min()) / frame.shape[1]) > 0.8
    assert not (mesh[0].any() or mesh[-1].any() or mesh[:, 0].any() or mesh[:, -1].any())


def test_compare_puts_ssd_and_psd_side_by_side(capsys, tmp_path):
    code, out, _, _ = render(capsys, tmp_path, "arm", "--pose", "elbow=135", "--compare", "ssd", "--size", "321x160",
                             "--label")
    assert code == 0
    image = load_png(out)
    assert image.shape == (160, 321, 4), "exactly --size, the left panel 160 wide and the right 161"
    left, right = image[:, :159], image[:, 160:319]
    assert covered(left).mean() > 0.05 and covered(right).mean() > 0.05
    assert (np.abs(left.astype(int) - right.astype(int)).max(axis=2) > 20).mean() > 0.01, "PSD differs from SSD"


def test_compare_blend_on_a_face(capsys, tmp_path):
    code, out, _, _ = render(capsys, tmp_path, "face", "--example", "joy", "--compare", "blend", "--size", "200x120")
    assert code == 0 and load_png(out).shape == (120, 200, 4)


def test_heatmap_has_a_legend_and_hot_pixels(capsys, tmp_path):
    code, out, _, _ = render(capsys, tmp_path, "arm", "--pose", "elbow=135", "--heatmap", "--size", "200x200")
    assert code == 0
    image = load_png(out)
    assert image.shape == (200, 200, 4), "the legend is drawn inside the frame"
    legend = image[200 - 40:200 - 6, 6:200 - 6, :3].astype(int)
    assert legend[..., 0].max() > 200 and legend[..., 2].max() > 100, "a blue-to-red colour bar"
    frame = image[:150, :, :3].astype(int)
    assert ((frame[..., 0] > frame[..., 2] + 60) & covered(image[:150])).sum() > 20


def test_wireframe_darkens_edges(capsys, tmp_path):
    _, plain, _, _ = render(capsys, tmp_path, "arm", "--size", "160x160", name="plain.png")
    code, wire, _, _ = render(capsys, tmp_path, "arm", "--size", "160x160", "--wireframe", name="wire.png")
    assert code == 0
    a, b = load_png(plain)[..., :3].astype(int).sum(axis=2), load_png(wire)[..., :3].astype(int).sum(axis=2)
    assert ((b < a - 40).mean()) > 0.01


def test_camera_option_moves_the_view(capsys, tmp_path):
    _, default, _, _ = render(capsys, tmp_path, "arm", "--size", "120x120", name="a.png")
    code, far, _, _ = render(capsys, tmp_path, "arm", "--size", "120x120", "--camera", "90,30,6", name="b.png")
    assert code == 0
    assert covered(load_png(far)).mean() < 0.5 * covered(load_png(default)).mean()


def test_animation_frame_is_labelled(capsys, tmp_path):
    code, out, _, _ = render(capsys, tmp_path, ROBOT, "--animation", "0", "--time", "0.5", "--size", "96x96",
                             "--label")
    assert code == 0 and load_png(out).shape == (96, 96, 4)
    rig = load_rig(ROBOT)
    assert pictures.pose_label(rig, None, "blend", animation=0, time=0.5) == f"blend  {rig.scene.animations[0].name} t=0.5s"


def test_sheet_wraps_into_bands_of_pose_pairs(capsys, tmp_path):
    code, out, stdout, _ = render(capsys, tmp_path, "arm", "--sheet", "--size", "64x64")
    assert code == 0 and "contact sheet" in stdout
    columns = len(framing.sheet_poses(load_rig(paths.bundled_rig("arm"))))
    bands = -(-columns // pictures.SHEET_MAX_COLUMNS)
    image = load_png(out)
    cell_h = 64  # labels are drawn inside the panels
    band_h = 2 * cell_h + 3 * PANEL_GAP
    assert image.shape[1] == pictures.SHEET_MAX_COLUMNS * (64 + PANEL_GAP) + PANEL_GAP
    assert image.shape[0] == bands * band_h + (bands - 1) * pictures.SHEET_BAND_GAP


def test_frame_points_is_tight_and_contains_every_point():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(500, 3)) * [0.3, 1.0, 0.2] + [2.0, -1.0, 0.5]
    for aspect in (0.5, 1.0, 2.0):
        camera = frame_points(points, azimuth_deg=30.0, elevation_deg=10.0, aspect=aspect)
        clip = np.c_[points, np.ones(len(points))] @ camera.view_projection(aspect).T
        ndc = np.abs(clip[:, :2] / clip[:, 3:])
        assert ndc.max() <= 1.0 / TIGHT_FRAMING_MARGIN + 1e-9
        assert ndc.max() > 0.98 / TIGHT_FRAMING_MARGIN, "tight on the limiting side"


@pytest.mark.parametrize("argv, needle", [
    (["arm", "--size", "12x"], "--size '12x' is not WIDTHxHEIGHT"),
    (["arm", "--size", "10x10"], "between 16x16 and 8192x8192"),
    (["arm", "--size", "wide"], "WIDTHxHEIGHT"),
    (["arm", "--camera", "1,2"], "AZIMUTH,ELEVATION,DISTANCE"),
    (["arm", "--camera", "0,0,-1"], "distance > 0"),
    (["arm", "--camera", "0,nan,1"], "finite"),
    (["arm", "--compare", "psd"], "invalid choice"),
    (["arm", "--sheet", "--size", "3x3"], "between 16x16 and 8192x8192"),
    ([str(MORPH_ONLY), "--sheet"], "--sheet needs a rig with examples"),
    (["arm", "--pose", "knee=3"], "knee"),
])
def test_bad_render_input_is_one_line_and_status_2(capsys, tmp_path, argv, needle):
    code, out, _, err = render(capsys, tmp_path, *argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err
    assert not out.exists()


def test_an_explicit_sheet_size_is_the_panel_size_even_when_it_is_the_frame_default(monkeypatch, capsys, tmp_path):
    """--sheet --size 960x720 means 960x720 panels (it used to fall back to 300x300 because it equals the frame
    default); without --size the panels are 300x300."""
    cells = []

    def fake_sheet(rig, *, cell, style, orbit, warn=None, target=None):
        cells.append(cell)
        return np.zeros((16, 16, 4), np.uint8)

    monkeypatch.setattr(pictures, "render_sheet", fake_sheet)  # where psd render takes it from when it runs
    assert render(capsys, tmp_path, "arm", "--sheet", "--size", "960x720")[0] == 0
    assert render(capsys, tmp_path, "arm", "--sheet")[0] == 0
    assert cells == [(960, 720), pictures.SHEET_CELL]


ANIMATED = paths.assets_dir() / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb"


def test_a_clip_renders_every_frame_at_the_size_with_one_camera(capsys, tmp_path):
    """--fps: numbered files, or one animated GIF / APNG, every frame exactly --size; a single frame rendered on
    its own is the same picture as that frame of the sequence (one camera per clip)."""
    from PIL import Image

    pattern = tmp_path / "frames" / "walk_%03d.png"
    code, _, stdout, err = render(capsys, tmp_path, ANIMATED, "--animation", "0", "--fps", "4", "--size", "80x60",
                                  name=str(pattern.relative_to(tmp_path)))
    assert code == 0, err
    duration = load_rig(ANIMATED).scene.animations[0].duration
    frames = sorted((tmp_path / "frames").iterdir())
    assert len(frames) == int(duration * 4 + 1e-9) + 1 and frames[0].name == "walk_000.png"
    assert all(load_png(f).shape == (60, 80, 4) for f in frames)
    code, single, _, _ = render(capsys, tmp_path, ANIMATED, "--animation", "0", "--time", "0.5", "--size", "80x60",
                                name="t05.png")
    assert load_png(single).tobytes() == load_png(frames[2]).tobytes(), "t = 0.5 s is frame 2 at 4 fps"
    for ext in ("gif", "apng"):
        code, clip, stdout, _ = render(capsys, tmp_path, ANIMATED, "--animation", "0", "--fps", "4", "--size",
                                       "80x60", name=f"clip.{ext}")
        assert code == 0 and f"{len(frames)} frames" in stdout
        with Image.open(clip) as im:
            assert im.size == (80, 60) and getattr(im, "n_frames", 1) == len(frames)


@pytest.mark.parametrize("argv, needle", [
    (["--fps", "4"], "--fps needs --animation"),
    (["--animation", "0", "--fps", "4"], "needs a numbered name"),
    (["--animation", "0", "--fps", "0"], "expected a rate"),
])
def test_bad_clip_options_are_one_line(capsys, tmp_path, argv, needle):
    code, out, _, err = render(capsys, tmp_path, ANIMATED, *argv)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err


def test_target_looks_at_the_given_point(capsys, tmp_path):
    rig = load_rig(paths.bundled_rig("arm"))
    tip = rig.deform({"elbow": 90.0}).max(axis=0)
    _, centred, _, _ = render(capsys, tmp_path, "arm", "--pose", "elbow=90", "--size", "96x96", name="c.png")
    code, aimed, _, err = render(capsys, tmp_path, "arm", "--pose", "elbow=90", "--size", "96x96", "--target",
                                 ",".join(f"{v:.4f}" for v in tip), "--camera", "20,12,0.3", name="t.png")
    assert code == 0, err
    assert covered(load_png(aimed)).mean() != covered(load_png(centred)).mean()
    code, _, _, err = render(capsys, tmp_path, "arm", "--target", "1,2", name="bad.png")
    assert code == 2 and "--target '1,2' is not X,Y,Z" in err
