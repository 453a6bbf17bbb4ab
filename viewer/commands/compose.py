"""Composing pictures: captions and the heat-map legend drawn inside a picture, panels side by side, contact sheets.

Pure numpy and Pillow (text): no GL. Images are ``(H, W, 4) uint8`` RGBA, top row first.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from viewer.core.shading import heat_ramp

LABEL_HEIGHT = 22  # pixels of the caption strip above each panel
PANEL_GAP = 4  # pixels between panels


def font(size: int = 14):
    """The caption font at ``size`` pixels (Pillow's default font)."""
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
    ImageDraw.Draw(canvas).text((6, height // 2), text, fill=tuple(color), font=font(), anchor="lm")
    return np.asarray(canvas)


def overlay_label(image: np.ndarray, text: str, *, height: int = LABEL_HEIGHT, background=(24, 25, 28, 200),
                  color=(230, 230, 230, 255)) -> np.ndarray:
    """``image`` with a caption band drawn over its top ``height`` rows: the size stays what was asked for."""
    h, w = image.shape[:2]
    canvas = Image.fromarray(np.ascontiguousarray(image), "RGBA").copy()
    band = Image.new("RGBA", (w, min(height, h)), tuple(background))
    canvas.alpha_composite(band, (0, 0))
    ImageDraw.Draw(canvas).text((6, min(height, h) // 2), text, fill=tuple(color), font=font(), anchor="lm")
    return np.asarray(canvas)


def overlay_legend(image: np.ndarray, scale: float, *, unit: str = "", margin: int = 6) -> np.ndarray:
    """``image`` with the heat-map legend (:func:`heat_legend`) drawn inside its bottom-left corner."""
    h, w = image.shape[:2]
    lw, lh = max(8, min(w - 2 * margin, 240)), min(34, max(8, h // 4))
    if lw <= 8 or h < lh + 2 * margin:
        return image
    out = np.array(image, copy=True)
    out[h - margin - lh:h - margin, margin:margin + lw] = heat_legend(lw, lh, scale, unit=unit)
    return out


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
        images = [overlay_label(im, text) if text else im for im, text in zip(images, labels)]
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


def join_panels(images: Sequence[np.ndarray], *, divider=(12, 12, 14, 255)) -> np.ndarray:
    """Panels of one height edge to edge, a 1-pixel divider drawn over each seam: the width is their sum."""
    out = np.concatenate([np.ascontiguousarray(im) for im in images], axis=1)
    x = 0
    for im in images[:-1]:
        x += im.shape[1]
        out[:, x - 1] = divider
    return out


def heat_legend(width: int, height: int, scale: float, *, unit: str = "") -> np.ndarray:
    """A horizontal colour bar of the heat ramp from 0 to ``scale``, with end labels."""
    bar_h = max(4, height - 18)
    ramp = (heat_ramp(np.linspace(0.0, 1.0, width)) * 255 + 0.5).astype(np.uint8)
    canvas = Image.new("RGBA", (width, height), (24, 25, 28, 255))
    canvas.paste(Image.fromarray(np.repeat(ramp[None], bar_h, axis=0), "RGB"), (0, 0))
    draw = ImageDraw.Draw(canvas)
    small = font(12)
    draw.text((2, bar_h + 2), "0", fill=(230, 230, 230, 255), font=small)
    draw.text((width - 2, bar_h + 2), f"{scale:.3g}{unit}", fill=(230, 230, 230, 255), font=small, anchor="ra")
    return np.asarray(canvas)
