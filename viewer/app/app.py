"""The viewer window: hello_imgui (GLFW + OpenGL 3.3 core) with docked panels and a moderngl 3-D viewport.

Layout: Controls (left), Viewport (centre), Analysis (right), Log (bottom left). The GL context is the window's,
wrapped once through :func:`viewer.gpu.context.wrap_current_context`. Each frame: install finished solves
(:meth:`ViewerState.poll`), run the script step if any, advance the animation clock, handle keys, draw the panels;
the viewport renders the mesh into a texture ImGui shows. Screenshots read the whole window's back buffer just
before the swap, so they hold the mesh *and* the panels.

Scripts (tests, ``--frames``): ``script(app, frame_index)`` runs at the start of every frame and may call state
methods, :meth:`ViewerApp.capture` and :meth:`ViewerApp.exit`. With ``deterministic=True`` each frame first waits
for the worker, so a scripted frame always shows the solve it asked for.
"""

from __future__ import annotations

import copy
import logging
import os
import time
from collections.abc import Callable

import numpy as np
from imgui_bundle import hello_imgui, imgui, immapp

from viewer.app import panels
from viewer.app.settings import Settings, save_settings
from viewer.app.state import LIGHTING_PRESETS, MODES, ViewerState
from viewer.errors import PsdError

log = logging.getLogger("psd.viewer")

ORBIT_DEG_PER_PIXEL = 0.4
PAN_PER_PIXEL = 0.0015  # fraction of the camera distance per pixel
ZOOM_PER_WHEEL = 1.12
FRAME_TIME_SMOOTHING = 0.1  # exponential moving average weight of the newest frame time
SCREENSHOT_DIR = "out"
#: While the window only waits for the worker (a live-linked sculpt being re-imported, a large rig's normal deltas
#: being derived) and nothing plays or is touched, it is redrawn at most this often. Redrawn flat out, its frames
#: (ImGui, the present and the swap; on llvmpipe the rasteriser's threads) took the cores and the GIL from the
#: worker: on the 1M x 128 rig a save reached the screen after 2.1-2.4 s, with the cap after 1.8-1.9 s
#: (docs/performance.md). A solve for a moved slider is not waited for this way: it is drawn at once.
WAITING_FPS = 12.0
#: ... once the work has run this long: hello_imgui sleeps out a capped frame (nothing wakes it), so a job that is
#: over in a blink (a small rig's live-link re-import, 0.2 s) would only wait longer for the frame showing it.
WAITING_AFTER_SECONDS = 0.2


def frame_rate_cap(state: ViewerState, interacting: bool) -> float:
    """hello_imgui's ``fps_max`` for the coming frames: :data:`WAITING_FPS` while the window only waits for the
    worker (a re-import the picture waits for, or refinements in the background alone) and that work has run for
    :data:`WAITING_AFTER_SECONDS`, else 0 (no cap)."""
    if interacting or state.playing or not state.busy:
        return 0.0
    jobs = list(state.jobs)
    waiting = state.change_pending or all(job.background for job in jobs)
    if not waiting or max((job.elapsed for job in jobs), default=0.0) < WAITING_AFTER_SECONDS:
        return 0.0
    return WAITING_FPS


#: Samples per pixel of the window's own framebuffer. hello_imgui asks for 8 (4 on llvmpipe, its most) unless told;
#: nothing drawn there needs them: ImGui antialiases its own shapes and glyphs, and the 3-D view is drawn offscreen
#: with its own 4x MSAA once still (``viewer.app.viewport``). On llvmpipe a 4x window cost every frame 5-6 ms of
#: rasterising the panels and 5 ms of resolving at the swap (docs/performance.md trap 11).
WINDOW_SAMPLES = 0


def window_samples(rp: hello_imgui.RunnerParams) -> None:
    """Ask for a :data:`WINDOW_SAMPLES` window framebuffer (imgui-bundle releases without the option keep theirs)."""
    options = getattr(getattr(rp, "renderer_backend_options", None), "open_gl_options", None)
    if options is not None and hasattr(options, "anti_aliasing_samples"):
        options.anti_aliasing_samples = WINDOW_SAMPLES
    else:
        log.debug("this imgui-bundle cannot set the window's samples; it keeps its default")


def _interacting() -> bool:
    """Whether the user is touching the window this frame (a widget held, a button down, the mouse moving)."""
    io = imgui.get_io()
    return bool(imgui.is_any_item_active() or io.mouse_down.any() or io.mouse_delta.x or io.mouse_delta.y
                or io.mouse_wheel or io.mouse_wheel_h)


def _process_report() -> str:
    """How long this process has run and its peak resident memory (``/proc`` on Linux; elsewhere unknown)."""
    try:
        ticks = int(open("/proc/self/stat").read().rsplit(")", 1)[1].split()[19])  # starttime, field 22
        uptime = float(open("/proc/uptime").read().split()[0])
        peak = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:"))
        return f"{uptime - ticks / os.sysconf('SC_CLK_TCK'):.2f} s after the process started, peak resident " \
               f"{peak / 2**20:.2f} GiB"
    except (OSError, ValueError, IndexError, StopIteration):
        return "process age unknown"


class ViewerApp:
    """One viewer session.

    Parameters
    ----------
    state : ViewerState
    size : (width, height)
        Window size in screen pixels.
    frames : int, optional
        Exit after this many frames (``--frames``).
    screenshot : str, optional
        Save the whole window after the last frame.
    script : callable(app, frame_index), optional
    deterministic : bool
        Wait for the worker at the start of each frame (scripts, ``--frames``).
    settings : Settings, optional
        Remembered on exit (window size, last file, display) when given.
    """

    def __init__(self, state: ViewerState, *, size: tuple[int, int] = (1280, 800), frames: int | None = None,
                 screenshot: str | None = None, script: Callable | None = None, deterministic: bool = False,
                 settings: Settings | None = None):
        self.state = state
        self.size = (int(size[0]), int(size[1]))
        self.frames = frames
        self.screenshot = screenshot
        self.script = script
        self.deterministic = deterministic or frames is not None or script is not None
        self.settings = settings
        if settings is not None:  # the display choices remembered last time (a stale lighting name is skipped)
            state.set_display(lighting=settings.lighting if settings.lighting in LIGHTING_PRESETS else None,
                              background=settings.background)
        self.frame_index = 0
        self.ctx = None
        self.viewport = None
        self.viewport_rect: tuple[int, int, int, int] | None = None  # x, y, w, h in window pixels, top-left origin
        self.captures: dict[str, dict] = {}
        self._capture_tags: list[str] = []
        self.frame_ms = 0.0
        self._last_frame = None
        self._open_path = ""
        self._show_open = False
        self._dialog = None
        self._exit = False
        self._framed: tuple | None = None  # (generation, split) the camera was last framed for
        self._titled = None  # the generation the window title names
        self.exit_code = 0
        self.gl_error: str | None = None
        self._drop_callback = None  # kept alive: glfw holds only a C pointer to it
        self.sweep = None  # (axis name, frames): --sweep moves the axis across its range, as a user dragging it
        self.frame_times: list[float] = []  # seconds between consecutive frames (--frames reports them)
        self._to_present = None  # (texture, rect) of the 3-D view to copy onto the window this frame
        self._started = time.perf_counter()
        self._first_picture: float | None = None  # seconds from _started to the first picture of the mesh

    # ============================================================== --sweep and frame times
    def set_sweep(self, axis: str, frames: int) -> None:
        """Move ``axis`` across its range over ``frames`` frames, as a user dragging its slider (``--sweep``)."""
        self.state.base_rig.pose_space.axis(axis)  # a PsdError naming the axes when unknown
        self.sweep = (axis, max(2, int(frames)))

    def _sweep_step(self) -> None:
        axis, frames = self.sweep
        a = self.state.base_rig.pose_space.axis(axis)
        t = (self.frame_index % frames) / (frames - 1)
        self.state.set_axis(axis, a.min + (a.max - a.min) * t)

    def frame_time_summary(self, warm_up: int = 5) -> str | None:
        """``median X ms, 95th percentile Y ms over N frames`` of the frames after the first ``warm_up``."""
        times = sorted(self.frame_times[warm_up:])
        if not times:
            return None
        median = 1000 * times[len(times) // 2]
        p95 = 1000 * times[min(len(times) - 1, int(0.95 * (len(times) - 1) + 0.5))]
        return f"frame time: median {median:.1f} ms, 95th percentile {p95:.1f} ms over {len(times)} frames"

    # ============================================================== public helpers for scripts
    def capture(self, tag: str) -> None:
        """Read the whole window at the end of this frame into ``captures[tag]``: ``{"image": (H, W, 3) uint8 top
        row first, "viewport": (x, y, w, h) of the 3-D image in that picture, "sides": the split halves (GL viewports inside it),
        "camera": a copy of the camera drawn}``."""
        self._capture_tags.append(tag)

    def exit(self) -> None:
        self._exit = True

    # ============================================================== hello_imgui wiring
    def _runner_params(self) -> hello_imgui.RunnerParams:
        rp = hello_imgui.RunnerParams()
        rp.app_window_params.window_title = f"PSD viewer - {self.state.rig_name}"
        rp.app_window_params.window_geometry.size = self.size
        rp.app_window_params.restore_previous_geometry = False
        rp.ini_disable = True  # layout is fixed; what is remembered lives in settings.json
        window_samples(rp)
        # Idle when nothing moves (no input, no animation, no job): the window then waits for events instead of
        # redrawing (about 0 % CPU); scripted runs never idle.
        rp.fps_idling.enable_idling = not self.deterministic
        rp.imgui_window_params.default_imgui_window_type = \
            hello_imgui.DefaultImGuiWindowType.provide_full_screen_dock_space
        rp.imgui_window_params.show_menu_bar = True
        rp.imgui_window_params.show_menu_app = False
        rp.imgui_window_params.show_menu_view = False
        rp.imgui_window_params.show_status_bar = True
        rp.imgui_window_params.show_status_fps = False
        rp.imgui_window_params.remember_status_bar_settings = False
        rp.imgui_window_params.tweaked_theme.theme = hello_imgui.ImGuiTheme_.imgui_colors_dark
        rp.callbacks.post_init = self._post_init
        rp.callbacks.show_gui = self._show_gui
        rp.callbacks.show_menus = self._show_menus
        rp.callbacks.show_status = self._show_status
        rp.callbacks.before_swap = self._before_swap
        rp.callbacks.before_imgui_render = self._present_view
        rp.callbacks.before_exit = self._before_exit
        rp.callbacks.setup_imgui_config = self._setup_imgui_config if not self.deterministic \
            else self._setup_imgui_config_scripted
        rp.callbacks.setup_imgui_style = self._setup_style
        rp.docking_params = self._docking()
        return rp

    @staticmethod
    def _setup_style() -> None:
        """The dark theme, with the docked windows' backgrounds drawn by the window's clear colour instead of by
        blended full-size rectangles: on llvmpipe each window background layer cost about 7 ms of a 1280x800 frame
        (docs/performance.md). Popups, menus and tooltips keep their backgrounds; a window undocked to float draws
        its own (``panels.floating_background``)."""
        hello_imgui.imgui_default_settings.setup_default_imgui_style()
        style = imgui.get_style()
        bg = style.color_(imgui.Col_.window_bg)
        hello_imgui.get_runner_params().imgui_window_params.background_color = imgui.ImVec4(bg.x, bg.y, bg.z, 1.0)
        panels.WINDOW_BACKGROUND = (bg.x, bg.y, bg.z, 1.0)
        for col in (imgui.Col_.window_bg, imgui.Col_.child_bg, imgui.Col_.docking_empty_bg):
            style.set_color_(col, imgui.ImVec4(0.0, 0.0, 0.0, 0.0))

    @staticmethod
    def _setup_imgui_config() -> None:
        hello_imgui.imgui_default_settings.setup_default_imgui_config()
        io = imgui.get_io()
        io.config_flags &= ~imgui.ConfigFlags_.nav_enable_keyboard  # the arrow keys pose the rig

    @classmethod
    def _setup_imgui_config_scripted(cls) -> None:
        """Scripted runs ignore the mouse: wherever the pointer rests must not change the picture."""
        cls._setup_imgui_config()
        imgui.get_io().config_flags |= imgui.ConfigFlags_.no_mouse

    def _docking(self) -> hello_imgui.DockingParams:
        d = hello_imgui.DockingParams()
        split_left = hello_imgui.DockingSplit("MainDockSpace", "LeftSpace", imgui.Dir.left, 0.25)
        split_right = hello_imgui.DockingSplit("MainDockSpace", "RightSpace", imgui.Dir.right, 0.36)
        split_log = hello_imgui.DockingSplit("LeftSpace", "LogSpace", imgui.Dir.down, 0.2)
        d.docking_splits = [split_left, split_right, split_log]

        def window(label, space, gui, flags=0):
            w = hello_imgui.DockableWindow(label, space, gui)
            w.can_be_closed = False
            w.imgui_window_flags = flags
            return w

        no_scroll = imgui.WindowFlags_.no_scrollbar | imgui.WindowFlags_.no_scroll_with_mouse
        d.dockable_windows = [
            window("Controls", "LeftSpace", lambda: panels.controls_panel(self.state)),
            window("Log", "LogSpace", lambda: panels.log_panel(self.state)),
            window("Viewport", "MainDockSpace", self._viewport_window, no_scroll),
            window("Analysis", "RightSpace", lambda: panels.analysis_panel(self.state)),
        ]
        d.layout_condition = hello_imgui.DockingLayoutCondition.application_start
        return d

    def run(self) -> int:
        """Open the window and run until closed (or the frame budget / script ends). Returns an exit status."""
        addons = immapp.AddOnsParams()
        addons.with_implot = True
        immapp.run(self._runner_params(), addons)
        self.state.close()
        if self.gl_error:
            return 1
        return self.exit_code

    # ============================================================== callbacks
    def _post_init(self) -> None:
        from viewer.app.viewport import Viewport
        from viewer.gpu.context import wrap_current_context

        try:
            self.ctx = wrap_current_context()
            self.viewport = Viewport(self.ctx)
        except PsdError as e:
            self.gl_error = str(e)
            self.state.report_error(f"OpenGL: {e}")
        self.state.info(f"OpenGL {self.ctx.info.get('GL_VERSION', '?')} on {self.ctx.info.get('GL_RENDERER', '?')}"
                        if self.ctx is not None else "no OpenGL context: the 3-D view is off")
        self._install_drop_callback()

    def _install_drop_callback(self) -> None:
        try:
            import glfw  # after imgui_bundle: pyGLFW then uses imgui_bundle's own libglfw (one GLFW state)
            from imgui_bundle import glfw_utils

            window = glfw_utils.glfw_window_hello_imgui()

            def on_drop(_window, paths):
                if not paths:
                    return
                if os.path.splitext(paths[0])[1].lower() in (".obj", ".npy") and self.state.base_rig.pose_space:
                    self.state.sculpting.sculpt_path = paths[0]  # a sculpt: the Sculpt section's file
                    self.state.open_sections.add("Sculpt")
                    self.state.info(f"sculpt file {paths[0]}: add it as an example in the Sculpt section")
                else:
                    self.state.open_file(paths[0])

            self._drop_callback = on_drop
            glfw.set_drop_callback(window, on_drop)
        except Exception as e:  # noqa: BLE001 — drag and drop is a convenience; the Open box still works
            self.state.warn(f"drag and drop is unavailable: {e}")

    def _set_title(self) -> None:
        """Name the open file in the title bar (after File > Open or a drop, too)."""
        try:
            import glfw
            from imgui_bundle import glfw_utils

            glfw.set_window_title(glfw_utils.glfw_window_hello_imgui(), f"PSD viewer - {self.state.rig_name}")
        except Exception as e:  # noqa: BLE001 — a title is cosmetic
            log.debug("could not set the window title: %s", e)

    def _show_gui(self) -> None:
        now = time.perf_counter()
        if self._last_frame is not None:
            dt = now - self._last_frame
            self.frame_times.append(dt)
            self.frame_ms += FRAME_TIME_SMOOTHING * (1000.0 * dt - self.frame_ms) if self.frame_ms else 1000.0 * dt
        else:
            dt = 0.0
        self._last_frame = now
        # A scripted run waits for the worker each frame (reproducible pictures); a sweep is a user dragging a
        # slider, who does not wait: its frame times are the ones a user sees.
        wait = self.deterministic and self.sweep is None
        if wait:  # (a refinement in the background, a large rig's normal deltas, is not waited for frame by frame)
            self.state.wait_idle(background=False)
        self.state.poll()
        if self.script is not None:
            try:
                self.script(self, self.frame_index)
            except Exception as e:  # noqa: BLE001 — a failing script ends the run with status 1, traced
                log.exception("viewer script failed at frame %d", self.frame_index)
                self.state.report_error(f"script failed at frame {self.frame_index}: {e}")
                self.exit_code = 1
                self._exit = True
            if wait:
                self.state.wait_idle(background=False)
        if self.sweep is not None:
            self._sweep_step()
        runner = hello_imgui.get_runner_params()
        if not self.deterministic:  # redraw continuously while anything moves; idle once the picture has settled
            settled = self.viewport is None or self.viewport.antialiased
            runner.fps_idling.enable_idling = settled and not (self.state.playing or self.state.busy)
            runner.fps_idling.fps_max = frame_rate_cap(self.state, _interacting())
        if self._titled != self.state.generation:
            self._titled = self.state.generation
            self._set_title()
        self.state.advance(imgui.get_io().delta_time if not self.deterministic else 1.0 / 60.0)
        self._keyboard()
        self._open_dialog()
        self.state.frame_count += 1
        self.frame_index += 1
        last = self.frames is not None and self.frame_index >= self.frames
        if last and self.screenshot:
            # the picture of the last pose, refinements included, not of whatever the worker had finished
            self.state.wait_idle()
            self.state.request_screenshot(self.screenshot)
        if last or self._exit:
            hello_imgui.get_runner_params().app_shall_exit = True

    def _viewport_window(self) -> None:
        state = self.state
        avail = imgui.get_content_region_avail()
        w, h = int(avail.x), int(avail.y)
        origin = imgui.get_cursor_screen_pos()
        if w < 8 or h < 8:
            return
        if self.viewport is None:
            imgui.text_colored(panels.ERROR_COLOR, f"3-D view unavailable: {self.gl_error or 'no OpenGL context'}")
            return
        scale = imgui.get_io().display_framebuffer_scale
        fw, fh = max(1, int(w * scale.x)), max(1, int(h * scale.y))
        state.viewport_aspect = (fw // 2 if state.split else fw) / fh
        framing = (state.generation, state.split)
        if self._framed != framing:  # a new file or a split toggle: fit the mesh to the (half) viewport
            self._framed = framing
            state.frame_mesh()
        texture = None
        try:
            # Scripted runs (tests, screenshots) always draw antialiased; a session, or a --sweep, as a user sees it.
            antialias = True if self.deterministic and self.sweep is None else None
            texture = self.viewport.render(state, (fw, fh), antialias=antialias)
        except PsdError as e:
            state.report_error(f"rendering failed: {e}")
        if texture is not None:
            state.picture_drawn()
        if texture is not None and self._first_picture is None:  # (what psd view's opening time is measured by)
            self._first_picture = time.perf_counter() - self._started
            state.info(f"first picture of {state.rig_name}: {_process_report()}, {self._first_picture:.2f} s after "
                       "the window was made")
        self.viewport_rect = (int(origin.x * scale.x), int(origin.y * scale.y), fw, fh)
        # Copied onto the window under this (transparent) panel just before ImGui draws (_present_view).
        self._to_present = (texture, self.viewport_rect) if texture is not None else None
        imgui.set_cursor_screen_pos(origin)
        buttons = (imgui.ButtonFlags_.mouse_button_left | imgui.ButtonFlags_.mouse_button_right
                   | imgui.ButtonFlags_.mouse_button_middle)
        imgui.invisible_button("##viewport-input", imgui.ImVec2(w, h), buttons)
        io = imgui.get_io()
        if imgui.is_item_active():
            dx, dy = io.mouse_delta.x, io.mouse_delta.y
            if imgui.is_mouse_down(imgui.MouseButton_.left) and not io.key_shift:
                state.orbit(-dx * ORBIT_DEG_PER_PIXEL, dy * ORBIT_DEG_PER_PIXEL)
            elif imgui.is_mouse_down(imgui.MouseButton_.right) or imgui.is_mouse_down(imgui.MouseButton_.middle) \
                    or io.key_shift:
                state.pan(-dx * PAN_PER_PIXEL, dy * PAN_PER_PIXEL)
        if imgui.is_item_hovered() and io.mouse_wheel:
            state.zoom(ZOOM_PER_WHEEL ** io.mouse_wheel)
        if state.overlay:
            self._overlay(origin, w, h)

    def _overlay(self, origin, w: int, h: int) -> None:
        state = self.state
        draw = imgui.get_window_draw_list()
        white = imgui.get_color_u32(imgui.ImVec4(0.92, 0.93, 0.95, 1.0))
        dim = imgui.get_color_u32(imgui.ImVec4(0.0, 0.0, 0.0, 0.45))
        pad = 8

        def label(x, y, text, color=white):
            size = imgui.calc_text_size(text)
            draw.add_rect_filled(imgui.ImVec2(x - 4, y - 2), imgui.ImVec2(x + size.x + 4, y + size.y + 2), dim, 4.0)
            draw.add_text(imgui.ImVec2(x, y), color, text)

        def describe(side):
            p = state.view(side)
            mode = state.mode if side == "main" else state.compare_mode
            text = MODES[mode].label
            if p is not None and not state.is_current(side):
                text += "  (previous solve)"
            return text

        if state.split:
            half = w // 2
            label(origin.x + pad, origin.y + pad, describe("compare"))
            label(origin.x + half + pad, origin.y + pad, describe("main"))
            draw.add_line(imgui.ImVec2(origin.x + half, origin.y), imgui.ImVec2(origin.x + half, origin.y + h),
                          imgui.get_color_u32(imgui.ImVec4(0.0, 0.0, 0.0, 0.8)), 2.0)
        else:
            label(origin.x + pad, origin.y + pad, describe("main"))
        busy = panels.spinner_text(state)
        if busy:
            label(origin.x + pad, origin.y + h - 26, busy, imgui.get_color_u32(panels.WARN_COLOR))
        if state.heatmap:
            label(origin.x + w - 118, origin.y + pad, "heat map |d|")

    def _show_menus(self) -> None:
        state = self.state
        if imgui.begin_menu("File"):
            if imgui.menu_item("Open...", "Ctrl+O", False)[0]:
                self._show_open = True
            if self.settings is not None and self.settings.recent_files and imgui.begin_menu("Recent"):
                for p in self.settings.recent_files:
                    if imgui.menu_item(p, "", False)[0]:
                        state.open_file(p)
                imgui.end_menu()
            if imgui.menu_item("Screenshot", "P", False)[0]:
                state.request_screenshot(self._screenshot_name())
            imgui.separator()
            if imgui.menu_item("Quit", "", False)[0]:
                self._exit = True
                hello_imgui.get_runner_params().app_shall_exit = True
            imgui.end_menu()
        if imgui.begin_menu("View"):
            for text, key, value, apply in (
                    ("Split view", "S", state.split, lambda v: state.set_split(v)),
                    ("Heat map", "H", state.heatmap, lambda v: state.set_display(heatmap=v)),
                    ("Wireframe", "W", state.wireframe, lambda v: state.set_display(wireframe=v)),
                    ("Labels", "O", state.overlay, lambda v: state.set_display(overlay=v))):
                if imgui.menu_item(text, key, value)[0]:
                    apply(not value)
            if imgui.menu_item("Frame mesh", "F", False)[0]:
                state.frame_mesh()
            imgui.end_menu()

    def _show_status(self) -> None:
        fps = imgui.get_io().framerate
        imgui.text(f"{fps:5.1f} fps  {self.frame_ms:5.1f} ms/frame")
        imgui.same_line()
        imgui.text_colored(panels.DIM_COLOR, f"  {self.state.rig_name}: {self.state.base_rig.vertex_count} vertices")
        busy = panels.spinner_text(self.state)
        if busy:
            imgui.same_line()
            imgui.text_colored(panels.WARN_COLOR, "  " + busy)
        if self.state.error:
            imgui.same_line()
            imgui.text_colored(panels.ERROR_COLOR, "  " + self.state.error.splitlines()[0][:120])

    def _present_view(self) -> None:
        if self._to_present is None or self.viewport is None:
            return
        texture, rect = self._to_present
        self._to_present = None
        io = imgui.get_io()
        try:
            self.viewport.present(texture, rect, int(io.display_size.y * io.display_framebuffer_scale.y))
        except Exception as e:  # noqa: BLE001 — a failed copy must not take the window down
            self.state.report_error(f"showing the 3-D view failed: {e}")

    def _before_swap(self) -> None:
        if not (self._capture_tags or self.state.screenshot_requests) or self.ctx is None:
            return
        io = imgui.get_io()
        w = int(io.display_size.x * io.display_framebuffer_scale.x)
        h = int(io.display_size.y * io.display_framebuffer_scale.y)
        screen = self.ctx.detect_framebuffer(0)
        data = screen.read(viewport=(0, 0, w, h), components=3, alignment=1)
        image = np.ascontiguousarray(np.frombuffer(data, np.uint8).reshape(h, w, 3)[::-1])
        sides = dict(self.viewport.side_viewports) if self.viewport is not None else {}
        for tag in self._capture_tags:
            self.captures[tag] = {"image": image, "viewport": self.viewport_rect, "sides": sides,
                                  "camera": copy.deepcopy(self.state.camera)}
        self._capture_tags.clear()
        for path in self.state.screenshot_requests:
            try:
                from viewer.io.images import save_image

                save_image(path, image)
                self.state.info(f"saved the window to {path} ({w}x{h})")
            except OSError as e:
                self.state.report_error(f"could not save the screenshot {path}: {e}")
        self.state.screenshot_requests.clear()

    def _before_exit(self) -> None:
        if self.viewport is not None:
            self.viewport.release()
        if self.settings is not None:
            io = imgui.get_io()
            self.settings.window_size = (int(io.display_size.x), int(io.display_size.y))
            self.settings.remember_file(self.state.path)
            self.settings.lighting = self.state.lighting
            self.settings.background = tuple(self.state.background)
            save_settings(self.settings)

    # ============================================================== input helpers
    def _screenshot_name(self) -> str:
        return os.path.join(SCREENSHOT_DIR, f"{self.state.rig_name}_{time.strftime('%Y%m%d_%H%M%S')}.png")

    def _keyboard(self) -> None:
        io = imgui.get_io()
        if io.want_text_input:
            return
        state = self.state
        key = imgui.Key
        pressed = lambda k: imgui.is_key_pressed(k, True)  # noqa: E731
        step = 10.0 if io.key_shift else 1.0
        axes = list(state.pad_axes() or [a.name for a in state.axes][:2])
        if axes:
            if pressed(key.right_arrow):
                state.nudge_axis(axes[0], step)
            if pressed(key.left_arrow):
                state.nudge_axis(axes[0], -step)
            if len(axes) > 1 and pressed(key.up_arrow):
                state.nudge_axis(axes[1], step)
            if len(axes) > 1 and pressed(key.down_arrow):
                state.nudge_axis(axes[1], -step)
        if io.key_ctrl:
            if imgui.is_key_pressed(key.o, False):
                self._show_open = True
            return
        once = lambda k: imgui.is_key_pressed(k, False)  # noqa: E731
        names = state.base_rig.example_names
        for i in range(min(9, len(names))):
            if once(getattr(key, f"_{i + 1}")):
                state.go_to_example(names[i])
        if once(key.r):
            state.reset_pose()
        if once(key.f):
            state.frame_mesh()
        if once(key.w):
            state.set_display(wireframe=not state.wireframe)
        if once(key.h):
            state.set_display(heatmap=not state.heatmap)
        if once(key.s):
            state.set_split(not state.split)
        if once(key.o):
            state.set_display(overlay=not state.overlay)
        if once(key.l):
            i = LIGHTING_PRESETS.index(state.lighting)
            state.set_display(lighting=LIGHTING_PRESETS[(i + 1) % len(LIGHTING_PRESETS)])
        if once(key.m):
            modes = state.available_modes()
            state.set_mode(modes[(modes.index(state.mode) + 1) % len(modes)])
        if once(key.space):
            state.play(not state.playing)
        if once(key.p) or once(key.f12):
            state.request_screenshot(self._screenshot_name())
        if once(key.escape):
            state.error = None

    def _open_dialog(self) -> None:
        """File > Open: a path box, a Browse button (native dialog when one is installed), recent files."""
        state = self.state
        if self._show_open:
            imgui.open_popup("Open a glTF / GLB file")
            self._open_path = self._open_path or os.path.dirname(state.path)
            self._show_open = False
        if self._dialog is not None and self._dialog.ready(0):
            result = self._dialog.result()
            self._dialog = None
            if result:
                self._open_path = result[0]
        if imgui.begin_popup_modal("Open a glTF / GLB file", None, imgui.WindowFlags_.always_auto_resize)[0]:
            imgui.set_next_item_width(520)
            entered, self._open_path = imgui.input_text("##path", self._open_path,
                                                        imgui.InputTextFlags_.enter_returns_true)
            imgui.same_line()
            if imgui.button("Browse..."):
                self._browse()
            if imgui.button("Open") or entered:
                path = os.path.expanduser(self._open_path.strip())
                if os.path.isfile(path):
                    state.open_file(path)
                    imgui.close_current_popup()
                else:
                    state.report_error(f"no such file: {path}")
            imgui.same_line()
            if imgui.button("Cancel"):
                imgui.close_current_popup()
            imgui.text_colored(panels.DIM_COLOR, "or drop a file on the window")
            imgui.end_popup()

    def _browse(self) -> None:
        try:
            from imgui_bundle import portable_file_dialogs as pfd

            if not pfd.settings.available():
                self.state.warn("no native file dialog here (zenity / kdialog); type the path instead")
                return
            self._dialog = pfd.open_file("Open a glTF / GLB file", os.path.dirname(self._open_path or "."),
                                         ["glTF files", "*.glb *.gltf", "All files", "*"])
        except Exception as e:  # noqa: BLE001 — native dialogs are optional
            self.state.warn(f"native file dialog failed: {e}; type the path instead")

