"""The 3-D viewport: renders the state's rig views with the GPU renderer into an offscreen texture.

The mesh is drawn by :class:`viewer.gpu.renderer.MeshRenderer` (one per solved view, rebuilt when a solve lands)
into a multisampled framebuffer the size of the viewport window (the same :data:`viewer.gpu.offscreen.MSAA_SAMPLES`
as headless renders), resolved into a texture that ImGui shows as an image. A split view draws the compare mode
into the left half and the main mode into the right half with one camera.
"""

from __future__ import annotations

import logging

import moderngl

from viewer.errors import PsdError
from viewer.gpu.offscreen import Offscreen
from viewer.gpu.renderer import DrawStyle, MeshRenderer

log = logging.getLogger("psd.viewer")


class Viewport:
    """Renderers for the state's views, drawn into an :class:`~viewer.gpu.offscreen.Offscreen` that resolves into a
    texture."""

    def __init__(self, ctx: moderngl.Context):
        self.ctx = ctx
        self.target: Offscreen | None = None
        self.renderers: dict[tuple, MeshRenderer] = {}
        self._frames: dict[tuple, object] = {}  # the FrameInputs each renderer last received
        self.side_viewports: dict[str, tuple[int, int, int, int]] = {}  # GL pixels, origin bottom-left
        self.failed: dict[tuple, str] = {}  # renderer keys that could not be built, with the reason

    def _renderer(self, state, prepared) -> MeshRenderer | None:
        key = prepared.key
        if key in self.failed:
            return None
        r = self.renderers.get(key)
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

    def render(self, state, size: tuple[int, int]) -> moderngl.Texture | None:
        """Draw the state's view(s) at ``size`` pixels; returns the texture to show (None before the first solve)."""
        size = (max(1, int(size[0])), max(1, int(size[1])))
        previous = self.ctx.fbo
        if self.target is None or self.target.size != size:
            if self.target is not None:
                self.target.release(previous)
            self.target = Offscreen(self.ctx, size, texture=True)
        self._prune(state)
        w, h = size
        sides = [("compare", (0, 0, w // 2, h)), ("main", (w // 2, 0, w - w // 2, h))] if state.split \
            else [("main", (0, 0, w, h))]
        self.side_viewports = dict(sides)
        self.target.use()
        r, g, b = state.background
        self.ctx.clear(r, g, b, 1.0, depth=1.0)
        drawn = []
        for side, _vp in sides:
            got = state.frame_inputs(side)
            if got is None:
                continue
            prepared, frame = got
            renderer = self._renderer(state, prepared)
            if renderer is None:
                continue
            if self._frames.get(prepared.key) is not frame:
                renderer.update(frame)
                self._frames[prepared.key] = frame
            drawn.append((side, renderer))
        # One heat-map scale for both halves (the main view's), so colours compare across the split.
        scale = state.heatmap_scale
        if state.heatmap and scale is None and drawn:
            main = dict(drawn).get("main", drawn[-1][1])
            scale = main.auto_heatmap_scale()
        style = self.style(state, scale)
        for side, renderer in drawn:
            renderer.draw(state.camera, self.side_viewports[side], style=style, clear=False)  # cleared above
        self.target.resolve()
        if previous is not None:
            previous.use()
        return self.target.texture

    def release(self) -> None:
        for r in self.renderers.values():
            r.release()
        self.renderers.clear()
        if self.target is not None:
            self.target.release(self.ctx.fbo)
            self.target = None
