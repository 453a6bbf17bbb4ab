"""The viewer on a large rig whose normal deltas must be derived (docs/performance.md, psd view 1M x 128): the view is
shown first without them and refined in the background once a picture is drawn; frames of a scripted run do not
wait for the refinement, a full wait does; the refined view has the normal deltas a direct solve has; closing the
window stops a refinement at its next step; the viewport builds the refined view's renderer afresh.

The thresholds are lowered so that a small synthetic rig (no NORMAL targets in its file) is "large".
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from viewer.app import solves
from viewer.app.state import ViewerState
from viewer.app.worker import Worker
from viewer.core.deform import deform_cpu
from viewer.io.rigs import load_rig
from viewer.io.synthetic import write_synthetic_rig


@pytest.fixture
def large(tmp_path, monkeypatch):
    monkeypatch.setattr(solves, "DEFER_NORMALS_VERTEX_TARGETS", 1000)
    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 2000, 6)
    s = ViewerState(load_rig(path, whole_scene=True), str(path))
    yield s
    s.close()


def test_a_large_rig_is_shown_first_without_normal_deltas_then_refined(large):
    large.wait_idle(background=False)
    first = large.view("main")
    assert first is not None and not first.normals and first.static.normal_coefficients is None
    large.poll()
    assert not large.worker.jobs, "no refinement before a picture has been drawn"
    large.picture_drawn()
    large.poll()
    assert [j.what for j in large.worker.jobs] == ["deriving normal deltas"] and large.worker.jobs[0].background
    large.wait_idle(background=False)  # what a scripted frame waits for: not the refinement
    large.wait_idle()
    full = large.view("main")
    assert full.normals and full.key == first.key and full is not first
    expected = load_rig(large.path, whole_scene=True).static_inputs("psd").normal_coefficients
    np.testing.assert_array_equal(np.asarray(full.static.normal_coefficients), np.asarray(expected))


def test_a_full_wait_refines_even_without_a_picture(large):
    large.wait_idle()
    assert large.view("main").normals


def test_small_rigs_and_files_with_normal_deltas_are_solved_whole(tmp_path):
    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 2000, 6)
    s = ViewerState(load_rig(path, whole_scene=True), str(path))
    try:
        s.wait_idle(background=False)
        assert s.view("main").normals and s.view("main").static.normal_coefficients is not None
    finally:
        s.close()


def test_closing_stops_a_background_job_at_its_next_step():
    worker = Worker(lambda text: None)
    steps = []
    started = threading.Event()

    def work(job):
        started.set()
        for _ in range(1000):
            job.check()
            steps.append(1)
            time.sleep(0.01)

    job = worker.submit("long", work, background=True)
    started.wait(5)
    worker.wait_idle(background=False)  # returns at once: only a background job is running
    assert not job.future.done()
    worker.close()
    job.future.exception(timeout=5)  # stopped (Cancelled), well before its 1000 steps
    assert len(steps) < 100
    worker.poll()  # a cancelled job is not reported as an error


@pytest.mark.gl
def test_the_viewport_rebuilds_a_refined_views_renderer(gl, large):
    from viewer.app.viewport import Viewport

    view = Viewport(gl)
    try:
        large.wait_idle(background=False)
        assert view.render(large, (64, 64), antialias=False) is not None
        preview = view.renderers[large.view("main").key]
        large.picture_drawn()
        large.wait_idle()
        assert view.render(large, (64, 64), antialias=False) is not None
        refined = view.renderers[large.view("main").key]
        assert refined is not preview and refined.static is large.view("main").static
    finally:
        view.release()


def _save_sculpt(path, points) -> None:
    time.sleep(0.02)  # a new mtime even on coarse clocks
    np.save(path, points)


def _wait_for_import(state, link, count, seconds=60.0) -> None:
    started = time.perf_counter()
    while link.imports < count and time.perf_counter() - started < seconds:
        state.poll()
        time.sleep(0.02)
    assert link.imports == count, state.error


def _linked(state, example: str, tmp_path):
    """The state at ``example``'s pose with a live link to a sculpt file of the mesh as shown there: ``(link, pose,
    posed mesh, sculpt path)``."""
    from viewer.app.sculpting import LiveLink, _stamp

    state.wait_idle()
    pose = state.base_rig.example_pose(example)
    state.pose = dict(pose)
    posed = state.base_rig.deform(pose)
    sculpt = tmp_path / "sculpt.npy"
    np.save(sculpt, posed)
    link = LiveLink(example, str(sculpt), pose, "posed", _stamp(str(sculpt)))
    state.sculpting.links[link.example] = link
    return link, pose, posed, sculpt


def test_the_live_link_replaces_a_mapped_rigs_target_in_memory_then_writes_the_file(tmp_path, monkeypatch):
    """A rig mapped copy-on-write (what psd view opens): a re-imported sculpt replaces the example's target in
    place, with no reload (the generation stays) and no copy of the other targets, and the file written behind
    it holds what is shown."""
    from viewer.io import gltf_container

    monkeypatch.setattr(gltf_container, "MAP_MIN_BYTES", 0)
    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 2000, 6)
    state = ViewerState(load_rig(path, whole_scene=True, editable=True), str(path))
    try:
        link, pose, posed, sculpt = _linked(state, "example_2", tmp_path)
        state.sculpting.add_example("example_2", str(sculpt))  # an existing example: refused, the file unchanged
        state.wait_idle()
        assert "exists already" in (state.error or "")
        state.error = None
        generation, targets = state.generation, state.base_rig.geometry.targets
        bulge = posed.copy()
        bulge[900:1100] += np.array([0.0, 0.004, 0.002], np.float32)
        _save_sculpt(sculpt, bulge)
        _wait_for_import(state, link, 1)
        assert state.generation == generation and state.base_rig.geometry.targets is targets  # no reload
        assert state.replaced_targets and "re-imported sculpt.npy into example_2" in state.messages[-1][1]
        shown = state.base_rig.deform(pose)
        state.wait_idle()  # the saver has written the file
        on_disk = load_rig(path)
        np.testing.assert_array_equal(on_disk.geometry.targets[2], state.base_rig.geometry.targets[2])
        np.testing.assert_allclose(shown, bulge, atol=1e-5)
        np.testing.assert_array_equal(on_disk.deform(pose), shown)
        assert state.error is None
    finally:
        state.close()


def test_the_live_link_solves_only_the_vertices_a_save_moved(tmp_path, monkeypatch):
    """After the import that makes the link (the Sculpt panel's add, here replacing the example's own), each save is
    compared with the sculpt the target holds: only the vertices it moved are inverse-skinned, and the target is
    the one a whole solve of the save gives, bit for bit."""
    from viewer.app.sculpting import LiveLink, _stamp
    from viewer.authoring import examples
    from viewer.io import gltf_container

    monkeypatch.setattr(gltf_container, "MAP_MIN_BYTES", 0)
    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 3000, 6)
    state = ViewerState(load_rig(path, whole_scene=True, editable=True), str(path))
    solved: list[int | None] = []
    whole = examples.sculpt_to_delta

    def counting(rig, pose, sculpt, space="posed", *, vertices=None):
        solved.append(None if vertices is None else len(vertices))
        return whole(rig, pose, sculpt, space, vertices=vertices)

    monkeypatch.setattr(examples, "sculpt_to_delta", counting)
    try:
        state.wait_idle()
        rig = state.base_rig
        pose = rig.example_pose("example_3")
        state.pose = dict(pose)
        posed = rig.deform(pose).astype(np.float64)
        sculpt = tmp_path / "sculpt.npy"
        np.save(sculpt, posed)
        link = LiveLink("example_3", str(sculpt), pose, "posed", _stamp(str(sculpt)))
        state.sculpting._import(link, replace=True, live=True)
        state.wait_idle()
        assert link.baseline is not None and link.baseline[0] is state.base_rig
        np.testing.assert_array_equal(link.baseline[1], posed)
        assert state.base_rig.geometry._vertex_triangles is not None  # made with the link, not at the first save
        solved.clear()
        for stroke in (slice(1000, 1040), slice(1020, 1100)):
            shape = np.load(sculpt)
            shape[stroke] += np.array([0.0, 0.003, 0.001])
            _save_sculpt(sculpt, shape)
            _wait_for_import(state, link, link.imports + 1)
            assert solved[-1] == stroke.stop - stroke.start  # the stroke, not the mesh
            expected, _ = whole(state.base_rig, pose, shape, "posed")
            np.testing.assert_array_equal(state.base_rig.geometry.targets[3], expected)
        state.wait_idle()
        assert state.error is None
        np.testing.assert_array_equal(load_rig(path).geometry.targets[3], state.base_rig.geometry.targets[3])
    finally:
        state.close()


def test_the_watcher_submits_a_save_without_waiting_for_a_frame(tmp_path, monkeypatch):
    """On a large rig a frame is a second: once poll has found the link re-importable in memory, a save is picked
    up by the watcher thread with no further poll, and the result is installed at the next one."""
    from viewer.app.sculpting import LiveLink, _stamp
    from viewer.io import gltf_container

    monkeypatch.setattr(gltf_container, "MAP_MIN_BYTES", 0)
    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 2000, 6)
    state = ViewerState(load_rig(path, whole_scene=True, editable=True), str(path))
    try:
        state.wait_idle()
        pose = state.base_rig.example_pose("example_4")
        posed = state.base_rig.deform(pose).astype(np.float64)
        sculpt = tmp_path / "sculpt.npy"
        np.save(sculpt, posed)
        link = LiveLink("example_4", str(sculpt), pose, "posed", _stamp(str(sculpt)))
        state.sculpting._import(link, replace=True, live=True)
        state.wait_idle()
        state.poll()  # starts the watcher and tells it the link can be re-imported in memory
        shape = posed.copy()
        shape[500:520] += np.array([0.0, 0.004, 0.0])
        _save_sculpt(sculpt, shape)
        started = time.perf_counter()
        while not state.worker.jobs and time.perf_counter() - started < 10:
            time.sleep(0.01)  # no poll here
        assert state.worker.jobs and state.sculpting.busy
        _wait_for_import(state, link, 2)
        np.testing.assert_allclose(state.base_rig.deform(pose), shape, atol=1e-5)
    finally:
        state.close()


def test_a_sculpt_changed_while_it_is_imported_is_not_kept_as_the_baseline(tmp_path, monkeypatch):
    """The baseline is the sculpt the target holds: read again after the edit, it is kept only if the file did not
    change meanwhile; else the next save is solved whole."""
    from viewer.app.sculpting import LiveLink, _stamp
    from viewer.authoring import examples
    from viewer.io import gltf_container

    monkeypatch.setattr(gltf_container, "MAP_MIN_BYTES", 0)
    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 2000, 6)
    state = ViewerState(load_rig(path, whole_scene=True, editable=True), str(path))
    read = examples.read_rig_sculpt
    sculpt = tmp_path / "sculpt.npy"

    def artist_saves_meanwhile(rig, sculpt_path, pose, space):
        points = read(rig, sculpt_path, pose, space)
        _save_sculpt(sculpt, points + 0.001)
        return points

    try:
        state.wait_idle()
        pose = state.base_rig.example_pose("example_2")
        np.save(sculpt, state.base_rig.deform(pose).astype(np.float64))
        link = LiveLink("example_2", str(sculpt), pose, "posed", _stamp(str(sculpt)))
        monkeypatch.setattr(examples, "read_rig_sculpt", artist_saves_meanwhile)
        state.sculpting._import(link, replace=True, live=True)
        state.wait_idle()
        assert link.imports == 1 and link.baseline is None
    finally:
        state.close()


def test_the_live_link_edits_and_reloads_a_rig_read_into_memory(tmp_path):
    """A small file is read, not mapped: its targets cannot be written in place, so a re-import is the edit and
    reload it always was."""
    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 2000, 6)
    state = ViewerState(load_rig(path, whole_scene=True, editable=True), str(path))
    try:
        link, pose, posed, sculpt = _linked(state, "example_1", tmp_path)
        generation = state.generation
        bulge = posed.copy()
        bulge[100:200] += np.float32(0.003)
        _save_sculpt(sculpt, bulge)
        _wait_for_import(state, link, 1)
        state.wait_idle()
        assert state.generation > generation  # reloaded
        np.testing.assert_allclose(state.base_rig.deform(pose), bulge, atol=1e-5)
    finally:
        state.close()


@pytest.mark.gl
def test_the_viewport_uploads_the_replaced_target_into_the_renderer_it_has(gl, tmp_path, monkeypatch):
    """Positions and normals drawn after a target is replaced in place equal the CPU's, also at the vertices
    outside the moved ones whose normal deltas changed (the ring around them, which reaches lower and higher
    vertex indices): only that target's texels are written again, by a writer made once a link exists."""
    from viewer.app.sculpting import LiveLink
    from viewer.app.viewport import Viewport
    from viewer.io import gltf_container

    monkeypatch.setattr(gltf_container, "MAP_MIN_BYTES", 0)
    path = tmp_path / "rig.glb"
    write_synthetic_rig(path, 2000, 6)
    state = ViewerState(load_rig(path, whole_scene=True, editable=True), str(path))
    view = Viewport(gl)
    try:
        state.wait_idle()
        state.pose = dict(state.base_rig.example_pose("example_3"))
        assert view.render(state, (64, 64), antialias=False) is not None
        before = state.base_rig.deform(state.pose)
        renderer, draws = view.renderers[state.view("main").key], view.draws
        assert renderer._texel_writer is None  # nothing linked: nothing made for it
        state.sculpting.links["example_3"] = LiveLink("example_3", str(tmp_path / "none.npy"), state.pose, "posed",
                                                      None)  # a live link (nothing is saved to it here)
        view.render(state, (64, 64), antialias=False)
        del state.sculpting.links["example_3"]
        writer = renderer._texel_writer
        assert writer is not None and (writer._shaders or not writer.compute)  # compiled before the first save
        draws = view.draws
        g = state.base_rig.geometry
        normals_before = renderer.read_normals()
        delta = np.asarray(g.targets[3]).copy()
        delta[500:700] = delta[500:700] * 3.0 + np.float32(0.01)
        replaced = g.replace_target(3, delta)
        assert replaced.moved.tolist() == list(range(500, 700))
        assert replaced.normals.min() < 500 and replaced.normals.max() >= 700  # the ring reaches beyond them
        state.targets_replaced(replaced)
        view.render(state, (64, 64), antialias=False)
        assert view.renderers[state.view("main").key] is renderer and view.draws == draws + 1  # drawn, not rebuilt
        after = state.base_rig.deform(state.pose)
        assert np.abs(after - before).max() > 1e-3  # the new target shows, on the CPU and (uploaded) on the GPU
        np.testing.assert_allclose(renderer.read_positions(), after, atol=1e-5)
        prepared, frame = state.frame_inputs("main")
        _, cpu_normals = deform_cpu(prepared.static, frame)
        normals = renderer.read_normals()
        ring = np.setdiff1d(replaced.normals, replaced.moved)
        assert np.abs(normals[ring] - normals_before[ring]).max() > 1e-4  # the ring's normals changed too
        np.testing.assert_allclose(normals, cpu_normals, atol=1e-5)
    finally:
        view.release()
        state.close()
