"""The 3-D viewport: renders the state's rig views with the GPU renderer into a texture ImGui shows.

The mesh is drawn by :class:`viewer.gpu.renderer.MeshRenderer` (one per solved view, rebuilt when a solve lands).
A split view draws the compare mode into the left half and the main mode into the right half with one camera.

Rendering follows what changed, the levers docs/performance.md measured on llvmpipe:

- nothing changed since the last picture (pose, camera, style, size, solve): the texture is shown again, nothing is
  drawn;
- something is changing (a slider being dragged, an orbit): one single-sample draw straight into a texture, no
  multisample resolve (on llvmpipe a 4x resolve of a 1280x800 view costs about 40 ms, more than the draw), at
  :data:`INTERACTIVE_SCALE` of the resolution when the view is large (fragment shading is most of a draw), shown
  upscaled;
- the picture has been still for :data:`STILL_SECONDS`: it is drawn once more with the headless renders' 4x MSAA
  (:data:`viewer.gpu.offscreen.MSAA_SAMPLES`) and that texture is kept; not while a new shape is on its way
  (``ViewerState.change_pending``: the live link re-importing a sculpt), which that draw would hold up (on a 1M
  rig it takes over a second, and the new shape could not be installed until it has finished).
"""

from __future__ import annotations

import logging
import time

import moderngl

import numpy as np

from viewer.errors import PsdError
from viewer.gpu.offscreen import MSAA_SAMPLES, Offscreen
from viewer.gpu.renderer import DrawStyle, MeshRenderer
from viewer.gpu.shaders import build_program

log = logging.getLogger("psd.viewer")

#: How long the picture must stay unchanged before it is redrawn antialiased.
STILL_SECONDS = 0.25
#: While the picture changes, a view larger than INTERACTIVE_PIXELS is drawn at this fraction of its resolution.
INTERACTIVE_SCALE = 0.5
INTERACTIVE_PIXELS = 200_000


class Viewport:
    """Renderers for the state's views, drawn into :class:`~viewer.gpu.offscreen.Offscreen` targets whose textures
    the window shows."""

    def __init__(self, ctx: moderngl.Context):
        self.ctx = ctx
        self.fast: Offscreen | None = None  # single-sample, drawn into directly
        self.fine: Offscreen | None = None  # 4x MSAA, resolved into its texture
        self.renderers: dict[tuple, MeshRenderer] = {}
        self._frames: dict[tuple, object] = {}  # the FrameInputs each renderer last received
        self.side_viewports: dict[str, tuple[int, int, int, int]] = {}  # GL pixels, origin bottom-left
        self.failed: dict[tuple, str] = {}  # renderer keys that could not be built, with the reason
        self._shown: tuple | None = None  # (key, "fast" | "fine") of the texture last drawn
        self._changed_at: float | None = 0.0  # None: a changed picture drawn, not yet presented
        self.draws = 0  # pictures drawn (tests and the benchmark read it)
        self._present: tuple | None = None  # (program, buffer, vao) that copies the view onto the window

    def _renderer(self, state, prepared) -> MeshRenderer | None:
        key = prepared.key
        if key in self.failed:
            return None
        r = self.renderers.get(key)
        if r is not None and r.static is not prepared.static:  # the view was refined (its normal deltas landed)
            self.renderers.pop(key).release()
            self._frames.pop(key, None)
            r = None
        if r is None:
            try:
                r = MeshRenderer(self.ctx, prepared.static)
            except PsdError as e:
                self.failed[key] = str(e)
                state.report_error(f"the GPU renderer failed for {prepared.mode.label}: {e}")
                return None
            self.renderers[key] = r
        return r

    def _prune(self, state) -> None:
        live = set(state.prepared)
        for key in [k for k in self.renderers if k not in live]:
            self.renderers.pop(key).release()
            self._frames.pop(key, None)

    def style(self, state, heatmap_scale: float | None = None) -> DrawStyle:
        return DrawStyle(heatmap=state.heatmap, heatmap_scale=heatmap_scale if heatmap_scale is not None
                         else state.heatmap_scale, wireframe=state.wireframe, lighting=state.lighting,
                         background=tuple(state.background))

    def _target(self, size: tuple[int, int], fine: bool) -> Offscreen:
        name = "fine" if fine else "fast"
        current = getattr(self, name)
        if current is None or current.size != size:
            if current is not None:
                current.release(self.ctx.fbo)
            current = Offscreen(self.ctx, size, texture=True, samples=MSAA_SAMPLES if fine else 0)
            if not fine:
                current.texture.filter = (moderngl.LINEAR, moderngl.LINEAR)  # shown upscaled
            setattr(self, name, current)
        return current

    def render(self, state, size: tuple[int, int], *, antialias: bool | None = None,
               now: float | None = None) -> moderngl.Texture | None:
        """The texture showing the state's view(s) at ``size`` pixels (None before the first solve).

        ``antialias``: True draws with MSAA now, False never; None (the window) decides by how long the picture has
        been still.
        """
        size = (max(1, int(size[0])), max(1, int(size[1])))
        clock = now is None  # the real clock (the window); tests give a simulated one
        now = time.perf_counter() if clock else now
        self._prune(state)
        if state.sculpting.links:  # a live link: its first save's upload should not wait for a shader compile
            for r in self.renderers.values():
                r.prepare_rewrites()
        for replaced in state.take_replaced_targets():  # the live link replaced a target in place: upload it
            for r in self.renderers.values():
                r.rewrite_target(replaced)
        w, h = size
        sides = [("compare", (0, 0, w // 2, h)), ("main", (w // 2, 0, w - w // 2, h))] if state.split \
            else [("main", (0, 0, w, h))]
        drawn = []
        for side, _vp in sides:
            got = state.frame_inputs(side)
            if got is None:
                continue
            prepared, frame = got
            renderer = self._renderer(state, prepared)
            if renderer is not None:
                drawn.append((side, prepared, frame, renderer))
        cam = state.camera
        key = (size, state.split, state.content_version,
               (cam.azimuth_deg, cam.elevation_deg, cam.distance, tuple(cam.target), cam.fov_deg),
               (state.heatmap, state.heatmap_scale, state.wireframe, state.lighting, tuple(state.background)),
               tuple((side, prepared.key) for side, prepared, _frame, _ in drawn))
        frames = tuple(frame for _, _, frame, _ in drawn)  # compared by identity: the state caches them per pose
        same = (self._shown is not None and self._shown[0] == key and len(self._shown[2]) == len(frames)
                and all(a is b for a, b in zip(self._shown[2], frames)))
        if not same:
            self._changed_at = now
        elif self._changed_at is None:  # the changed picture has been presented since (which waited for its draw)
            self._changed_at = now
        still = (self._changed_at is not None and now - self._changed_at >= STILL_SECONDS
                 and not state.change_pending)
        fine = still if antialias is None else antialias
        if same and (self._shown[1] == "fine" or not fine):
            return self._texture()  # nothing changed since that picture: show it again
        resolution = 1.0 if fine or w * h <= INTERACTIVE_PIXELS else INTERACTIVE_SCALE
        drawn_size = (max(1, round(w * resolution)), max(1, round(h * resolution)))
        target = self._target(drawn_size, fine)
        previous = self.ctx.fbo
        self.side_viewports = dict(sides)
        sw, sh = drawn_size
        drawn_sides = dict([("compare", (0, 0, sw // 2, sh)), ("main", (sw // 2, 0, sw - sw // 2, sh))] if state.split
                           else [("main", (0, 0, sw, sh))])
        target.use()
        r, g, b = state.background
        self.ctx.clear(r, g, b, 1.0, depth=1.0)
        for _side, prepared, frame, renderer in drawn:
            if self._frames.get(prepared.key) is not frame:  # uploads only when the pose changed
                renderer.update(frame)
                self._frames[prepared.key] = frame
        # One heat-map scale for both halves (the main view's), so colours compare across the split.
        scale = state.heatmap_scale
        if state.heatmap and scale is None and drawn:
            main = next((d[3] for d in drawn if d[0] == "main"), drawn[-1][3])
            scale = main.auto_heatmap_scale()
        style = self.style(state, scale)
        if resolution != 1.0:  # lines keep their width in window pixels
            style = DrawStyle(**{**style.__dict__, "wire_width": style.wire_width * resolution})
        for side, _prepared, _frame, renderer in drawn:
            renderer.draw(state.camera, drawn_sides[side], style=style, clear=False)  # cleared above
        target.resolve()
        if previous is not None:
            previous.use()
        self._shown = (key, "fine" if fine else "fast", frames) if drawn else None
        self.draws += 1
        if not same and clock:  # still from when the changed picture is on the screen, not from when its draw was
            self._changed_at = None  # queued: a large rig's draw takes a second, which is not a second of stillness
        return target.texture

    def _texture(self) -> moderngl.Texture | None:
        target = self.fine if self._shown and self._shown[1] == "fine" else self.fast
        return target.texture if target is not None else None

    @property
    def antialiased(self) -> bool:
        """Whether the picture shown is the MSAA one."""
        return bool(self._shown and self._shown[1] == "fine")

    def present(self, texture: moderngl.Texture, rect: tuple[int, int, int, int], window_height: int) -> None:
        """Copy ``texture`` onto the window's framebuffer at ``rect`` (x, y from the top, w, h in pixels), without
        blending: under the viewport panel, whose background is transparent. Cheaper on llvmpipe than ImGui's
        blended image quad (docs/performance.md)."""
        if self._present is None:
            program = build_program(self.ctx, "present.vert", "present.frag")
            corners = self.ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], np.float32).tobytes())
            self._present = (program, corners, self.ctx.vertex_array(program, [(corners, "2f", "a_corner")]))
        program, _corners, vao = self._present
        x, y, w, h = rect
        self.ctx.screen.use()
        self.ctx.viewport = (x, window_height - y - h, w, h)
        self.ctx.disable(moderngl.BLEND | moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        texture.use(0)
        program["u_image"].value = 0
        vao.render(moderngl.TRIANGLE_STRIP)

    def release(self) -> None:
        if self._present is not None:
            for obj in reversed(self._present):
                obj.release()
            self._present = None
        for r in self.renderers.values():
            r.release()
        self.renderers.clear()
        for name in ("fast", "fine"):
            target = getattr(self, name)
            if target is not None:
                target.release(self.ctx.fbo)
                setattr(self, name, None)
        self._shown = None
