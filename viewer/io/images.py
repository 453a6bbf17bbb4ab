"""Image files: PNG encoding, atomic writes, reading back."""

from __future__ import annotations

import io
import os

import numpy as np
from PIL import Image

from viewer.io.atomic import write_bytes_atomic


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
