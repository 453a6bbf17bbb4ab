"""The viewer's 3-D view draws only what changed: nothing when nothing changed, a fast single-sample picture (at a
lower resolution for a large view) while something changes, one 4x MSAA picture once it has been still."""

from __future__ import annotations

import time

import pytest

from viewer import paths
from viewer.app import viewport as viewport_module
from viewer.app.state import ViewerState
from viewer.app.viewport import STILL_SECONDS, Viewport
from viewer.gpu.renderer import MeshRenderer
from viewer.io.rigs import load_rig

pytestmark = pytest.mark.gl


@pytest.fixture
def state():
    s = ViewerState(load_rig(paths.bundled_rig("arm")), "arm")
    s.wait_idle()
    yield s
    s.close()


def test_draws_follow_changes_and_settle_antialiased(gl, state):
    view = Viewport(gl)
    try:
        size = (640, 480)
        t = 100.0
        first = view.render(state, size, now=t)
        assert first is not None and view.draws == 1 and not view.antialiased
        assert view.fast.size == (round(640 * viewport_module.INTERACTIVE_SCALE),
                                  round(480 * viewport_module.INTERACTIVE_SCALE))  # a large view, while moving
        view.render(state, size, now=t + 0.01)
        assert view.draws == 1, "nothing changed: the picture is shown again, not drawn"
        view.render(state, size, now=t + STILL_SECONDS + 0.01)
        assert view.draws == 2 and view.antialiased and view.fine.size == size and view.fine.samples > 0
        view.render(state, size, now=t + 5.0)
        assert view.draws == 2, "settled: no more drawing"
        state.set_axis("elbow", 60.0)  # a slider moves
        view.render(state, size, now=t + 5.01)
        assert view.draws == 3 and not view.antialiased
        state.orbit(10.0, 0.0)  # the camera moves
        view.render(state, size, now=t + 5.02)
        assert view.draws == 4 and not view.antialiased
        view.render(state, (100, 80), now=t + 5.03)  # a small view is drawn at full resolution
        assert view.fast.size == (100, 80)
        assert view.render(state, size, antialias=True, now=t + 5.04) is view.fine.texture  # scripted runs
    finally:
        view.release()


def test_no_antialiased_redraw_while_a_new_shape_is_on_its_way(gl, state):
    """While the live link re-imports a sculpt (``state.change_pending``) the still picture is not redrawn with MSAA:
    on a large rig that draw holds the main thread for a second and the new shape would wait for it."""
    view = Viewport(gl)
    try:
        size = (640, 480)
        t = 100.0
        view.render(state, size, now=t)
        state.sculpting._busy = True  # a re-import on the worker
        view.render(state, size, now=t + STILL_SECONDS + 0.5)
        assert view.draws == 1 and not view.antialiased
        state.sculpting._busy = False  # landed (or failed): the picture settles as usual
        view.render(state, size, now=t + STILL_SECONDS + 0.6)
        assert view.draws == 2 and view.antialiased
    finally:
        view.release()


def test_stillness_counts_from_when_the_changed_picture_is_finished(gl, state, monkeypatch):
    """A draw longer than STILL_SECONDS (a million-vertex rig on llvmpipe) is not followed at once by its antialiased
    redraw: the picture has only just appeared."""
    view = Viewport(gl)
    try:
        view.render(state, (64, 64))
        slow = MeshRenderer.draw

        def slow_draw(self, *args, **kwargs):
            time.sleep(STILL_SECONDS * 1.5)
            return slow(self, *args, **kwargs)

        monkeypatch.setattr(MeshRenderer, "draw", slow_draw)
        state.set_axis("elbow", 45.0)
        view.render(state, (64, 64))
        drawn = view.draws
        view.render(state, (64, 64))
        assert view.draws == drawn and not view.antialiased  # shown again, not redrawn yet
        time.sleep(STILL_SECONDS)
        view.render(state, (64, 64))
        assert view.draws == drawn + 1 and view.antialiased
    finally:
        view.release()
