"""Image files: encoding by the file name's extension (PNG, JPEG, WebP, BMP, TIFF), atomic writes, reading back."""

from __future__ import annotations

import io
import os

import numpy as np
from PIL import Image

from viewer.errors import PsdError
from viewer.io.atomic import write_bytes_atomic

#: What an output file name's extension asks for: (Pillow format, keeps alpha, save options).
IMAGE_FORMATS = {
    ".png": ("PNG", True, {}),
    ".jpg": ("JPEG", False, {"quality": 95}),
    ".jpeg": ("JPEG", False, {"quality": 95}),
    ".webp": ("WEBP", True, {"lossless": True}),
    ".bmp": ("BMP", False, {}),
    ".tif": ("TIFF", True, {"compression": "tiff_lzw"}),
    ".tiff": ("TIFF", True, {"compression": "tiff_lzw"}),
}


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an ``(H, W, 4)`` or ``(H, W, 3)`` uint8 image."""
    image = np.ascontiguousarray(image, dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(image, "RGBA" if image.shape[2] == 4 else "RGB").save(buffer, format="PNG")
    return buffer.getvalue()


def image_format(path: str | os.PathLike) -> str:
    """The extension of ``path`` if it names a format :func:`save_image` writes; a PsdError naming them otherwise."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in IMAGE_FORMATS:
        raise PsdError(f"cannot write an image to {os.fspath(path)!r}: expected a file name ending in "
                       f"{', '.join(IMAGE_FORMATS)}" + (f" (got {ext!r})" if ext else " (it has no extension)"))
    return ext


def encode_image(image: np.ndarray, ext: str) -> bytes:
    """The bytes of ``image`` in the format of extension ``ext`` (a key of :data:`IMAGE_FORMATS`); formats without
    alpha drop it (rendered frames are opaque)."""
    fmt, alpha, options = IMAGE_FORMATS[ext]
    image = np.ascontiguousarray(image, dtype=np.uint8)
    pil = Image.fromarray(image, "RGBA" if image.shape[2] == 4 else "RGB")
    if not alpha and pil.mode == "RGBA":
        pil = pil.convert("RGB")
    buffer = io.BytesIO()
    pil.save(buffer, format=fmt, **options)
    return buffer.getvalue()


def save_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write ``image`` atomically in the format its extension names (:data:`IMAGE_FORMATS`); refuse others."""
    write_bytes_atomic(path, encode_image(image, image_format(path)))


def save_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write ``image`` as a PNG atomically (the old file survives an interrupted write)."""
    write_bytes_atomic(path, encode_png(image))


def load_png(path: str | os.PathLike) -> np.ndarray:
    """Read a PNG as ``(H, W, 4) uint8``."""
    with Image.open(path) as im:
        return np.asarray(im.convert("RGBA"))
