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
