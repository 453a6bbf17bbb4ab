"""Offscreen rendering: a frame to pixels, headless or inside the viewer.

Images are ``(H, W, 4) uint8`` RGBA arrays, **top row first** (GL reads bottom-up; :class:`Offscreen` flips).
Composing them (captions, panels, sheets) is the commands' (``viewer.commands.pictures``); writing them is
``viewer.io.images``.
"""

from __future__ import annotations

from collections.abc import Callable

import moderngl
import numpy as np

from viewer.core.camera import Camera
from viewer.core.frame import FrameInputs, StaticInputs
from viewer.errors import GLBackendError
from viewer.gpu.context import check_errors, clear_errors, release_framebuffer
from viewer.gpu.shader_plan import GLLimits
from viewer.gpu.renderer import DrawStyle, MeshRenderer, PassthroughRenderer

MSAA_SAMPLES = 4  # used when the context supports it (llvmpipe does, deterministically)


class Offscreen:
    """A colour + depth framebuffer of ``size = (width, height)``, multisampled when the context allows.

    ``use()`` binds it (the viewport covers it); ``read()`` resolves and returns the top-down RGBA image.
    With ``texture=True`` the picture ends in :attr:`texture`, a single-sample RGBA8 texture (nearest filtering:
    shown 1:1) that a UI can draw, e.g. the viewer's 3-D viewport: resolved into it when multisampled, drawn
    straight into it otherwise (no copy: on llvmpipe a 1280x800 blit costs as much as the frame).
    """

    def __init__(self, ctx: moderngl.Context, size: tuple[int, int], *, samples: int = MSAA_SAMPLES,
                 texture: bool = False):
        self.ctx = ctx
        self.size = (int(size[0]), int(size[1]))
        self.samples = samples if samples <= GLLimits.of(ctx).max_samples else 0
        self.texture: moderngl.Texture | None = None
        self._color = self._depth = self.fbo = self._resolve_color = self._resolve = None
        clear_errors(ctx)
        try:
            self._depth = ctx.depth_renderbuffer(self.size, samples=self.samples)
            if texture and not self.samples:
                self.texture = ctx.texture(self.size, 4)
                self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
                self.fbo = ctx.framebuffer([self.texture], self._depth)
                check_errors(ctx, f"creating a {self.size[0]}x{self.size[1]} offscreen framebuffer")
                return
            self._color = ctx.renderbuffer(self.size, 4, samples=self.samples)
            self.fbo = ctx.framebuffer([self._color], self._depth)
            if texture:
                self.texture = self._resolve_color = ctx.texture(self.size, 4)
                self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            elif self.samples:
                self._resolve_color = ctx.renderbuffer(self.size, 4)
            if self._resolve_color is not None:
                self._resolve = ctx.framebuffer([self._resolve_color])
            check_errors(ctx, f"creating a {self.size[0]}x{self.size[1]} offscreen framebuffer")
        except moderngl.Error as e:  # the driver refused the allocation (out of memory, or over a limit)
            self.release()
            raise GLBackendError(f"OpenGL could not allocate a {self.size[0]}x{self.size[1]} offscreen framebuffer "
                                 f"({self.samples or 1} sample(s) per pixel): {str(e).strip() or 'no reason given'}; "
                                 "use a smaller --size") from None
        except BaseException:
            self.release()
            raise

    @property
    def viewport(self) -> tuple[int, int, int, int]:
        return (0, 0, *self.size)

    def use(self) -> None:
        self.fbo.use()
        self.ctx.viewport = self.viewport

    def resolve(self) -> moderngl.Framebuffer:
        """Copy the multisampled image into the single-sample target (if any) and return the framebuffer to read."""
        if self._resolve is None:
            return self.fbo
        self.ctx.copy_framebuffer(self._resolve, self.fbo)
        return self._resolve

    def read(self) -> np.ndarray:
        w, h = self.size
        try:
            data = self.resolve().read(components=4, alignment=1)
        except moderngl.Error as e:
            raise GLBackendError(f"OpenGL could not read back the {w}x{h} image: {str(e).strip() or 'no reason'}; "
                                 "use a smaller --size") from None
        pixels = np.frombuffer(data, dtype=np.uint8).reshape(h, w, 4)
        return np.ascontiguousarray(pixels[::-1])

    def release(self, restore: moderngl.Framebuffer | None = None) -> None:
        """Free the target and bind ``restore`` (or the context's parking framebuffer)."""
        for fbo in (self._resolve, self.fbo):
            if fbo is not None:
                release_framebuffer(self.ctx, fbo, restore)
        texture = self.texture if self._resolve_color is None else None  # drawn into directly: ours to release
        for obj in (self._color, self._depth, self._resolve_color, texture):
            if obj is not None:
                obj.release()
        self._color = self._depth = self.fbo = self._resolve_color = self._resolve = self.texture = None


def render_with(ctx: moderngl.Context, draw: Callable[[tuple[int, int, int, int]], None], size: tuple[int, int], *,
                samples: int = MSAA_SAMPLES) -> np.ndarray:
    """Bind an offscreen target of ``size``, call ``draw(viewport)``, return the ``(H, W, 4) uint8`` image."""
    target = Offscreen(ctx, size, samples=samples)
    previous = ctx.fbo
    try:
        target.use()
        draw(target.viewport)
        image = target.read()
        check_errors(ctx, "rendering an offscreen image")
        return image
    finally:
        target.release(previous)


def render_image(ctx: moderngl.Context, static: StaticInputs, frame: FrameInputs, camera: Camera,
                 size: tuple[int, int], *, style: DrawStyle | None = None, samples: int = MSAA_SAMPLES) -> np.ndarray:
    """One frame of GPU-deformed geometry as an image.

    Parameters
    ----------
    size : (width, height) pixels

    Returns
    -------
    (height, width, 4) uint8
    """
    renderer = MeshRenderer(ctx, static)
    try:
        renderer.update(frame)
        return render_with(ctx, lambda vp: renderer.draw(camera, vp, style=style), size, samples=samples)
    finally:
        renderer.release()


def render_positions_image(ctx: moderngl.Context, positions: np.ndarray, normals: np.ndarray, indices: np.ndarray,
                           camera: Camera, size: tuple[int, int], *, displacement: np.ndarray | None = None,
                           base_color: np.ndarray | None = None, style: DrawStyle | None = None,
                           samples: int = MSAA_SAMPLES, uv: np.ndarray | None = None,
                           texture_ids: np.ndarray | None = None, textures=None) -> np.ndarray:
    """Already-deformed geometry (e.g. ``deform_cpu`` output) through ``passthrough.vert`` and the same shading
    (textured when ``uv``, ``texture_ids`` and ``textures`` are given, as ``StaticInputs`` carries them)."""
    renderer = PassthroughRenderer(ctx, indices, base_color=base_color, uv=uv, texture_ids=texture_ids,
                                   textures=textures)
    try:
        renderer.update(positions, normals, displacement)
        return render_with(ctx, lambda vp: renderer.draw(camera, vp, style=style), size, samples=samples)
    finally:
        renderer.release()
