"""Base-colour textures of a glTF file: ``textures`` → ``images`` (a bufferView, a ``data:`` URI or a file beside
the asset) decoded by Pillow, with the ``samplers`` they name.

A texture that cannot be used (missing file, an image Pillow cannot decode, too large) is a warning and the
material renders with its colour alone: a picture without its texture is still a picture of the geometry.
"""

from __future__ import annotations

import base64
import binascii
import io
import os

import numpy as np

from viewer.core.model import Texture
from viewer.errors import PsdError, PsdWarning, json_pointer
from viewer.io.gltf_container import resolve_uri

#: The largest texture decoded (pixels per side); larger ones are refused with a warning (untextured).
MAX_TEXTURE_SIDE = 8192
IMAGE_MIMES = ("image/png", "image/jpeg")
WRAP_MODES = (10497, 33071, 33648)  # REPEAT, CLAMP_TO_EDGE, MIRRORED_REPEAT
MAG_FILTERS = (9728, 9729)  # NEAREST, LINEAR
MIN_FILTERS = (9728, 9729, 9984, 9985, 9986, 9987)


class TextureReader:
    """Decodes each texture once; ``texture(i)`` is the index of its ``Texture`` in :attr:`textures`, or None."""

    def __init__(self, js, accessors, file: str, max_file_bytes: int, warnings: list[PsdWarning]):
        self.js = js
        self.acc = accessors
        self.file = file
        self.max_file_bytes = max_file_bytes
        self.warnings = warnings
        self.textures: list[Texture] = []
        self._index: dict[int, int | None] = {}

    def warn(self, message: str, *path) -> None:
        self.warnings.append(PsdWarning("TEXTURE_IGNORED", message, json_pointer(*path)))

    def texture(self, i: int) -> int | None:
        if i not in self._index:
            self._index[i] = self._read(i)
        return self._index[i]

    def _read(self, i: int) -> int | None:
        js = self.js
        textures = js.array("textures")
        if not 0 <= i < len(textures) or not isinstance(textures[i], dict):
            self.warn(f"texture {i} does not exist; the material's colour alone is used", "textures", i)
            return None
        t = textures[i]
        source = t.get("source")
        images = js.array("images")
        if isinstance(source, bool) or not isinstance(source, int) or not 0 <= source < len(images):
            self.warn(f"texture {i} has no usable image (source {source!r}; extensions such as KTX2/WebP images "
                      "are not read)", "textures", i, "source")
            return None
        try:
            pixels = self._decode(source, images[source])
        except PsdError as e:
            self.warn(f"texture {i}: {e.message}", "images", source)
            return None
        wrap_s = wrap_t = 10497
        mag, minf = 9729, 9987
        sampler = t.get("sampler")
        samplers = js.array("samplers")
        if isinstance(sampler, int) and not isinstance(sampler, bool) and 0 <= sampler < len(samplers) and \
                isinstance(samplers[sampler], dict):
            sj = samplers[sampler]
            wrap_s = sj.get("wrapS", 10497) if sj.get("wrapS", 10497) in WRAP_MODES else 10497
            wrap_t = sj.get("wrapT", 10497) if sj.get("wrapT", 10497) in WRAP_MODES else 10497
            mag = sj.get("magFilter", 9729) if sj.get("magFilter", 9729) in MAG_FILTERS else 9729
            minf = sj.get("minFilter", 9987) if sj.get("minFilter", 9987) in MIN_FILTERS else 9987
        name = images[source].get("name") or images[source].get("uri", "")[:60] or f"image {source}"
        self.textures.append(Texture(pixels, wrap_s, wrap_t, mag, minf, str(name)))
        return len(self.textures) - 1

    def _decode(self, index: int, image: dict) -> np.ndarray:
        # (imported here: a file without textures, as psd pose reads it, need not import Pillow)
        from PIL import Image

        data = self._bytes(index, image)
        try:
            with Image.open(io.BytesIO(data)) as im:
                if im.format not in ("PNG", "JPEG"):
                    raise PsdError(f"image {index} is {im.format}, expected PNG or JPEG (glTF core)")
                if max(im.size) > MAX_TEXTURE_SIDE:
                    raise PsdError(f"image {index} is {im.size[0]}x{im.size[1]}, over {MAX_TEXTURE_SIDE} pixels a "
                                   "side")
                return np.asarray(im.convert("RGBA"), dtype=np.uint8).copy()
        except PsdError:
            raise
        except (OSError, ValueError, Image.DecompressionBombError, SyntaxError) as e:
            raise PsdError(f"image {index} could not be decoded ({type(e).__name__}: {e})") from None

    def _bytes(self, index: int, image: dict) -> bytes:
        view = image.get("bufferView")
        if view is not None:
            if isinstance(view, bool) or not isinstance(view, int) or not 0 <= view < len(self.acc.views):
                raise PsdError(f"image {index} names bufferView {view!r}, which does not exist")
            bv = self.acc.views[view]
            buffer = self.acc.buffers[bv.buffer]
            if buffer is None:
                raise PsdError(f"image {index}'s bufferView {view} has no data")
            return bytes(buffer[bv.offset:bv.offset + bv.length])
        uri = image.get("uri")
        if not isinstance(uri, str) or not uri:
            raise PsdError(f"image {index} has neither a bufferView nor a uri")
        if uri.startswith("data:"):
            head, _, payload = uri.partition(",")
            mime = head[5:].split(";")[0]
            if mime not in IMAGE_MIMES or not head.endswith(";base64"):
                raise PsdError(f"image {index} data: URI is {head[:40]!r}, expected image/png or image/jpeg base64")
            if len(payload) * 3 // 4 > self.max_file_bytes:
                raise PsdError(f"image {index} data: URI is over the limit of {self.max_file_bytes} bytes")
            try:
                return base64.b64decode(payload, validate=True)
            except (binascii.Error, ValueError) as e:
                raise PsdError(f"image {index} data: URI is not valid base64 ({e})") from None
        path = resolve_uri(uri, os.path.dirname(os.path.abspath(self.file)), file=self.file,
                           pointer=json_pointer("images", index, "uri"))
        try:
            if os.stat(path).st_size > self.max_file_bytes:
                raise PsdError(f"image file {uri!r} is over the limit of {self.max_file_bytes} bytes")
            with open(path, "rb") as fh:
                return fh.read()
        except OSError as e:
            raise PsdError(f"cannot read image file {uri!r}: {e.strerror or e}") from None
