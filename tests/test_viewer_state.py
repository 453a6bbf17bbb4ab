"""ViewerState, settings and ``psd view`` dispatch without a display (the same methods the widgets call)."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest

from rig_factory import write_chain_rig
from viewer.app import launch
from viewer.app.settings import Settings, load_settings, save_settings, settings_path
from viewer.app.state import LIGHTING_PRESETS, ViewerState
from viewer.core.rig import load_rig
from viewer.errors import PsdError


@pytest.fixture
def state(tmp_path):
    path = tmp_path / "chain.glb"
    write_chain_rig(path)
    s = ViewerState(load_rig(path), str(path))
    s.wait_idle()
    yield s
    s.close()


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


def test_lighting_presets_are_the_renderers():
    from viewer.gpu.renderer import LIGHTING_IDS

    assert set(LIGHTING_PRESETS) == set(LIGHTING_IDS)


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


def test_parse_size():
    assert launch.parse_size("900x640") == (900, 640)
    for bad in ("900", "axb", "10x10", "900x640x2"):
        with pytest.raises(PsdError, match="--size"):
            launch.parse_size(bad)


def test_view_without_display_renders_a_sheet(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    calls = []
    from viewer.gpu import jobs

    monkeypatch.setattr(jobs, "render_sheet_file", lambda rig, out: calls.append((rig.source, out)))
    path = tmp_path / "chain.glb"
    write_chain_rig(path)
    args = types.SimpleNamespace(rig=str(path), frames=None, screenshot=None, size="1280x800", fallback=None)
    assert launch.run_view(args, str(path)) == 0
    assert calls == [(str(path), "out/chain_sheet.png")]
    assert "no display" in capsys.readouterr().out
    args.size = "12"
    assert launch.run_view(args, str(path)) == 2
    assert "--size" in capsys.readouterr().err
