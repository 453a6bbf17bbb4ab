"""A headless render session: one context, one :class:`MeshRenderer` per mode uploaded once and then only re-posed.

The picture commands (``psd render``, ``psd check``, the ``psd_snapshot`` fixture, ``psd view``'s fallback) draw
their panels through it; captions, legends, sheets and files are theirs (``viewer.commands``), not the GPU layer's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from viewer.core.camera import Camera
from viewer.gpu.context import create_headless_context
from viewer.gpu.offscreen import render_with
from viewer.gpu.renderer import DrawStyle, MeshRenderer


class RenderSession:
    """Panels of one rig: ``with RenderSession(rig) as session: image = session.panel(request, camera, size)``.

    Parameters
    ----------
    rig : viewer.core.rig.Rig
    style : how panels are drawn (heat map, wireframe); may be replaced between panels
    """

    def __init__(self, rig, style: DrawStyle | None = None, *, vertex_colors: np.ndarray | None = None):
        self.rig = rig
        self.style = style or DrawStyle()
        self.vertex_colors = vertex_colors  # (V, 4) float32 in place of the materials' colours (a custom heat map)
        self.ctx = create_headless_context()
        self.renderers: dict[str, MeshRenderer] = {}

    def renderer(self, mode: str) -> MeshRenderer:
        """The renderer of user-facing ``mode``, uploaded on first use."""
        if mode not in self.renderers:
            static = self.rig.static_inputs(mode)
            if self.vertex_colors is not None:
                static = dataclasses.replace(static, base_color=np.asarray(self.vertex_colors, np.float32),
                                             textures=None, texture_ids=None, uv=None)
            self.renderers[mode] = MeshRenderer(self.ctx, static)
        return self.renderers[mode]

    def panel(self, request: Mapping, camera: Camera, size: tuple[int, int]) -> np.ndarray:
        """One panel: ``request`` (``Rig.frame_inputs`` keywords plus ``mode``) seen by ``camera``,
        ``(height, width, 4) uint8`` RGBA of exactly ``size`` = (width, height)."""
        r = self.renderer(request["mode"])
        r.update(self.rig.frame_inputs(request.get("pose"), mode=request["mode"], weights=request.get("weights"),
                                       animation=request.get("animation"), time=request.get("time", 0.0),
                                       joints=request.get("joints")))
        return render_with(self.ctx, lambda vp: r.draw(camera, vp, style=self.style), size)

    def heatmap_scale(self, mode: str) -> float:
        """The heat map's full-scale displacement in world units: the style's (or the renderer's automatic one,
        rest-space mesh units) times the rig's world scale."""
        return (self.style.heatmap_scale or self.renderer(mode).auto_heatmap_scale()) * self.rig.world_scale()

    def close(self) -> None:
        for r in self.renderers.values():
            r.release()
        self.renderers.clear()
        self.ctx.release()

    def __enter__(self) -> "RenderSession":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
