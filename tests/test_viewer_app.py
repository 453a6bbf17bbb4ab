"""The viewer window under a display (Xvfb on CI): scripted frames drive ViewerState, screenshots are checked.

Each rig runs in a subprocess (this file is also the driver: ``python tests/test_viewer_app.py RIG OUT.npz``) so the
window's GLX context never meets the test session's EGL context. The script poses the rig through the same state
methods the widgets call, captures the whole window, and the test checks that

- the mesh really changed between two poses (pixels of the 3-D viewport differ),
- the viewport region of the window equals a headless ``render_image`` of the same pose (oracle: the EGL render),
- in split view each half equals the headless render of its mode with the shared camera,
- the activations the bar plot drew equal ``Rig.example_activations`` of a freshly loaded rig (CPU reference).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CHANNEL_TOLERANCE = 5  # /255 per channel: GLX window vs EGL pbuffer on the same llvmpipe may round differently
FAILING_PIXEL_BUDGET = 0.001  # 0.1 % of viewport pixels may exceed it (Filament renderdiff's budget)
ACTIVATION_TOLERANCE = 1e-9  # the plot draws the very floats example_activations returns (float64 both)
WINDOW = (1100, 700)
POSES = {"arm": "elbow_140", "face": "joy"}  # the second pose of each run: an example far from the default
SUBPROCESS_TIMEOUT = 120


def _needs_display():
    if not os.environ.get("DISPLAY"):
        reason = "no DISPLAY: the viewer tests need an X server (run under xvfb-run, as .ci/run does)"
        print(reason)
        pytest.skip(reason)


# ------------------------------------------------------------------------------------------ driver (subprocess)
def _drive(rig_name: str, out: str) -> int:
    from viewer import paths
    from viewer.app.app import ViewerApp
    from viewer.app.state import ViewerState
    from viewer.io.rigs import load_rig

    path = str(paths.bundled_rig(rig_name))
    state = ViewerState(load_rig(path), path)
    example = POSES[rig_name]
    record: dict = {}

    def script(app: ViewerApp, frame: int) -> None:
        s = app.state
        if frame == 0:
            s.set_display(overlay=False)  # no labels over the mesh: the viewport must equal the headless render
        elif frame == 3:
            app.capture("rest")
            app.ctx.screen.use()  # (bound while the GUI is built anyway) GL_SAMPLE_BUFFERS is the bound framebuffer's
            record["window_sample_buffers"] = int(app.ctx.info["GL_SAMPLE_BUFFERS"])
        elif frame == 4:
            s.go_to_example(example)
            record["pose"] = s.effective_pose()
            app.capture("posed")
        elif frame == 6:
            record["plotted"] = dict(s.plotted)  # drawn at frame 5 with the pose set at frame 4
            s.set_split(True)
        elif frame == 8:
            app.capture("split")
        elif frame == 9:
            app.exit()

    app = ViewerApp(state, size=WINDOW, script=script)
    status = app.run()
    np.savez(out, **{f"{k}_image": v["image"] for k, v in app.captures.items()},
             **{f"{k}_viewport": np.asarray(v["viewport"]) for k, v in app.captures.items()},
             split_sides=json.dumps({k: list(v) for k, v in app.captures["split"]["sides"].items()}),
             **{f"{k}_camera": json.dumps(_camera_list(v["camera"])) for k, v in app.captures.items()},
             record=json.dumps(record), modes=json.dumps([state.mode, state.compare_mode]),
             style=json.dumps([state.lighting, list(state.background)]), status=status)
    return status


def _camera_list(c) -> list:
    return [c.azimuth_deg, c.elevation_deg, c.distance, [float(t) for t in c.target], c.fov_deg]


# ------------------------------------------------------------------------------------------ tests
def _run_driver(rig_name: str, tmp_path: Path) -> dict:
    out = tmp_path / f"{rig_name}.npz"
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp_path / "config"), PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, __file__, rig_name, str(out)], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=SUBPROCESS_TIMEOUT)
    assert done.returncode == 0, f"viewer driver failed:\n{done.stdout}\n{done.stderr}"
    data = np.load(out)
    return {k: data[k] for k in data.files}


def _region(image: np.ndarray, rect) -> np.ndarray:
    x, y, w, h = (int(v) for v in rect)
    return image[y:y + h, x:x + w, :3].astype(np.int16)


def _assert_images_match(actual: np.ndarray, expected: np.ndarray, what: str, tmp_path: Path) -> None:
    from viewer.commands import imagediff
    from viewer.io.images import save_png

    actual, expected = actual.astype(np.uint8), expected.astype(np.uint8)
    result = imagediff.compare_images(actual, expected, threshold=CHANNEL_TOLERANCE, max_fraction=FAILING_PIXEL_BUDGET)
    if not result.matches:
        save_png(tmp_path / f"{what}_actual.png", actual)
        save_png(tmp_path / f"{what}_expected.png", expected)
        save_png(tmp_path / f"{what}_diff.png", imagediff.diff_image(actual, expected))
    assert result.matches, f"{what}: {result.describe()}; images in {tmp_path}"


def _headless(gl, rig, mode: str, pose, data, size, capture: str) -> np.ndarray:
    from viewer.core.modes import MODES
    from viewer.core.camera import Camera
    from viewer.gpu.offscreen import render_image
    from viewer.gpu.renderer import DrawStyle

    az, el, dist, target, fov = json.loads(str(data[f"{capture}_camera"]))
    lighting, background = json.loads(str(data["style"]))
    vm = MODES[mode]
    r = rig.with_solver(**dict(vm.overrides)) if vm.kind == "psd" else rig
    static = r.static_inputs(vm.kind)
    weights = None
    if vm.kind == "blend":  # go_to_example sets the keys view to that example's shape alone
        example = next(e for e in rig.pose_space.examples if e.name == POSES[Path(rig.source).stem])
        weights = [1.0 if k == example.target else 0.0 for k in range(len(rig.geometry.targets))]
    frame = r.frame_inputs(pose, mode=vm.kind, weights=weights)
    image = render_image(gl, static, frame, Camera(az, el, dist, np.asarray(target), fov), size,
                         style=DrawStyle(lighting=lighting, background=tuple(background)))
    return image[:, :, :3].astype(np.int16)


@pytest.mark.slow
@pytest.mark.display
@pytest.mark.gl
@pytest.mark.parametrize("rig_name", ["arm", "face"])
def test_viewer_scripted_session(rig_name, tmp_path, gl):
    _needs_display()
    from viewer import paths
    from viewer.io.rigs import load_rig

    data = _run_driver(rig_name, tmp_path)
    assert int(data["status"]) == 0
    record = json.loads(str(data["record"]))
    # The window's own framebuffer is single-sampled (app.WINDOW_SAMPLES): hello_imgui's default 4x cost llvmpipe
    # about a third of every frame, for panels ImGui antialiases itself and a view that has its own MSAA.
    assert record["window_sample_buffers"] == 0
    rest = _region(data["rest_image"], data["rest_viewport"])
    posed = _region(data["posed_image"], data["posed_viewport"])
    h, w = posed.shape[:2]
    assert (w, h) == tuple(int(v) for v in data["posed_viewport"][2:]) and w > 200 and h > 200
    changed = np.any(np.abs(rest - posed) > CHANNEL_TOLERANCE, axis=-1).mean()
    assert changed > 0.01, f"going to {POSES[rig_name]} changed only {100 * changed:.2f} % of the viewport"

    rig = load_rig(paths.bundled_rig(rig_name))  # a fresh rig: nothing shared with the viewer process
    pose = record["pose"]
    assert pose == pytest.approx(rig.example_pose(POSES[rig_name]))
    main_mode, compare_mode = json.loads(str(data["modes"]))
    expected = _headless(gl, rig, main_mode, pose, data, (w, h), "posed")
    _assert_images_match(posed, expected, f"{rig_name}_viewport", tmp_path)

    # Activations plotted at that pose equal the CPU reference.
    reference = rig.example_activations(pose)
    plotted = record["plotted"]
    assert list(plotted) == list(reference)
    np.testing.assert_allclose([plotted[k] for k in reference], list(reference.values()), atol=ACTIVATION_TOLERANCE)
    assert plotted[POSES[rig_name]] == pytest.approx(1.0, abs=1e-6)  # cardinal: 1 at its own example

    # Split view: compare mode left, main mode right, one camera.
    split = data["split_image"]
    sides = json.loads(str(data["split_sides"]))
    x0, y0, _, vh = (int(v) for v in data["split_viewport"])
    for side, mode in (("compare", compare_mode), ("main", main_mode)):
        sx, _sy, sw, sh = sides[side]
        half = split[y0:y0 + vh, x0 + sx:x0 + sx + sw, :3].astype(np.int16)
        _assert_images_match(half, _headless(gl, rig, mode, pose, data, (sw, sh), "split"), f"{rig_name}_split_{side}",
                             tmp_path)
    if rig_name == "arm":  # at elbow 150 the corrective visibly changes the elbow (the face's keys equal PSD there)
        width = sides["compare"][2]
        left = split[y0:y0 + vh, x0 + sides["compare"][0]:x0 + sides["compare"][0] + width, :3].astype(np.int16)
        right = split[y0:y0 + vh, x0 + sides["main"][0]:x0 + sides["main"][0] + width, :3].astype(np.int16)
        differ = np.any(np.abs(left - right) > CHANNEL_TOLERANCE, axis=-1).mean()
        assert differ > 0.005, f"SSD and PSD differ on only {100 * differ:.2f} % of the split view at elbow 150"


@pytest.mark.slow
@pytest.mark.display
def test_psd_view_screenshot_and_settings(tmp_path, monkeypatch):
    """``psd view --frames N --screenshot`` saves the whole window; an interactive exit remembers size and file."""
    _needs_display()
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    out = tmp_path / "shot.png"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-m", "viewer", "view", "arm", "--frames", "3", "--screenshot", str(out),
                           "--size", "900x640"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=SUBPROCESS_TIMEOUT)
    assert done.returncode == 0, done.stderr
    from viewer.io.images import load_png

    image = load_png(out)
    assert image.shape[:2] == (640, 900)  # the whole window, panels included
    assert len(np.unique(image.reshape(-1, 4)[::97], axis=0)) > 20  # not a blank frame
    assert not (tmp_path / "config" / "psd-viewer" / "settings.json").exists()  # scripted runs remember nothing

    # Start on the arm, drop the face on the window (the GLFW drop callback), quit: the face is remembered.
    done = subprocess.run([sys.executable, __file__, "--remember", str(ROOT / "assets" / "rigs" / "face.glb")],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT)
    assert done.returncode == 0, done.stderr
    saved = json.loads((tmp_path / "config" / "psd-viewer" / "settings.json").read_text())
    assert saved["window_size"] == [960, 660]
    assert saved["last_file"] == str(ROOT / "assets" / "rigs" / "face.glb")


def _remember(path: str) -> int:
    """Driver: an interactive-style session (settings on) on the arm; ``path`` is dropped on the window at frame 1
    (through the callback GLFW calls), and the session quits by itself once it has loaded."""
    from viewer import paths
    from viewer.app.app import ViewerApp
    from viewer.app.settings import load_settings
    from viewer.app.state import ViewerState
    from viewer.io.rigs import load_rig

    def script(app, frame):
        if frame == 1:
            assert app._drop_callback is not None, "no drop callback was installed"
            app._drop_callback(None, [path])
        elif frame == 3:
            assert app.state.path == path and app.state.generation == 2, (app.state.path, app.state.messages)
            app.exit()

    arm = str(paths.bundled_rig("arm"))
    app = ViewerApp(ViewerState(load_rig(arm), arm), size=(960, 660), script=script, settings=load_settings())
    return app.run()


SKELETON_JOINTS = {"leg_joint_L_2": (0.0, 0.0, 70.0), "arm_joint_R_1": (20.0, -30.0, 45.0)}


def _skeleton(path: str, out: str) -> int:
    """Driver: the Skeleton and Sculpt sections open, two joints turned through the skeleton sliders' state
    methods, the window captured."""
    from viewer.app.app import ViewerApp
    from viewer.app.state import ViewerState
    from viewer.io.rigs import load_rig

    state = ViewerState(load_rig(path, whole_scene=True), path)
    from viewer.app.panels import NEW_AXIS

    state.open_sections = {"Skeleton", "Sculpt", "Examples", NEW_AXIS}  # every authoring widget is drawn

    def script(app, frame):
        s = app.state
        if frame == 0:
            s.set_display(overlay=False)
            names = {name: i for i, _, name in s.joint_tree()}
            for name, angles in SKELETON_JOINTS.items():
                s.select_joint(names[name])
                s.set_joint_rotation(names[name], angles)
        elif frame == 4:
            app.capture("joints")
        elif frame == 5:
            app.exit()

    app = ViewerApp(state, size=WINDOW, script=script)
    status = app.run()
    c = app.captures["joints"]
    np.savez(out, image=c["image"], viewport=np.asarray(c["viewport"]), camera=json.dumps(_camera_list(c["camera"])),
             style=json.dumps([state.lighting, list(state.background)]), mode=state.mode, status=status,
             error=str(state.error))
    return status


@pytest.mark.slow
@pytest.mark.display
@pytest.mark.gl
def test_skeleton_sliders_in_the_window_equal_the_joint_option(tmp_path, gl):
    """The viewport with joints turned through the Skeleton panel equals the headless render of psd --joint."""
    _needs_display()
    import shutil

    from viewer import paths
    from viewer.commands.main import main
    from viewer.core.camera import Camera
    from viewer.gpu.offscreen import render_image
    from viewer.gpu.renderer import DrawStyle
    from viewer.io.images import save_png
    from viewer.io.rigs import load_rig

    rig_path = tmp_path / "figure.glb"
    shutil.copy(paths.assets_dir() / "samples" / "RiggedFigure" / "glTF-Binary" / "RiggedFigure.glb", rig_path)
    assert main(["axis", "add", str(rig_path), "tension", "--min", "0", "--max", "1"]) == 0  # Sculpt section shown
    out = tmp_path / "skeleton.npz"
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp_path / "config"), PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, __file__, "--skeleton", str(rig_path), str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT)
    assert done.returncode == 0, f"viewer driver failed:\n{done.stdout}\n{done.stderr}"
    data = np.load(out)
    assert str(data["error"]) == "None"
    save_png(tmp_path / "window.png", data["image"])
    viewport = _region(data["image"], data["viewport"])
    h, w = viewport.shape[:2]
    rig = load_rig(str(rig_path))
    az, el, dist, target, fov = json.loads(str(data["camera"]))
    lighting, background = json.loads(str(data["style"]))
    kind = str(data["mode"])
    frame = rig.frame_inputs(None, mode=kind, joints=SKELETON_JOINTS)
    expected = render_image(gl, rig.static_inputs(kind), frame, Camera(az, el, dist, np.asarray(target), fov), (w, h),
                            style=DrawStyle(lighting=lighting, background=tuple(background)))[:, :, :3].astype(np.int16)
    _assert_images_match(viewport, expected, "skeleton_viewport", tmp_path)
    rest = render_image(gl, rig.static_inputs(kind), rig.frame_inputs(None, mode=kind),
                        Camera(az, el, dist, np.asarray(target), fov), (w, h),
                        style=DrawStyle(lighting=lighting, background=tuple(background)))[:, :, :3].astype(np.int16)
    assert np.any(np.abs(rest - viewport) > CHANNEL_TOLERANCE, axis=-1).mean() > 0.002  # the joints really moved


@pytest.mark.slow
@pytest.mark.display
def test_frame_phase_tool_times_every_phase(tmp_path):
    """``tools/viewer_frame_phases.py`` (docs/performance.md's frame breakdowns) still finds hello_imgui's callbacks:
    every phase of a sweeping frame is timed, and a part switched off costs nothing."""
    _needs_display()
    import re

    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp_path / "config"), PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "viewer_frame_phases.py"), "arm", "--split",
                           "--frames", "8", "--size", "640x480", "--skip", "present"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT)
    assert done.returncode == 0, done.stderr
    assert re.search(r"^arm split without present: 8 frames, median [0-9.]+ ms$", done.stdout, re.M), done.stdout
    phases = dict(re.findall(r"^  (\w+) +([0-9.]+) ms$", done.stdout, re.M))
    assert list(phases) == ["gui", "present", "imgui", "raster", "swap"], done.stdout
    assert float(phases["gui"]) > 0 and float(phases["present"]) < 0.5, done.stdout  # the present switched off


if __name__ == "__main__":
    if sys.argv[1] == "--remember":
        sys.exit(_remember(sys.argv[2]))
    if sys.argv[1] == "--skeleton":
        sys.exit(_skeleton(sys.argv[2], sys.argv[3]))
    sys.exit(_drive(sys.argv[1], sys.argv[2]))
