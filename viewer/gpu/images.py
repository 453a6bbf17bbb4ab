"""Offscreen images: render a frame to pixels, compose labelled panels and contact sheets, save PNGs atomically.

Images are ``(H, W, 4) uint8`` RGBA arrays, **top row first** (GL reads bottom-up; :class:`Offscreen` flips).
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable, Sequence

import moderngl
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from viewer.core.camera import Camera
from viewer.core.shading import heat_ramp
from viewer.core.frame import FrameInputs, StaticInputs
from viewer.gpu.context import check_errors, clear_errors, release_framebuffer
from viewer.gpu.shader_plan import GLLimits
from viewer.gpu.renderer import DrawStyle, MeshRenderer, PassthroughRenderer
from viewer.io.atomic import write_bytes_atomic

MSAA_SAMPLES = 4  # used when the context supports it (llvmpipe does, deterministically)
LABEL_HEIGHT = 22  # pixels of the caption strip above each panel
PANEL_GAP = 4  # pixels between panels


# ---- offscreen rendering --------------------------------------------------------------------------------------
class Offscreen:
    """A colour + depth framebuffer of ``size = (width, height)``, multisampled when the context allows.

    ``use()`` binds it (the viewport covers it); ``read()`` resolves and returns the top-down RGBA image.
    With ``texture=True`` it always resolves into :attr:`texture`, a single-sample RGBA8 texture (nearest
    filtering: shown 1:1) that a UI can draw, e.g. the viewer's 3-D viewport.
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
            self._color = ctx.renderbuffer(self.size, 4, samples=self.samples)
            self._depth = ctx.depth_renderbuffer(self.size, samples=self.samples)
            self.fbo = ctx.framebuffer([self._color], self._depth)
            if texture:
                self.texture = self._resolve_color = ctx.texture(self.size, 4)
                self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            elif self.samples:
                self._resolve_color = ctx.renderbuffer(self.size, 4)
            if self._resolve_color is not None:
                self._resolve = ctx.framebuffer([self._resolve_color])
            check_errors(ctx, f"creating a {self.size[0]}x{self.size[1]} offscreen framebuffer")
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
        pixels = np.frombuffer(self.resolve().read(components=4, alignment=1), dtype=np.uint8).reshape(h, w, 4)
        return np.ascontiguousarray(pixels[::-1])

    def release(self, restore: moderngl.Framebuffer | None = None) -> None:
        """Free the target and bind ``restore`` (or the context's parking framebuffer)."""
        for fbo in (self._resolve, self.fbo):
            if fbo is not None:
                release_framebuffer(self.ctx, fbo, restore)
        for obj in (self._color, self._depth, self._resolve_color):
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
                           samples: int = MSAA_SAMPLES) -> np.ndarray:
    """Already-deformed geometry (e.g. ``deform_cpu`` output) through ``passthrough.vert`` and the same shading."""
    renderer = PassthroughRenderer(ctx, indices, base_color=base_color)
    try:
        renderer.update(positions, normals, displacement)
        return render_with(ctx, lambda vp: renderer.draw(camera, vp, style=style), size, samples=samples)
    finally:
        renderer.release()


# ---- composition ----------------------------------------------------------------------------------------------
def _font(size: int = 14):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: bitmap font, no size
        return ImageFont.load_default()


def label_image(image: np.ndarray, text: str, *, height: int = LABEL_HEIGHT,
                background=(24, 25, 28, 255), color=(230, 230, 230, 255)) -> np.ndarray:
    """Put a caption strip of ``height`` pixels above ``image``."""
    h, w = image.shape[:2]
    canvas = Image.new("RGBA", (w, h + height), tuple(background))
    canvas.paste(Image.fromarray(np.ascontiguousarray(image), "RGBA"), (0, height))
    ImageDraw.Draw(canvas).text((6, height // 2), text, fill=tuple(color), font=_font(), anchor="lm")
    return np.asarray(canvas)


def contact_sheet(images: Sequence[np.ndarray], labels: Sequence[str] | None = None, *, columns: int | None = None,
                  gap: int = PANEL_GAP, background=(24, 25, 28, 255)) -> np.ndarray:
    """Arrange images (each optionally captioned) in a grid of ``columns`` (default: all in one row).

    Cells are as large as the largest image; smaller ones sit at the cell's top left.
    """
    if not images:
        raise ValueError("contact_sheet needs at least one image")
    if labels is not None:
        if len(labels) != len(images):
            raise ValueError(f"{len(labels)} labels for {len(images)} images")
        images = [label_image(im, text) for im, text in zip(images, labels)]
    columns = len(images) if columns is None else max(1, int(columns))
    rows = -(-len(images) // columns)
    cell_h = max(im.shape[0] for im in images)
    cell_w = max(im.shape[1] for im in images)
    sheet = np.empty((rows * cell_h + (rows + 1) * gap, columns * cell_w + (columns + 1) * gap, 4), dtype=np.uint8)
    sheet[:] = background
    for i, im in enumerate(images):
        r, c = divmod(i, columns)
        y, x = gap + r * (cell_h + gap), gap + c * (cell_w + gap)
        sheet[y:y + im.shape[0], x:x + im.shape[1]] = im
    return sheet


def side_by_side(images: Sequence[np.ndarray], labels: Sequence[str] | None = None, **kwargs) -> np.ndarray:
    """Panels in one row (a :func:`contact_sheet` with one row)."""
    return contact_sheet(images, labels, columns=len(images), **kwargs)


def heat_legend(width: int, height: int, scale: float, *, unit: str = "") -> np.ndarray:
    """A horizontal colour bar of the heat ramp from 0 to ``scale``, with end labels."""
    bar_h = max(4, height - 18)
    ramp = (heat_ramp(np.linspace(0.0, 1.0, width)) * 255 + 0.5).astype(np.uint8)
    canvas = Image.new("RGBA", (width, height), (24, 25, 28, 255))
    canvas.paste(Image.fromarray(np.repeat(ramp[None], bar_h, axis=0), "RGB"), (0, 0))
    draw = ImageDraw.Draw(canvas)
    font = _font(12)
    draw.text((2, bar_h + 2), "0", fill=(230, 230, 230, 255), font=font)
    draw.text((width - 2, bar_h + 2), f"{scale:.3g}{unit}", fill=(230, 230, 230, 255), font=font, anchor="ra")
    return np.asarray(canvas)


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an ``(H, W, 4)`` or ``(H, W, 3)`` uint8 image."""
    image = np.ascontiguousarray(image, dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(image, "RGBA" if image.shape[2] == 4 else "RGB").save(buffer, format="PNG")
    return buffer.getvalue()


def save_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write ``image`` as a PNG atomically (the old file survives an interrupted write)."""
    write_bytes_atomic(path, encode_png(image))


def load_png(path: str | os.PathLike) -> np.ndarray:
    """Read a PNG as ``(H, W, 4) uint8``."""
    with Image.open(path) as im:
        return np.asarray(im.convert("RGBA"))
