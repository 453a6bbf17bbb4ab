"""ViewerState, settings and ``psd view`` dispatch without a display (the same methods the widgets call)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from rig_factory import write_chain_rig
from viewer.app import launch
from viewer.app.settings import Settings, load_settings, save_settings, settings_path
from viewer.app.state import LIGHTING_PRESETS, ViewerState
from viewer.io.rigs import load_rig
from viewer.errors import PsdError


@pytest.fixture
def state(tmp_path):
    path = tmp_path / "chain.glb"
    write_chain_rig(path)
    s = ViewerState(load_rig(path), str(path))
    s.wait_idle()
    yield s
    s.close()


def test_remembered_display_settings_are_applied(state):
    from viewer.app.app import ViewerApp
    from viewer.app.settings import Settings

    ViewerApp(state, settings=Settings(lighting="headlight", background=(0.5, 0.25, 0.0)))
    assert (state.lighting, state.background) == ("headlight", (0.5, 0.25, 0.0))
    ViewerApp(state, settings=Settings(lighting="no such preset"))
    assert state.lighting == "headlight" and state.error is None  # a stale name keeps the current preset
    state.set_display(background=(0.1, 0.2, 0.3))
    ViewerApp(state)  # no settings (scripted runs): nothing remembered is applied
    assert state.background == (0.1, 0.2, 0.3)


def test_pose_methods_clamp_reset_and_go_to_example(state):
    state.set_axis("bend", 500.0)
    assert state.pose["bend"] == 120.0  # clamped to the axis max
    state.nudge_axis("bend", -10)
    assert state.pose["bend"] == pytest.approx(120.0 - 0.1 * 120.0)
    state.go_to_example("twist_90")
    assert state.pose == {"bend": 0.0, "twist": 90.0, "tension": 0.0}
    state.reset_axis("twist")
    assert state.pose["twist"] == 0.0
    state.set_axis("bend", float("nan"))
    assert state.error and "finite" in state.error


def test_activations_equal_rig_reference_and_sweep_passes_examples(state, tmp_path):
    state.set_axis("bend", 45.0)
    state.set_axis("tension", 0.3)
    reference = load_rig(state.path).example_activations(state.pose)
    assert state.activations() == pytest.approx(reference, abs=1e-12)
    xs, curves = state.sweep("bend")
    assert xs[0] == 0.0 and xs[-1] == 120.0
    state.set_axis("tension", 0.0)
    xs, curves = state.sweep("bend")
    i = int(np.argmin(np.abs(xs - 60.0)))
    assert xs[i] == pytest.approx(60.0) and curves["bend_60"][i] == pytest.approx(1.0, abs=1e-9)


def test_set_solver_resolves_on_the_worker_and_rejects_bad_values(state):
    before = state.view().key
    state.set_solver(sigma=0.8, polynomial=1)
    assert state.view().key == before  # the old solve is shown until the new one lands
    state.wait_idle()
    assert state.is_current() and state.diagnostics()["sigma"] == 0.8
    state.set_solver(sigma=-1.0)
    assert "sigma" in state.error and state.solver.sigma == 0.8
    state.set_solver(sigma="auto", polynomial=-1)
    state.wait_idle()
    assert state.diagnostics()["sigma_chosen_by_loo"] is True


def test_modes_and_frame_inputs(state):
    assert state.available_modes() == ["ssd", "psd", "wpsd", "shepard"]
    for mode in state.available_modes():
        state.set_mode(mode)
        state.wait_idle()
        prepared, frame = state.frame_inputs()
        assert prepared.mode.key == mode and prepared.static.vertex_count == state.base_rig.vertex_count
    state.set_mode("blend")
    assert "not available" in state.error


def test_bad_file_keeps_the_current_rig(state, tmp_path):
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00junk")
    old = state.base_rig
    state.open_file(str(bad))
    state.wait_idle()
    assert state.base_rig is old and "bad.glb" in state.error


def test_every_lighting_preset_is_accepted_and_reaches_the_shader_branch_of_its_name(state):
    """The viewer's lighting menu (LIGHTING_PRESETS): each preset is accepted, and the ``u_lighting`` id the renderer
    sends for it selects the mesh.frag branch that lights that way; an unknown name is refused and changes nothing."""
    import re

    from viewer import paths
    from viewer.gpu.renderer import DrawStyle

    frag = (paths.shaders_dir() / "mesh.frag").read_text(encoding="utf-8")
    body = frag[frag.index("vec3 color;"):frag.index("color = tone_map(color);")]
    branches = {int(i): code for i, code in re.findall(r"u_lighting == (\d+)\) \{([^}]*)\}", body)}
    default = body[body.rindex("else {"):]
    lit_by = {"normals": "0.5 + 0.5 * n", "headlight": "headlight_lighting(", "studio": "studio_lighting("}
    assert sorted(LIGHTING_PRESETS) == sorted(lit_by)
    for preset in LIGHTING_PRESETS:
        state.set_display(lighting=preset)
        assert state.lighting == preset and state.error is None
        code = branches.get(DrawStyle(lighting=state.lighting).lighting_id(), default)
        assert lit_by[preset] in code, (preset, code)
    state.set_display(lighting="sunset")
    assert state.lighting == LIGHTING_PRESETS[-1] and "sunset" in state.error


def test_settings_round_trip_and_malformed_files(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    assert settings_path() == tmp_path / "psd-viewer" / "settings.json"
    assert load_settings() == Settings()  # missing: defaults
    s = Settings(window_size=(1000, 700))
    s.remember_file(str(tmp_path / "a.glb"))
    save_settings(s)
    assert load_settings() == s
    settings_path().write_text("{not json")
    assert load_settings() == Settings()
    settings_path().write_text(json.dumps({"window_size": [10, "x"], "last_file": 3, "background": [2, 0, 0]}))
    assert load_settings() == Settings()


def test_window_size():
    from viewer.commands.view import window_size

    assert window_size("900x640") == (900, 640)
    for bad in ("900", "axb", "10x10", "900x640x2"):
        with pytest.raises(PsdError, match="--size"):
            window_size(bad)


def test_view_without_display_renders_a_sheet(tmp_path, monkeypatch, capsys):
    from viewer.commands import pictures
    from viewer.commands.main import main

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    calls = []

    def sheet(rig, **options):
        calls.append(rig.source)
        return np.zeros((16, 16, 4), np.uint8)

    monkeypatch.setattr(pictures, "render_sheet", sheet)
    path = tmp_path / "chain.glb"
    write_chain_rig(path)
    assert main(["view", str(path), "--size", "1280x800"]) == 0
    assert calls == [str(path)] and (tmp_path / "out" / "chain_sheet.png").is_file()
    assert "no display" in capsys.readouterr().out
    assert main(["view", str(path), "--size", "12"]) == 2
    assert "--size" in capsys.readouterr().err


def test_view_of_a_clip_without_display_renders_its_frame(tmp_path, monkeypatch, capsys):
    """``psd view robot --animation Walking --time 0.5`` with no display draws the frame ``psd render --label``
    draws there (named after the clip by default); a clip the file lacks, or a time with no clip, is refused."""
    from viewer.commands.main import main
    from viewer.io.images import load_png

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    assert main(["view", "robot", "--animation", "Walking", "--time", "0.5"]) == 0
    assert "rendered robot in Walking at 0.5 s to out/robot_Walking.png" in capsys.readouterr().out
    assert main(["render", "robot", "--animation", "10", "--time", "0.5", "--label", "--out", "render.png"]) == 0
    view, render = load_png(tmp_path / "out" / "robot_Walking.png"), load_png(tmp_path / "render.png")
    assert np.array_equal(view, render)
    assert main(["view", "robot", "--animation", "Walking", "--time", "0"]) == 0  # another time, another frame
    assert not np.array_equal(load_png(tmp_path / "out" / "robot_Walking.png"), render)
    capsys.readouterr()
    assert main(["view", "robot", "--animation", "Moonwalk"]) == 2
    assert "unknown animation 'Moonwalk'; the file has 0:Dance, 1:Death" in capsys.readouterr().err
    assert main(["view", "robot", "--time", "1"]) == 2
    assert "--time 1 needs --animation NAME|INDEX" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ framing
FIT_TOLERANCE = 1e-9  # the fit is closed-form in float64; the projection below is the same arithmetic reordered
CENTRING_TOLERANCE = 0.01  # in NDC: three centring steps leave the projected midpoint this close to the centre
MIN_FILL = 0.7  # a framed bundled rig reaches at least 70 % of the viewport's half-extent in its binding direction


def _ndc(camera, points, aspect):
    """Project with the camera's own matrices (viewer/core/camera.py), not with fit_camera's arithmetic."""
    h = np.c_[np.asarray(points, np.float64), np.ones(len(points))] @ camera.view_projection(aspect).T
    return h[:, :2] / h[:, 3:4]


@pytest.mark.parametrize("aspect", [0.45, 1.0, 1.8])
def test_fit_camera_fills_the_viewport_and_centres_the_points(aspect):
    from viewer.core.camera import FRAMING_FILL, fit_camera

    rng = np.random.default_rng(3)
    points = rng.normal(size=(500, 3)) * [0.6, 0.05, 0.2] + [3.0, -1.0, 0.5]  # long and thin, off the origin
    cam = fit_camera(points, aspect=aspect)
    ndc = _ndc(cam, points, aspect)
    extent = np.abs(ndc).max(axis=0)
    assert np.all(extent <= FRAMING_FILL + FIT_TOLERANCE)
    assert extent.max() == pytest.approx(FRAMING_FILL, abs=1e-6)  # the binding direction touches the margin
    mid = 0.5 * (ndc.max(axis=0) + ndc.min(axis=0))
    assert np.all(np.abs(mid) < CENTRING_TOLERANCE)


@pytest.mark.parametrize("rig_name, aspect", [("arm", 1.3), ("arm", 0.45), ("face", 1.3), ("face", 0.45)])
def test_default_framing_of_the_bundled_rigs(rig_name, aspect):
    """Every example pose stays inside the view, and the mesh at the default pose fills a good part of it."""
    from viewer import paths

    rig = load_rig(paths.bundled_rig(rig_name))
    s = ViewerState(rig, str(paths.bundled_rig(rig_name)))
    try:
        s.frame_mesh(aspect)
        for name in [None] + rig.example_names:
            ndc = _ndc(s.camera, rig.deform(None if name is None else rig.example_pose(name), mode="ssd"), aspect)
            assert np.all(np.abs(ndc) <= 1.0), name
        rest = np.abs(_ndc(s.camera, rig.deform(None, mode="ssd"), aspect)).max(axis=0)
        assert rest.max() >= MIN_FILL, f"{rig_name} fills only {100 * rest.max():.0f} % of the half-extent"
    finally:
        s.close()


# ------------------------------------------------------------------------------------------ panels helpers
def test_pad_labels_do_not_overlap_each_other_or_markers():
    from viewer.app.panels import label_offsets

    # The face's crowded corner: fear, anger and disgust a few pixels apart (pixel coordinates, y down).
    markers = [(116.0, 204.0), (106.0, 231.0), (102.0, 204.0), (257.0, 213.0), (103.0, 299.0), (213.0, 196.0)]
    sizes = [(40.0, 15.0), (50.0, 15.0), (28.0, 15.0), (24.0, 15.0), (54.0, 15.0), (54.0, 15.0)]
    bounds = (60.0, 155.0, 280.0, 385.0)
    offsets = label_offsets(sizes, markers, marker_radius=5, bounds=bounds)
    rects = [(mx + dx - w / 2, my + dy - h / 2, mx + dx + w / 2, my + dy + h / 2)
             for (w, h), (mx, my), (dx, dy) in zip(sizes, markers, offsets)]

    def hit(a, b):
        return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]

    for i, a in enumerate(rects):
        assert bounds[0] <= a[0] and a[2] <= bounds[2] and bounds[1] <= a[1] and a[3] <= bounds[3], i
        assert not any(hit(a, b) for b in rects[:i]), i
        assert not any(hit(a, (x - 5, y - 5, x + 5, y + 5)) for x, y in markers), i


def test_signed_values_never_print_minus_zero():
    from viewer.app.panels import _signed

    assert [_signed(v) for v in (-1e-17, -0.004, 0.0, 0.42, -0.17)] == ["+0.00", "+0.00", "+0.00", "+0.42", "-0.17"]


# ------------------------------------------------------------------------------------------ worker progress
def test_solve_progress_is_shown_while_the_worker_runs(state, monkeypatch):
    """A long solve reports fractions through Rig.solve(progress=...); the window shows them, then the result."""
    import threading

    from viewer.app.panels import spinner_text
    from viewer.core.rig import Rig

    release, reported = threading.Event(), threading.Event()
    original = Rig.solve

    def slow_solve(self, progress=None):
        if progress is not None:
            progress(0.25)
            reported.set()
            assert release.wait(30)
        return original(self, progress)

    monkeypatch.setattr(Rig, "solve", slow_solve)
    before = state.view().key
    state.set_solver(sigma=0.7)
    assert reported.wait(30)
    state.poll()
    assert state.busy and state.jobs[0].progress == 0.25 and "25%" in spinner_text(state)
    assert state.view().key == before  # the old solve keeps rendering meanwhile
    release.set()
    state.wait_idle()
    assert not state.busy and state.is_current() and state.diagnostics()["sigma"] == 0.7


# ------------------------------------------------------------------------------------------ animation
def test_psd_follows_an_animated_joint(tmp_path):
    """With a clip playing, the bend axis is read from the animated joint; activations and the mesh follow."""
    from scipy.spatial.transform import Rotation

    path = tmp_path / "animated.glb"
    times = np.array([0.0, 1.0])
    quats = Rotation.from_euler("z", [[0.0], [60.0]], degrees=True).as_quat()  # node 2 is the bend joint, axis +Z
    write_chain_rig(path, rotation_animation=(2, times, quats))
    s = ViewerState(load_rig(path), str(path))
    try:
        s.wait_idle()
        s.set_axis("tension", 0.3)
        s.set_animation(0)
        assert s.playing
        s.set_time(1.0)
        shown = s.effective_pose()
        assert shown["bend"] == pytest.approx(60.0, abs=1e-4) and shown["tension"] == 0.3
        fresh = load_rig(path)
        assert s.activations() == pytest.approx(fresh.example_activations(shown), abs=1e-9)
        assert s.activations()["bend_60"] > 0.5
        _, end = s.frame_inputs()
        s.set_time(0.0)
        assert s.effective_pose()["bend"] == pytest.approx(0.0, abs=1e-4)
        _, start = s.frame_inputs()
        assert not np.allclose(start.bone_texels, end.bone_texels)
        s.advance(0.5)
        assert s.time == pytest.approx(0.5)
        s.go_to_example("bend_120")  # going to an example pauses the clip
        assert not s.playing
    finally:
        s.close()


def test_unreachable_display_is_one_line_with_glfw_reason(tmp_path, monkeypatch, capsys):
    """DISPLAY set to a server that is not there: glfw's own error is folded into the line, no Python warning."""
    import warnings

    monkeypatch.setenv("DISPLAY", ":7777")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a leaked GLFWError warning fails the test
        problem = launch.display_problem()
    assert problem is not None and problem.startswith("glfw could not initialise the display")
    assert ":7777" in problem


def test_half_precision_toggle_reprepares_with_float16_rows(state):
    state.set_axis("bend", 60.0)
    state.wait_idle()
    full = state.frame_inputs("main")[0].static
    assert full.coefficients.dtype == np.float32 and not state.half_precision
    state.set_half_precision(True)
    state.wait_idle()
    prepared, frame = state.frame_inputs("main")
    assert state.half_precision and state.is_current() and prepared.static.coefficients.dtype == np.float16
    half = prepared.rig.deform(state.pose)
    exact = load_rig(state.path).deform(state.pose)
    top = float(np.abs(load_rig(state.path).geometry.targets).max())
    assert 0 < np.abs(half - exact).max() <= 2e-3 * top
    state.set_half_precision(False)
    state.wait_idle()
    assert state.frame_inputs("main")[0].static.coefficients.dtype == np.float32


def test_the_window_is_redrawn_less_often_only_while_it_waits_for_the_worker(state):
    """The frame-rate cap (``viewer.app.app.frame_rate_cap``): none when idle (hello_imgui's own idling then
    applies), none while a solve the picture needs runs, while the user touches the window or while an animation
    plays; the cap while only refinements in the background run, or a live-link re-import, once they have run for
    a moment (a short job is not made to wait out a capped frame)."""
    import threading

    from viewer.app.app import WAITING_AFTER_SECONDS, WAITING_FPS, frame_rate_cap

    release = threading.Event()
    try:
        assert frame_rate_cap(state, False) == 0.0
        state.worker.submit("a solve", lambda job: release.wait(10))
        time.sleep(WAITING_AFTER_SECONDS)
        assert frame_rate_cap(state, False) == 0.0  # drawn as soon as it lands
        release.set()
        state.wait_idle()
        release.clear()
        state.worker.submit("normal deltas", lambda job: release.wait(10), background=True)
        assert frame_rate_cap(state, False) == 0.0  # just started: perhaps over in a blink
        time.sleep(WAITING_AFTER_SECONDS)
        assert frame_rate_cap(state, False) == WAITING_FPS
        assert frame_rate_cap(state, True) == 0.0  # the user moves the mouse, drags a slider
        state.playing = True
        assert frame_rate_cap(state, False) == 0.0
        state.playing = False
        release.set()
        state.wait_idle()
        release.clear()
        state.sculpting._busy = True  # a re-import on its way: the picture waits for it
        state.worker.submit("re-importing", lambda job: release.wait(10))
        time.sleep(WAITING_AFTER_SECONDS)
        assert frame_rate_cap(state, False) == WAITING_FPS
    finally:
        release.set()
        state.sculpting._busy = False
