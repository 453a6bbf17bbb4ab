"""``psd view``: open the viewer, or render a contact sheet where there is no display.

:func:`run_view` is what ``viewer.cli`` calls. It loads the rig first (a bad file is one line and status 2, as for
every command), checks that a window can be made, and otherwise falls back to
``viewer.gpu.jobs.render_sheet_file`` so a headless machine still gets a picture.
"""

from __future__ import annotations

import logging
import os
import sys

from viewer import options
from viewer.errors import PsdError
from viewer.paths import rig_display_name

EXIT_OK = 0
EXIT_BAD_INPUT = 2
DEFAULT_SIZE = "1280x800"  # the window's size the first time; later the remembered one, unless --size is given

log = logging.getLogger("psd.viewer")


def parse_size(text: str) -> tuple[int, int]:
    """The window size: ``"1280x800"`` → ``(1280, 800)`` within the window limits (``viewer.options.parse_size``)."""
    from viewer.app.settings import MAX_WINDOW, MIN_WINDOW

    return options.parse_size(text, minimum=MIN_WINDOW, maximum=MAX_WINDOW, example=DEFAULT_SIZE)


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


def _fallback(rig, args) -> int:
    from viewer.gpu import jobs

    # A requested screenshot gets the fallback picture at its own path: the caller asked for a file there.
    out = args.fallback or args.screenshot or os.path.join("out", f"{rig_display_name(rig.source)}_sheet.png")
    jobs.render_sheet_file(rig, out)
    print(f"psd view: rendered a contact sheet to {out} instead of the window", flush=True)
    return EXIT_OK


def run_view(args, rig_path: str) -> int:
    """Open the interactive viewer on ``rig_path`` (``psd view``); returns the exit status.

    ``args`` carries ``rig`` (None: reopen the last file, else the bundled arm), ``frames``, ``screenshot``, ``size``
    and ``fallback`` as ``viewer.cli`` parses them.
    """
    from viewer.app.settings import load_settings
    from viewer.io.images import image_format
    from viewer.io.rigs import load_rig

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        settings = load_settings()
        if getattr(args, "rig", None) is None and settings.last_file and os.path.isfile(settings.last_file):
            rig_path = settings.last_file
            print(f"psd view: reopening {rig_path}", flush=True)
        size = parse_size(args.size) if args.size is not None else settings.window_size
        if args.frames is not None and args.frames < 1:
            raise PsdError(f"--frames {args.frames}: expected a positive number of frames")
        for path in (args.screenshot, args.fallback):
            if path:
                image_format(path)  # a name Pillow cannot write is refused before the window opens
        rig = load_rig(rig_path, whole_scene=True)
        if getattr(args, "storage", None) is not None or getattr(args, "threshold", None) is not None:
            rig = rig.with_storage(precision=args.storage, threshold=args.threshold)
        problem = display_problem()
        if problem is not None:
            print(f"psd view: {problem}; cannot open a window", flush=True)
            return _fallback(rig, args)
        from viewer.app.app import ViewerApp
        from viewer.app.state import ViewerState

        state = ViewerState(rig, rig_path)
        if getattr(args, "split", False):
            state.set_split(True)
        app = ViewerApp(state, size=size, frames=args.frames, screenshot=args.screenshot,
                        settings=settings if args.frames is None else None)
        if getattr(args, "sweep", None):
            app.set_sweep(args.sweep, args.frames or 120)
        code = app.run()
        summary = app.frame_time_summary() if args.frames is not None else None
        if summary:
            print(f"psd view: {summary}", flush=True)
        return code
    except PsdError as e:
        print(f"psd: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
