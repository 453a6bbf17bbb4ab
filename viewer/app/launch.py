"""Opening the viewer's window: whether a window can be made here (:func:`display_problem`), and the window itself on
a loaded rig (:func:`open_window`). ``psd view`` (``viewer.commands.view``) loads the rig, parses its options and
falls back to a picture where there is no display.
"""

from __future__ import annotations

import logging
import os

log = logging.getLogger("psd.viewer")


def display_problem() -> str | None:
    """Why no window can be opened here (None when one can): no DISPLAY, glfw.init fails, or no GL 3.3 window."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display (DISPLAY is not set)"
    import warnings

    import imgui_bundle  # noqa: F401 — first, so pyGLFW binds imgui_bundle's libglfw
    import glfw

    with warnings.catch_warnings(record=True) as caught:  # pyGLFW reports errors as warnings: fold them into the line
        warnings.simplefilter("always")
        ok = glfw.init()
    if not ok:
        reasons = "; ".join(_glfw_reason(w.message) for w in caught)
        return "glfw could not initialise the display" + (f" ({reasons})" if reasons else "")
    try:
        glfw.window_hint(glfw.VISIBLE, glfw.FALSE)
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, glfw.TRUE)
        window = glfw.create_window(64, 64, "psd probe", None, None)
        if not window:
            return "no OpenGL 3.3 core window could be created on this display"
        glfw.destroy_window(window)
        return None
    finally:
        glfw.default_window_hints()
        glfw.terminate()


def _glfw_reason(message) -> str:
    """``GLFWError: (65550) b'X11: Failed to open display :77'`` → ``X11: Failed to open display :77``."""
    text = str(message)
    start, end = text.find("b'"), text.rfind("'")
    return text[start + 2:end] if 0 <= start < end else text


def open_window(state, *, size: tuple[int, int], frames: int | None = None, screenshot: str | None = None,
                sweep: str | None = None, settings=None) -> tuple[int, str | None]:
    """Run the viewer on ``state`` (a :class:`~viewer.app.state.ViewerState`) until it is closed, or for ``frames``
    frames; returns the exit status and, with ``frames``, the frame-time summary."""
    from viewer.app.app import ViewerApp

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    app = ViewerApp(state, size=size, frames=frames, screenshot=screenshot, settings=settings)
    if sweep:
        app.set_sweep(sweep, frames or 120)
    code = app.run()
    return code, (app.frame_time_summary() if frames is not None else None)
