"""Image files: encoding by the file name's extension (PNG, JPEG, WebP, BMP, TIFF), atomic writes, reading back."""

from __future__ import annotations

import io
import os
import re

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
    ".gif": ("GIF", False, {}),
    ".apng": ("PNG", True, {}),
}
#: Extensions that hold a whole clip (``psd render --fps``).
ANIMATION_FORMATS = (".gif", ".apng")
_SEQUENCE = re.compile(r"%0?(\d*)d")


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


def is_animation_file(path: str | os.PathLike) -> bool:
    """True when ``path`` names an animated image (:data:`ANIMATION_FORMATS`)."""
    return os.path.splitext(os.fspath(path))[1].lower() in ANIMATION_FORMATS


def sequence_pattern(path: str | os.PathLike) -> re.Match | None:
    """The one ``%d`` / ``%04d`` field of a numbered file name, or None (more than one is refused)."""
    name = os.fspath(path)
    found = list(_SEQUENCE.finditer(name))
    if len(found) > 1:
        raise PsdError(f"--out {name!r} has {len(found)} frame-number fields; expected one, such as %04d")
    return found[0] if found else None


def sequence_path(path: str | os.PathLike, index: int) -> str:
    """``frames/walk_%04d.png``, 7 → ``frames/walk_0007.png``."""
    name = os.fspath(path)
    m = sequence_pattern(name)
    width = int(m.group(1) or 0)
    return name[:m.start()] + f"{index:0{width}d}" + name[m.end():]


def save_animation(path: str | os.PathLike, images: list[np.ndarray], fps: float) -> None:
    """An animated GIF (palette per frame) or APNG of ``images`` at ``fps``, looping, written atomically."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    frames = [Image.fromarray(np.ascontiguousarray(im, dtype=np.uint8), "RGBA") for im in images]
    if ext == ".gif":
        frames = [f.convert("RGB") for f in frames]
    buffer = io.BytesIO()
    frames[0].save(buffer, format="GIF" if ext == ".gif" else "PNG", save_all=True, append_images=frames[1:],
                   duration=max(1, round(1000.0 / fps)), loop=0)
    write_bytes_atomic(path, buffer.getvalue())
